"""Contract tests over the part registries (:mod:`ttczoo.models.parts`).

Every test here is parametrised over ``BACKBONES.names()``, ``FUSERS.names()`` or
``HEADS.names()``, so a part registered later (built in or through a plugin) is tested without
editing this file. Backbones run at the smallest size they take (32 px, else 64 px) on clips of
two frames, each built once for the file; checks of shapes and layouts run on the meta device.
resnet34 and resnet50 (the ResNet class of resnet18, deeper) compute only with ``-m slow``. What
a single part computes is tested in the file named after its module.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import torch

from tests.models.helpers import on_meta, shapes
from ttczoo.models import Backbone, set_channels_last
from ttczoo.models.parts import BACKBONES, FUSERS, HEADS

SIZES = (32, 64)  # tried in turn: AlexNet needs 63 px
# The smallest member of a family that takes a model name.
SMALL_ARGS = {"timm": {"model_name": "test_resnet"}}
# Same class as resnet18 at more depth: 1-2 s of CPU for each forward/backward whatever the
# input size, and a second at building. The ResNet class runs in the default run as resnet18;
# these two on the meta device (here, and their layouts in backbones/test_resnet.py).
SAME_CLASS_DEEPER = ("resnet34", "resnet50")
CPU_RUNS = [
    pytest.param(name, marks=pytest.mark.slow) if name in SAME_CLASS_DEEPER else name
    for name in BACKBONES.names()
]


def small_kwargs(name: str) -> dict:
    """Keyword arguments that build backbone ``name`` small (``image_size``, when it takes one)."""
    if name == "timm":
        pytest.importorskip("timm")
    kwargs = dict(SMALL_ARGS.get(name, {}))
    if "image_size" not in BACKBONES.accepted_kwargs(name):
        return kwargs
    for size in SIZES:
        try:
            on_meta(BACKBONES.build, name, **kwargs, image_size=size)
        except ValueError as e:
            if "image_size" not in str(e):
                raise
            continue
        return {**kwargs, "image_size": size}
    pytest.fail(f"backbone {name!r} takes none of the image sizes {SIZES}")


@pytest.fixture(scope="module")
def backbones() -> dict:
    """Backbones built once for this file, by name: see :func:`small`."""
    return {}


def small(backbones: dict, name: str) -> tuple[dict, Backbone]:
    """``(kwargs, backbone)``: the registered backbone ``name`` built small (once per file)."""
    if name not in backbones:
        kwargs = small_kwargs(name)
        torch.manual_seed(0)
        backbones[name] = kwargs, BACKBONES.build(name, **kwargs)
    return backbones[name]


def _channels_last(p: torch.Tensor) -> bool:
    fmt = {4: torch.channels_last, 5: torch.channels_last_3d}.get(p.dim())
    return fmt is not None and p.is_contiguous(memory_format=fmt) and not p.is_contiguous()


def output_shape(backbone: Backbone, batch: int, num_frames: int) -> tuple[int, ...]:
    t, h, w = backbone.feature_shape(num_frames)
    return batch, t, backbone.out_channels, h, w


# --- every registered backbone ---------------------------------------------------------------


@pytest.mark.parametrize("name", CPU_RUNS)
def test_backbone_forward_backward(backbones, name: str) -> None:
    _, backbone = small(backbones, name)
    backbone.train().zero_grad(set_to_none=True)
    spec = backbone.input_spec
    assert isinstance(backbone.out_channels, int) and isinstance(backbone.frame_wise, bool)
    x = torch.randn(2, 2, spec.channels, *spec.image_size, requires_grad=True)
    out = backbone(x)
    assert out.shape == output_shape(backbone, 2, 2)
    if backbone.frame_wise:
        assert out.shape[1] == 2
    out.square().mean().backward()
    assert x.grad is not None and x.grad[:, 0].abs().sum() > 0  # the oldest frame counts too
    assert all(p.grad is not None for p in backbone.parameters() if p.requires_grad)


@pytest.mark.parametrize("name", CPU_RUNS)
def test_backbone_computes_the_same_channels_last(backbones, name: str) -> None:
    _, backbone = small(backbones, name)
    backbone.eval()
    spec = backbone.input_spec
    x = torch.randn(
        2, 2, spec.channels, *spec.image_size, generator=torch.Generator().manual_seed(0)
    )
    with torch.no_grad():
        expected = backbone(x)
        try:
            set_channels_last(backbone)
            assert any(_channels_last(p) for p in backbone.parameters())
            got = backbone(x)
            # and gradients flow in that layout (frozen layers have none to check)
            backbone.train().zero_grad(set_to_none=True)
            with torch.enable_grad():
                backbone(x).square().mean().backward()
            assert all(p.grad is not None for p in backbone.parameters() if p.requires_grad)
        finally:
            set_channels_last(backbone, False)
            backbone.zero_grad(set_to_none=True)
    assert all(p.is_contiguous() for p in backbone.parameters())
    torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("name", CPU_RUNS)
def test_backbone_feature_shape_matches_dry_run_and_keeps_state(backbones, name: str) -> None:
    _, backbone = small(backbones, name)
    backbone.train()
    before = {k: v.clone() for k, v in backbone.state_dict().items()}
    # The base implementation is the ground truth a formula override must agree with.
    assert backbone.feature_shape(3) == Backbone.feature_shape(backbone, 3)
    assert backbone.training
    for key, value in backbone.state_dict().items():
        assert torch.equal(value, before[key]), f"feature_shape changed {key}"


@pytest.mark.parametrize("name", BACKBONES.names())
@pytest.mark.parametrize("num_frames", [1, 2, 5])
def test_backbone_feature_shape_matches_a_meta_dry_run(name: str, num_frames: int) -> None:
    """The same check without computing anything: the dry run on the meta device."""
    backbone = on_meta(BACKBONES.build, name, **small_kwargs(name))
    assert backbone.feature_shape(num_frames) == Backbone.feature_shape(backbone, num_frames)


@pytest.mark.parametrize("name", BACKBONES.names())
def test_backbone_rejects_wrong_channels(name: str) -> None:
    backbone = on_meta(BACKBONES.build, name, **small_kwargs(name))
    x = torch.zeros(1, 1, 2, *backbone.input_spec.image_size, device="meta")  # not gray or RGB
    with pytest.raises(ValueError, match="channel"):
        backbone(x)
    frames = torch.zeros(1, backbone.input_spec.channels, *backbone.input_spec.image_size)
    with pytest.raises(ValueError, match=r"\(B, T, C, H, W\)"):
        backbone(frames.to("meta"))


@pytest.mark.parametrize("name", BACKBONES.names())
def test_backbone_builds_on_the_meta_device(backbones, name: str) -> None:
    """The CLI checks a model by building it on the meta device: it must be the same model."""
    kwargs, backbone = small(backbones, name)
    meta = on_meta(BACKBONES.build, name, **kwargs)
    assert all(v.is_meta for v in meta.state_dict().values())
    assert shapes(meta.state_dict()) == shapes(backbone.state_dict())
    assert meta.input_spec == backbone.input_spec and meta.out_channels == backbone.out_channels
    assert meta.feature_shape(3) == backbone.feature_shape(3)


@pytest.mark.parametrize("name", CPU_RUNS)
def test_backbone_loads_its_own_weights_file(backbones, name: str, tmp_path: Path) -> None:
    if "pretrained" not in BACKBONES.accepted_kwargs(name):
        pytest.skip(f"backbone {name!r} takes no pretrained weights")
    from safetensors.torch import save_file

    kwargs, backbone = small(backbones, name)
    state = {k: v.detach().clone().contiguous() for k, v in backbone.state_dict().items()}
    path = tmp_path / f"{name}.safetensors"
    save_file(state, str(path))
    torch.manual_seed(1)  # other random values than the file's
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # its own keys, all of them: nothing to warn about
        loaded = BACKBONES.build(name, **kwargs, pretrained=str(path))
    got = loaded.state_dict()
    assert set(got) == set(state) and all(torch.equal(got[k], state[k]) for k in state)


@pytest.mark.parametrize("name", BACKBONES.names())
def test_backbone_refuses_a_missing_weights_file(name: str, tmp_path: Path) -> None:
    if "pretrained" not in BACKBONES.accepted_kwargs(name):
        pytest.skip(f"backbone {name!r} takes no pretrained weights")
    kwargs = small_kwargs(name)
    with pytest.raises(FileNotFoundError, match="absent.pt"):
        on_meta(BACKBONES.build, name, **kwargs, pretrained=str(tmp_path / "absent.pt"))


# --- every registered fuser ------------------------------------------------------------------


@pytest.mark.parametrize("name", FUSERS.names())
@pytest.mark.parametrize("num_frames", range(1, 10))
def test_fuser_width_and_backward(name: str, num_frames: int) -> None:
    fuser = FUSERS.build(name, 8, num_frames, (3, 4))
    x = torch.randn(2, num_frames, 8, 3, 4, requires_grad=True)
    out = fuser(x)
    assert out.shape == (2, fuser.out_features)
    out.square().mean().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    assert all(p.grad is not None for p in fuser.parameters())


@pytest.mark.parametrize("name", FUSERS.names())
def test_fuser_computes_the_same_on_channels_last_maps(name: str) -> None:
    # A channels-last backbone hands its fuser channels-last maps (strided, not NCHW).
    torch.manual_seed(0)
    fuser = FUSERS.build(name, 8, 6, (3, 4)).eval()
    x = torch.randn(2 * 6, 8, 3, 4)
    maps = x.contiguous(memory_format=torch.channels_last).unflatten(0, (2, 6))
    with torch.no_grad():
        expected = fuser(x.unflatten(0, (2, 6)))
        set_channels_last(fuser)
        got = fuser(maps)
    torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-5)
    maps.requires_grad_(True)
    fuser.train()(maps).square().mean().backward()
    assert maps.grad is not None and maps.grad.abs().sum() > 0


@pytest.mark.parametrize("name", FUSERS.names())
def test_fuser_errors_name_what_it_was_built_for(name: str) -> None:
    fuser = FUSERS.build(name, 8, 6, (3, 4))
    with pytest.raises(ValueError, match=r"built for 6 frame\(s\) of features \(T'\), got 4"):
        fuser(torch.zeros(2, 4, 8, 3, 4))
    with pytest.raises(ValueError, match="built for 8 channels, got 5"):
        fuser(torch.zeros(2, 6, 5, 3, 4))
    with pytest.raises(ValueError, match=r"\(B, T', C', h, w\) = \(B, 6, 8, 3, 4\)"):
        fuser(torch.zeros(2, 6, 8, 12))
    with pytest.raises(ValueError, match="needs in_channels >= 1 and num_frames >= 1"):
        FUSERS.build(name, 8, 0, (3, 4))


@pytest.mark.parametrize("name", FUSERS.names())
def test_fuser_refuses_wired_arguments(name: str) -> None:
    with pytest.raises(TypeError, match=f"fuser {name!r}: 'in_channels' are wired"):
        FUSERS.build(name, 8, 6, (3, 4), in_channels=8)


# --- every registered head -------------------------------------------------------------------


@pytest.mark.parametrize("name", HEADS.names())
def test_head_contract(name: str) -> None:
    head = HEADS.build(name, 10)
    features = torch.randn(4, 10, requires_grad=True)
    prediction = head(features)
    assert prediction.shape == (4, head.num_outputs)
    loss = head.loss(prediction, torch.randn(4))
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert head.seconds(prediction).shape == (4,)
    loss.backward()
    assert features.grad is not None
    assert all(p.grad is not None for p in head.parameters())
    with pytest.raises(ValueError, match=r"\(B, 10\)"):
        head(torch.zeros(4, 11))
    with pytest.raises(ValueError, match="one target per sample"):
        head.loss(prediction, torch.zeros(3))


@pytest.mark.parametrize("name", HEADS.names())
def test_variance_and_interval_follow_has_variance(name: str) -> None:
    head = HEADS.build(name, 10).eval()
    assert isinstance(head.has_variance, bool)
    prediction = head(torch.randn(4, 10))
    if not head.has_variance:
        with pytest.raises(NotImplementedError, match="has_variance is False"):
            head.variance(prediction)
        with pytest.raises(NotImplementedError, match="has_variance is False"):
            head.interval(prediction)
        return
    variance = head.variance(prediction)
    lo, hi = head.interval(prediction, level=0.8)
    assert variance.shape == lo.shape == hi.shape == (4,)
    assert (variance > 0).all() and (lo <= head.seconds(prediction)).all()
    assert (head.seconds(prediction) <= hi).all()
    with pytest.raises(ValueError, match=r"level must be in \(0, 1\)"):
        head.interval(prediction, level=1.0)


@pytest.mark.parametrize("level", [None, 0.5, 0.9])
@pytest.mark.parametrize("name", HEADS.names())
def test_readings_are_the_separate_readings(name: str, level: float | None) -> None:
    head = HEADS.build(name, 10).eval()
    prediction = head(torch.randn(8, 10))
    seconds, lo, hi, p_event = head.readings(prediction, level)
    assert torch.equal(seconds, head.seconds(prediction))
    if head.has_variance and level is not None:
        want_lo, want_hi = head.interval(prediction, level)
        assert torch.equal(lo, want_lo) and torch.equal(hi, want_hi)
    else:
        assert lo is None and hi is None
    if head.has_event:
        assert torch.equal(p_event, head.event_probability(prediction))
    else:
        assert p_event is None


@pytest.mark.parametrize("name", HEADS.names())
def test_interval_score_event_and_censoring_follow_the_flags(name: str) -> None:
    head = HEADS.build(name, 10).eval()
    assert all(isinstance(f, bool) for f in (head.has_variance, head.has_event, head.censored))
    prediction = head(torch.randn(4, 10))
    target = torch.tensor([0.3, 1.5, 3.0, 5.9])  # TTCs in the task's range (target_mean 0)
    if head.has_variance:
        score = head.interval_score(prediction, target)
        assert score.shape == (4,) and ((score >= 0) & (score <= 1)).all()
        for row, s in enumerate(score.tolist()):  # the smallest level holding the target
            t = target[row].item()
            lo, hi = head.interval(prediction[row : row + 1], level=min(s + 1e-4, 1 - 1e-6))
            assert lo.item() - 1e-6 <= t <= hi.item() + 1e-6 or s > 1 - 1e-4
            if s > 1e-3:
                lo, hi = head.interval(prediction[row : row + 1], level=s - 1e-3)
                assert not lo.item() - 1e-6 <= t <= hi.item() + 1e-6
    else:
        with pytest.raises(NotImplementedError, match="has_variance is False"):
            head.interval_score(prediction, target)
    if head.has_event:
        p = head.event_probability(prediction)
        assert p.shape == (4,) and ((p >= 0) & (p <= 1)).all()
    else:
        with pytest.raises(NotImplementedError, match="has_event is False"):
            head.event_probability(prediction)
    if head.censored:  # windows without a near collision (NaN) train it too
        features = torch.randn(4, 10, requires_grad=True)
        nan = float("nan")
        loss = head.train().loss(
            head(features), torch.tensor([0.0, nan, nan, 1.0]), torch.tensor([6.0, 6.0, 2.0, 0.0])
        )
        loss.backward()
        assert loss.ndim == 0 and torch.isfinite(loss) and torch.isfinite(features.grad).all()
