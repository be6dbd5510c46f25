"""The ``timm`` backbone: any timm model by ``model_name``, its input spec, forward, checkpoints.

Uses timm's tiny ``test_*`` architectures (a few hundred thousand values) where the model does not
matter, and ``resnet18`` (the default) where it is the one a user would pick.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from tests.models.helpers import on_meta
from ttczoo.models import create_model
from ttczoo.models.backbones import TimmBackbone
from ttczoo.models.backbones.timm_backbone import is_timm_model, match_checkpoint_keys
from ttczoo.models.parts import BACKBONES
from ttczoo.models.spec import IMAGENET_MEAN, IMAGENET_STD

timm = pytest.importorskip("timm")


@pytest.fixture(scope="module")
def tiny_resnet() -> TimmBackbone:
    torch.manual_seed(0)
    return BACKBONES.build("timm", model_name="test_resnet", image_size=64)


def test_one_registered_backbone_with_a_model_name() -> None:
    assert BACKBONES.get("timm") is TimmBackbone
    assert not [name for name in BACKBONES.names() if name.startswith("timm/")]
    assert BACKBONES.accepted_kwargs("timm") == ["model_name", "image_size", "pretrained"]
    assert is_timm_model("resnet18") and is_timm_model("resnet18.tv_in1k")
    assert not is_timm_model("not_a_model") and not is_timm_model("hf-hub:timm/resnet18")


def test_unknown_timm_model_suggests_close_names() -> None:
    with pytest.raises(
        ValueError, match=r"^timm has no model 'resnet_18'; did you mean 'resnet18'"
    ):
        BACKBONES.build("timm", model_name="resnet_18")
    # A hub reference would download a config: refused like an unknown name.
    with pytest.raises(ValueError, match=r"^timm has no model 'hf-hub:timm/resnet18'"):
        BACKBONES.build("timm", model_name="hf-hub:timm/resnet18")


def test_resnet18_spec_and_shapes() -> None:
    backbone = on_meta(BACKBONES.build, "timm")  # model_name defaults to resnet18
    assert isinstance(backbone, TimmBackbone) and backbone.frame_wise
    assert backbone.model_name == "resnet18"
    spec = backbone.input_spec
    assert spec.image_size == (224, 224)  # timm's pretrained config
    assert (spec.mean, spec.std) == (IMAGENET_MEAN, IMAGENET_STD)
    assert backbone.out_channels == 512
    assert backbone.feature_shape(6) == (6, 7, 7)
    assert on_meta(TimmBackbone, "resnet18.tv_in1k", image_size=64).feature_shape(2) == (2, 2, 2)


def test_frame_wise_forward(tiny_resnet: TimmBackbone) -> None:
    # Backward of every registered backbone: tests/models/test_parts.py.
    torch.manual_seed(0)
    x = torch.randn(1, 3, 3, 64, 64)
    with torch.no_grad():
        out = tiny_resnet.eval()(x)
        assert out.shape == (1, 3, tiny_resnet.out_channels, 2, 2)
        assert tiny_resnet.feature_shape(3) == (3, 2, 2)
        for t in range(3):
            torch.testing.assert_close(out[:, t], tiny_resnet.forward_frames(x[:, t]))


def test_spec_from_pretrained_config_and_fixed_size_models() -> None:
    # test_vit: mean/std 0.5, 160 px, and a fixed input size that timm sets at build time.
    vit = BACKBONES.build("timm", model_name="test_vit", image_size=32)
    assert vit.input_spec.mean == (0.5,) * 3 and vit.input_spec.std == (0.5,) * 3
    assert on_meta(BACKBONES.build, "timm", model_name="test_vit").input_spec.image_size == (
        160,
        160,
    )
    out = vit(torch.randn(1, 2, 3, 32, 32))
    assert out.shape == (1, 2, vit.out_channels, *vit.feature_shape(2)[1:])
    gray = BACKBONES.build("timm", model_name="test_resnet", image_size=32, in_chans=1).eval()
    assert gray.input_spec.channels == 1 and gray.input_spec.mean == (0.5,)
    assert gray(torch.randn(1, 1, 1, 32, 32)).shape[2] == gray.out_channels


def test_reserved_and_unknown_kwargs_are_refused() -> None:
    with pytest.raises(TypeError, match="'features_only' are set by the backbone"):
        TimmBackbone("test_resnet", features_only=False)
    with pytest.raises(TypeError, match="'out_indices' are set by the backbone"):
        BACKBONES.build("timm", model_name="test_resnet", out_indices=(1,))
    with pytest.raises(
        TypeError, match="pretrained takes the path of a local checkpoint, got True"
    ):
        BACKBONES.build("timm", model_name="test_resnet", pretrained=True)
    with pytest.raises(TypeError, match=r"^timm test_resnet does not take 'bogus' as given"):
        BACKBONES.build("timm", model_name="test_resnet", bogus=1)


def test_create_model_with_a_timm_backbone() -> None:
    net = create_model(
        "timm",
        "pool",
        num_frames=2,
        backbone_args={"model_name": "test_resnet", "image_size": 64},
    )
    assert net.input_spec.image_size == (64, 64)
    clip = torch.randint(0, 256, (1, 2, 3, 80, 80), dtype=torch.uint8)
    assert net(clip).shape == (1, 1)


# --- local checkpoints -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "suffix", "dropped"),
    [
        ("resnet18", ".pth", ["fc.weight", "fc.bias"]),
        # Features model renames stem.0 -> stem_0 (a flattened Sequential).
        (
            "test_convnext",
            ".safetensors",
            ["head.norm.weight", "head.norm.bias", "head.fc.weight", "head.fc.bias"],
        ),
    ],
)
def test_whole_model_checkpoint_loads_into_features(
    name: str, suffix: str, dropped: list[str], tmp_path: Path
) -> None:
    torch.manual_seed(0)
    full = timm.create_model(name, pretrained=False).eval()
    with torch.no_grad():  # make the BN statistics count
        for module in full.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.running_mean.normal_(0, 0.1)
                module.running_var.uniform_(0.5, 1.5)
    path = tmp_path / f"{name}{suffix}"
    if suffix == ".safetensors":
        from safetensors.torch import save_file

        save_file(full.state_dict(), str(path))
    else:
        torch.save(full.state_dict(), path)
    message = rf"{path.name}: dropped \[.*\] \(not part of timm {name}'s features model\)"
    with pytest.warns(UserWarning, match=message):
        backbone = BACKBONES.build(
            "timm", model_name=name, image_size=32, pretrained=str(path)
        ).eval()
    x = torch.randn(2, 3, 32, 32)
    with torch.no_grad():
        torch.testing.assert_close(backbone.forward_frames(x), full.forward_features(x))
    with pytest.warns(UserWarning):
        assert sorted(backbone.load_pretrained(path).dropped) == sorted(dropped)


def test_checkpoint_errors_name_keys_and_shapes(tmp_path: Path) -> None:
    full = timm.create_model("test_resnet", pretrained=False)
    state = full.state_dict()
    key = next(k for k in state if k.endswith("conv1.0.weight"))
    backbone = on_meta(TimmBackbone, "test_resnet", image_size=32)

    bad = dict(state)
    bad[key] = torch.zeros(bad[key].shape[0], 1, *bad[key].shape[2:])
    torch.save(bad, tmp_path / "gray.pth")
    # Named as the file names it, and as the net does.
    message = (
        rf"gray.pth does not fit timm test_resnet: shape mismatch: '{key}' \(-> 'model.{key}'\): "
        r"file \(\d+, 1, 3, 3\), timm test_resnet \(\d+, 3, 3, 3\)"
    )
    with pytest.raises(ValueError, match=message):
        backbone.load_pretrained(tmp_path / "gray.pth")

    partial = {k: v for k, v in state.items() if not k.startswith("layer4.")}
    torch.save(partial, tmp_path / "partial.pth")
    message = r"partial.pth does not fit timm test_resnet: missing in the file: model\.layer4\..*"
    with pytest.raises(ValueError, match=message):
        backbone.load_pretrained(tmp_path / "partial.pth")


def test_a_checkpoint_of_another_depth_is_refused(tmp_path: Path) -> None:
    """resnet34's extra blocks sit in modules resnet18 has: not a head to drop, another net."""
    torch.save(timm.create_model("resnet34").state_dict(), tmp_path / "r34.pth")
    backbone = on_meta(TimmBackbone, "resnet18", image_size=32)
    message = r"r34.pth: layer1.2.conv1.weight, .* belong to modules of timm resnet18 but fit none"
    with pytest.raises(ValueError, match=message):
        backbone.load_pretrained(tmp_path / "r34.pth")


def test_match_checkpoint_keys() -> None:
    own = ["stem_0.weight", "stages_1.blocks.0.conv_dw.weight", "model.cls_token", "bn1.weight"]
    file_keys = [
        "stem.0.weight",
        "stages.1.blocks.0.conv_dw.weight",
        "cls_token",
        "bn1.weight",
        "head.fc.weight",
    ]
    assert match_checkpoint_keys(own, file_keys) == {
        "stem.0.weight": "stem_0.weight",
        "stages.1.blocks.0.conv_dw.weight": "stages_1.blocks.0.conv_dw.weight",
        "cls_token": "model.cls_token",
        "bn1.weight": "bn1.weight",
    }
    # Ambiguous after normalisation: left unmatched rather than guessed.
    assert match_checkpoint_keys(["a_b.weight"], ["a.b.weight", "a_b_.weight", "a.b_weight"]) == {}
