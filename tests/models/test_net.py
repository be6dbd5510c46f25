"""TTCNet and create_model: wiring, preprocessing, the target mean, whole-net weights."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from tests.models.helpers import assert_states_equal, on_meta, uint8_clip
from ttczoo.models import InputSpec, TTCNet, create_model, list_models
from ttczoo.models.heads import BinsHead
from ttczoo.registry import UnknownPartError


def tiny(seed: int = 0, **kwargs) -> TTCNet:
    """ResNet-8 (RGB, 32 px) + concat + a narrow regression head over 3 frames."""
    torch.manual_seed(seed)
    kwargs.setdefault("num_frames", 3)
    kwargs.setdefault("backbone_args", {"in_channels": 3, "image_size": 32})
    kwargs.setdefault("head_args", {"hidden_features": 16})
    return create_model("resnet8", **kwargs)


@pytest.fixture(scope="module")
def small_net() -> TTCNet:
    return tiny().eval()


# --- the paper's model -----------------------------------------------------------------------


def test_paper_model_widths_and_parameter_count() -> None:
    net = on_meta(create_model, "vgg16", "concat", "regression", num_frames=6)
    assert net.input_spec == InputSpec((224, 224))
    assert net.fuser.out_features == 4704
    shapes = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    # The paper checkpoint's conv_layer / final_layer.1 / final_layer.4, under our names.
    assert shapes["fuser.conv.weight"] == (16, 512, 3, 3)
    assert shapes["head.layers.1.weight"] == (2048, 4704)
    assert shapes["head.layers.4.weight"] == (1, 2048)
    assert shapes["backbone.features.28.weight"] == (512, 512, 3, 3)
    assert sum(p.numel() for p in net.parameters()) == 24_426_321


def test_list_models() -> None:
    models = list_models()
    assert set(models) == {"backbones", "fusers", "heads"}
    assert {"vgg16", "resnet8", "timm"} <= set(models["backbones"])
    assert models["fusers"] == sorted(models["fusers"])


# --- create_model ----------------------------------------------------------------------------


def test_the_image_size_is_a_backbone_argument() -> None:
    net = on_meta(create_model, "vgg16", num_frames=2, backbone_args={"image_size": 64})
    assert net.input_spec.image_size == (64, 64)
    assert net.fuser.feature_size == (2, 2) and net.fuser.out_features == 16 * 2 * 2 * 2
    with pytest.raises(TypeError, match="image_size"):
        create_model("vgg16", image_size=64)  # no longer an argument of create_model


def test_create_model_errors_name_the_valid_choices() -> None:
    with pytest.raises(UnknownPartError, match="did you mean 'vgg16'"):
        create_model("vgg61")
    with pytest.raises(UnknownPartError, match="Registered fusers: concat"):
        create_model("resnet8", "concatenate")
    with pytest.raises(TypeError, match="^backbone 'resnet8' got unexpected keyword argument"):
        create_model("resnet8", backbone_args={"image": 32})
    with pytest.raises(
        TypeError,
        match=r"^fuser 'concat' got unexpected keyword argument\(s\) 'channels'; "
        r"accepted: reduced_channels$",
    ):
        create_model("resnet8", fuser_args={"channels": 8})
    with pytest.raises(
        TypeError,
        match=r"^head 'regression': 'in_features' are wired from the other parts \(and the data\); "
        r"leave them out of its arguments$",
    ):
        create_model("resnet8", head_args={"in_features": 8})
    with pytest.raises(TypeError, match="fuser 'concat': 'num_frames' are wired"):
        create_model("resnet8", fuser_args={"num_frames": 2})


@pytest.mark.parametrize("key", ["horizon_s", "target_mean"])
def test_a_head_is_refused_what_create_model_wires_into_it(key: str) -> None:
    with pytest.raises(TypeError, match=rf"^head 'bins': '{key}' are wired from the other parts"):
        on_meta(create_model, "resnet8", "pool", "bins", num_frames=1, head_args={key: 3.0})
    # A head whose factory does not take it refuses it as an unknown keyword.
    message = rf"head 'regression' got unexpected keyword argument\(s\) '{key}'; accepted: "
    with pytest.raises(TypeError, match=message + "hidden_features, dropout$"):
        on_meta(create_model, "resnet8", "pool", "regression", num_frames=1, head_args={key: 3.0})


def test_horizon_and_target_mean_are_wired_into_a_head_that_takes_them() -> None:
    net = on_meta(create_model, "resnet8", "pool", "bins", num_frames=1, horizon_s=3.0)
    assert isinstance(net.head, BinsHead) and net.head.num_bins == 30
    # Regression does not take them; it is built all the same.
    on_meta(create_model, "resnet8", "pool", "regression", num_frames=1, horizon_s=3.0)


def test_fuser_and_head_args_are_passed() -> None:
    net = on_meta(
        create_model,
        "resnet8",
        num_frames=2,
        backbone_args={"image_size": 64},
        fuser_args={"reduced_channels": 4},
        head_args={"hidden_features": 32, "dropout": 0.0},
    )
    assert net.fuser.out_features == 4 * 2 * 2 * 2
    assert net.head.layers[1].weight.shape == (32, net.fuser.out_features)
    assert net.head.layers[3].p == 0.0


def test_a_backbone_that_breaks_the_contract_is_named(monkeypatch) -> None:
    from ttczoo.models.parts import BACKBONES

    monkeypatch.setitem(BACKBONES._entries, "not_a_backbone", lambda: torch.nn.Identity())
    with pytest.raises(TypeError, match="backbone 'not_a_backbone' has no 'out_channels'"):
        create_model("not_a_backbone")


def test_num_frames_must_be_positive() -> None:
    with pytest.raises(ValueError, match="num_frames must be >= 1, got 0"):
        small = tiny()
        TTCNet(small.backbone, small.fuser, small.head, num_frames=0)


# --- TTCNet ----------------------------------------------------------------------------------


def test_uint8_path_equals_float_path(small_net: TTCNet) -> None:
    clip = uint8_clip(2, 3, 3, 48, 40)  # not the backbone's size: resized on the way in
    with torch.no_grad():
        x = small_net.preprocess(clip)
        assert x.shape == (2, 3, 3, 32, 32) and x.dtype == torch.float32
        torch.testing.assert_close(small_net(clip), small_net(x))
    assert small_net.predict_seconds(clip).shape == (2,)


def test_input_errors_are_clear(small_net: TTCNet) -> None:
    with pytest.raises(ValueError, match=r"num_frames=3 frames, got a clip with 4 \(shape"):
        small_net(uint8_clip(1, 4, 3, 32, 32))
    with pytest.raises(TypeError, match="uint8 or float clip, got dtype torch.int64"):
        small_net(torch.zeros(1, 3, 3, 32, 32, dtype=torch.int64))
    with pytest.raises(
        ValueError, match=r"expected a clip \(B, T, C, H, W\), got shape \(3, 3, 32, 32\)"
    ):
        small_net(torch.zeros(3, 3, 32, 32))


def test_gray_conversion_for_resnet8() -> None:
    net = create_model("resnet8", num_frames=2, backbone_args={"image_size": 32})
    assert net.input_spec.channels == 1
    clip = uint8_clip(2, 2, 3, 32, 32)
    r, g, b = clip.float().unbind(dim=2)
    expected = ((0.299 * r + 0.587 * g + 0.114 * b) / 255).unsqueeze(2)
    torch.testing.assert_close(net.preprocess(clip), expected)
    assert net(clip).shape == (2, 1)


def test_target_mean_lives_in_state_dict_and_is_added() -> None:
    net = tiny(target_mean=2.5)
    state = net.state_dict()
    assert state["target_mean"].dtype == torch.float32 and state["target_mean"].item() == 2.5
    prediction = torch.tensor([[0.5], [-1.0]])
    torch.testing.assert_close(net.seconds(prediction), torch.tensor([3.0, 1.5]))
    fresh = tiny(seed=1)
    assert fresh.target_mean.item() == 0.0
    fresh.load_state_dict(state)
    assert fresh.target_mean.item() == 2.5


def test_set_target_mean() -> None:
    net = tiny()
    net.set_target_mean(1.25)
    assert net.target_mean.item() == 1.25 and net.state_dict()["target_mean"].item() == 1.25
    torch.testing.assert_close(net.seconds(torch.tensor([[0.5]])), torch.tensor([1.75]))


def test_set_target_mean_moves_the_bins_heads_copy_too() -> None:
    net = tiny(fuser="pool", head="bins", num_frames=1, target_mean=2.0)
    assert net.head.target_mean.item() == 2.0
    logits = torch.log(torch.nn.functional.one_hot(torch.tensor([29]), 60).float())  # 3.0 s
    torch.testing.assert_close(net.seconds(logits), torch.tensor([3.0]))
    net.set_target_mean(0.5)
    assert net.target_mean.item() == net.head.target_mean.item() == 0.5
    # The head reads centred seconds against its own copy; the net adds its own back.
    torch.testing.assert_close(net.head.seconds(logits), torch.tensor([2.5]))
    torch.testing.assert_close(net.seconds(logits), torch.tensor([3.0]))
    assert net.state_dict()["head.target_mean"].item() == 0.5


def test_train_step_backward() -> None:
    net = tiny().train()
    clip = uint8_clip(2, 3, 3, 32, 32)
    loss = net.head.loss(net(clip), torch.tensor([0.5, -0.5]))
    loss.backward()
    assert net.backbone.conv1.weight.grad is not None
    assert all(p.grad is not None for p in net.parameters())


# --- one prediction rule: seconds in [0, horizon_s], predict_seconds in eval mode ------------


def test_seconds_are_clamped_to_zero_and_the_horizon() -> None:
    """The rule the Lightning module scores with and predict and stream write."""
    from ttczoo.models.forecast import seconds_in_horizon

    net = tiny(target_mean=2.0, horizon_s=5.0)
    prediction = torch.tensor([[-3.0], [-2.0], [1.5], [3.0], [9.0]])  # centred seconds
    torch.testing.assert_close(net.seconds(prediction), torch.tensor([0.0, 0.0, 3.5, 5.0, 5.0]))
    torch.testing.assert_close(
        net.seconds(prediction), seconds_in_horizon(net.head, prediction, 2.0, 5.0)
    )
    assert tiny().horizon_s == 6.0  # the task's, by default
    with pytest.raises(ValueError, match="horizon_s must be > 0 seconds, got 0"):
        small = tiny()
        TTCNet(small.backbone, small.fuser, small.head, num_frames=3, horizon_s=0)


def test_predict_seconds_is_the_same_on_every_call_whatever_the_nets_mode() -> None:
    """A net fresh from create_model is in training mode: BatchNorm would use and update the
    batch's statistics (and dropout drop), so each call would answer differently."""
    net = tiny(head_args={"hidden_features": 16, "dropout": 0.5}, target_mean=3.0)
    net.fuser.eval()  # a part the user froze keeps its own mode
    assert net.training and net.backbone.training and net.head.training
    before = {k: v.clone() for k, v in net.state_dict().items()}
    clip = uint8_clip(4, 3, 3, 32, 32)
    first, second = net.predict_seconds(clip), net.predict_seconds(clip)
    assert torch.equal(first, second) and not first.requires_grad
    assert_states_equal(net.state_dict(), before)  # no running statistic moved
    assert all(m.training for m in [*net.backbone.modules(), *net.head.modules()])
    assert net.training and not any(m.training for m in net.fuser.modules())
    with torch.no_grad():
        torch.testing.assert_close(first, net.eval().seconds(net(clip)), rtol=0, atol=0)
    assert ((first > 0) & (first < net.horizon_s)).all()  # inside: the clamp hides nothing


# --- TTCNet.load_weights ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def trained() -> TTCNet:
    net = tiny(seed=1, target_mean=2.5)
    with torch.no_grad():
        net.backbone.block1.bn1.running_mean.uniform_()  # buffers come along too
    return net


def test_load_weights_from_a_state_dict(trained: TTCNet) -> None:
    net = tiny(seed=2)
    assert net.load_weights(trained.state_dict()) == ([], [])
    assert_states_equal(net.state_dict(), trained.state_dict())
    assert net.target_mean.item() == 2.5


def test_load_weights_from_a_ttcmodule_state_dict(trained: TTCNet) -> None:
    # A TTCModule holds the net as .net: its checkpoint's state dict has net.* keys.
    state = {f"net.{k}": v for k, v in trained.state_dict().items()}
    state["train_metric.total"] = torch.zeros(1)  # anything besides the net is not the net's
    net = tiny(seed=2)
    net.load_weights(state)
    assert_states_equal(net.state_dict(), trained.state_dict())


@pytest.mark.parametrize("name", ["net.safetensors", "net.pt", "module.ckpt"])
def test_load_weights_from_a_file(trained: TTCNet, tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    state = trained.state_dict()
    if name.endswith(".safetensors"):
        from safetensors.torch import save_file

        save_file({k: v.contiguous() for k, v in state.items()}, str(path))
    elif name.endswith(".ckpt"):  # a Lightning checkpoint of a TTCModule
        torch.save({"epoch": 3, "state_dict": {f"net.{k}": v for k, v in state.items()}}, path)
    else:
        torch.save(state, path)
    net = tiny(seed=2)
    net.load_weights(path)
    assert_states_equal(net.state_dict(), state)
    net = tiny(seed=2)
    net.load_weights(str(path))
    assert net.target_mean.item() == 2.5


def test_load_weights_must_fit_exactly(trained: TTCNet, tmp_path: Path) -> None:
    other = tiny(head_args={"hidden_features": 8})
    message = (
        r"^state dict does not fit this TTCNet: shape mismatch: 'head.layers.1.weight': "
        r"file \(16, \d+\), this TTCNet \(8, \d+\)"
    )
    with pytest.raises(ValueError, match=message):
        other.load_weights(trained.state_dict())
    extra = {**trained.state_dict(), "fuser.extra.weight": torch.zeros(1)}
    message = r"^state dict does not fit this TTCNet: not in this TTCNet: fuser.extra.weight$"
    with pytest.raises(ValueError, match=message):
        tiny().load_weights(extra)
    state = {k: v for k, v in trained.state_dict().items() if k != "head.layers.4.bias"}
    torch.save(state, tmp_path / "partial.pt")
    with pytest.raises(
        ValueError,
        match="partial.pt does not fit this TTCNet: missing in the file: head.layers.4.bias",
    ):
        tiny().load_weights(tmp_path / "partial.pt")
    with pytest.raises(FileNotFoundError, match="absent.pt"):
        tiny().load_weights(tmp_path / "absent.pt")


def test_load_weights_of_a_zoo_entry() -> None:
    import ttczoo.zoo

    name = "resnet8_concat6.synth"
    config = dict(ttczoo.zoo.entry_config(name)["model"])
    assert config.pop("init_weights") == f"zoo:{name}"
    args = {k: config[k] for k in ("backbone", "fuser", "head")}
    net = create_model(**args, **{k: v for k, v in config.items() if k not in args})
    net.load_weights(f"zoo:{name}")
    from safetensors.torch import load_file

    assert_states_equal(net.state_dict(), load_file(ttczoo.zoo.entry_file(name)))
    assert net.target_mean.item() == pytest.approx(2.723508)
