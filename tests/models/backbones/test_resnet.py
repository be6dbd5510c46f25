"""ResNet-18/34/50 trunks against torchvision's own builders, and torchvision weights files.

The three depths are one class: it runs on the CPU at depth 18; 34 and 50 are checked on the
meta device (layouts, counts, shapes, which files fit), where nothing is computed.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn
from torchvision import models as tv

from tests.models.helpers import num_params, on_meta, random_like, shapes
from ttczoo.models import Backbone
from ttczoo.models.backbones import ResNet, ResNet18, ResNet34, ResNet50
from ttczoo.models.parts import BACKBONES

RESNETS = {
    "resnet18": (tv.resnet18, ResNet18, 18, 512),
    "resnet34": (tv.resnet34, ResNet34, 34, 512),
    "resnet50": (tv.resnet50, ResNet50, 50, 2048),
}
# Feature-part parameters: torchvision's totals (11,689,512 / 21,797,672 / 25,557,032) less fc.
RESNET_PARAMS = {"resnet18": 11_176_512, "resnet34": 21_284_672, "resnet50": 23_508_032}


@pytest.fixture(scope="module")
def resnet18() -> ResNet:
    torch.manual_seed(0)
    return BACKBONES.build("resnet18", image_size=32).eval()


@pytest.mark.parametrize("name", sorted(RESNETS))
def test_resnet_matches_torchvision_layout_and_count(name: str) -> None:
    builder, cls, depth, channels = RESNETS[name]
    reference = on_meta(builder)
    expected = {k: s for k, s in shapes(reference.state_dict()).items() if not k.startswith("fc.")}
    backbone = on_meta(BACKBONES.build, name)
    assert type(backbone) is cls and isinstance(backbone, ResNet) and backbone.depth == depth
    assert list(shapes(backbone.state_dict()).items()) == list(expected.items())  # same order
    assert not hasattr(backbone, "fc") and not hasattr(backbone, "avgpool")
    assert num_params(backbone) == num_params(reference) - num_params(reference.fc)
    assert num_params(backbone) == RESNET_PARAMS[name]
    assert backbone.out_channels == channels and backbone.frame_wise
    assert backbone.input_spec.image_size == (224, 224)
    assert backbone.feature_shape(6) == (6, 7, 7) == Backbone.feature_shape(backbone, 6)
    assert BACKBONES.accepted_kwargs(name) == ["image_size", "pretrained"]
    assert shapes(on_meta(ResNet, depth).state_dict()) == shapes(backbone.state_dict())


def test_resnet_refuses_another_depth() -> None:
    with pytest.raises(ValueError, match=r"depth must be one of \[18, 34, 50\], got 101"):
        ResNet(101)


@pytest.mark.parametrize("size", [1, 31, 33, 50, 64, 224])
def test_resnet_feature_shape_formula(size: int) -> None:
    backbone = on_meta(BACKBONES.build, "resnet18", image_size=size)
    assert backbone.feature_shape(2) == Backbone.feature_shape(backbone, 2)


def test_resnet18_is_frame_wise(resnet18: ResNet) -> None:
    # Forward and backward of every registered backbone: tests/models/test_parts.py.
    torch.manual_seed(0)
    x = torch.randn(1, 3, 3, 32, 32)
    with torch.no_grad():
        out = resnet18(x)
        assert out.shape == (1, 3, 512, 1, 1)
        for t in range(3):
            torch.testing.assert_close(out[:, t], resnet18.forward_frames(x[:, t]))


# --- torchvision weights files ---------------------------------------------------------------


def torchvision_file(name: str, path: Path) -> tuple[nn.Module, dict[str, torch.Tensor]]:
    """torchvision's ResNet with random values, and its state dict saved (fc.* and all)."""
    builder = RESNETS[name][0]
    reference = on_meta(builder).to_empty(device="cpu").eval()
    state = random_like(reference.state_dict())
    reference.load_state_dict(state)
    torch.save(state, path)
    return reference, state


def test_resnet18_loads_torchvision_state_dict(resnet18: ResNet, tmp_path: Path) -> None:
    reference, _ = torchvision_file("resnet18", tmp_path / "resnet18.pth")
    assert resnet18.load_pretrained(tmp_path / "resnet18.pth") == ([], [])  # fc.* ignored
    x = torch.randn(2, 3, 32, 32)
    with torch.no_grad():
        trunk = nn.Sequential(*list(reference.children())[:-2])  # torchvision's own modules
        torch.testing.assert_close(resnet18.forward_frames(x), trunk(x))


@pytest.mark.slow
def test_resnet50_loads_torchvision_state_dict(tmp_path: Path) -> None:
    reference, _ = torchvision_file("resnet50", tmp_path / "resnet50.pth")
    backbone = BACKBONES.build("resnet50", image_size=64, pretrained=str(tmp_path / "resnet50.pth"))
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        trunk = nn.Sequential(*list(reference.children())[:-2])
        torch.testing.assert_close(backbone.eval().forward_frames(x), trunk(x))


@pytest.mark.parametrize("name", ["resnet34", "resnet50"])
def test_deeper_resnets_take_torchvision_state_dicts(name: str) -> None:
    """On the meta device the load checks every key and shape and copies nothing."""
    builder = RESNETS[name][0]
    state = {
        k: torch.empty(v.shape, dtype=v.dtype) for k, v in on_meta(builder).state_dict().items()
    }
    backbone = on_meta(BACKBONES.build, name)
    report = backbone.load_pretrained(state)  # fc.* is ignored without a word
    assert report == ([], [])
    other = "resnet50" if name == "resnet34" else "resnet34"
    with pytest.raises(
        ValueError, match=rf"does not fit ResNet-{RESNETS[other][2]}: shape mismatch"
    ):
        on_meta(BACKBONES.build, other).load_pretrained(state)


def test_resnet_reports_keys_and_refuses_another_depth(resnet18: ResNet, tmp_path: Path) -> None:
    state = dict(resnet18.state_dict())
    del state["layer4.1.bn2.running_var"]
    state["layer5.0.conv1.weight"] = torch.zeros(1)
    torch.save(state, tmp_path / "partial.pth")
    backbone = BACKBONES.build("resnet18", image_size=32)
    # Keys of a deeper net are refused, named...
    message = r"partial.pth does not fit ResNet-18: not in ResNet-18: layer5.0.conv1.weight"
    with pytest.raises(ValueError, match=message):
        backbone.load_pretrained(tmp_path / "partial.pth")
    # ...and so is a ResNet-34 file, whose extra blocks have shapes a ResNet-18 also has.
    r34 = on_meta(tv.resnet34).state_dict()
    torch.save({k: torch.zeros(v.shape) for k, v in r34.items()}, tmp_path / "r34.pth")
    message = r"r34.pth does not fit ResNet-18: not in ResNet-18: layer1.2"
    with pytest.raises(ValueError, match=message):
        backbone.load_pretrained(tmp_path / "r34.pth")
    # Missing keys alone are left at their initial values, with a warning.
    del state["layer5.0.conv1.weight"]
    torch.save(state, tmp_path / "partial.pth")
    message = (
        r"partial.pth: loaded ResNet-18 with missing keys \['layer4.1.bn2.running_var'\] "
        r"\(left at their initial values\)$"
    )
    with pytest.warns(UserWarning, match=message):
        report = backbone.load_pretrained(tmp_path / "partial.pth")
    assert report == (["layer4.1.bn2.running_var"], [])
    torch.testing.assert_close(
        backbone.layer4[1].bn2.running_mean, state["layer4.1.bn2.running_mean"]
    )

    r50 = on_meta(tv.resnet50).state_dict()
    torch.save(
        {k: torch.zeros(v.shape) for k, v in r50.items() if k.startswith("layer1.0.")},
        tmp_path / "r50.pth",
    )
    message = (
        r"r50.pth does not fit ResNet-18: shape mismatch: 'layer1.0.conv1.weight': "
        r"file \(64, 64, 1, 1\), ResNet-18 \(64, 64, 3, 3\)"
    )
    with pytest.raises(ValueError, match=message):
        backbone.load_pretrained(tmp_path / "r50.pth")
    torch.save({"backbone.conv1.weight": torch.zeros(1)}, tmp_path / "foreign.pth")
    message = (
        r"foreign.pth: no key such as 'conv1.weight', so these are not ResNet-18 weights "
        r"\(first keys: backbone.conv1.weight\)"
    )
    with pytest.raises(ValueError, match=message):
        backbone.load_pretrained(tmp_path / "foreign.pth")
