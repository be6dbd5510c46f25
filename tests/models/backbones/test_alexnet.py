"""AlexNet against torchvision's own builder, and its torchvision-format weights files."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torchvision import models as tv

from tests.models.helpers import num_params, on_meta, random_like, shapes
from ttczoo.models import Backbone, LoadReport
from ttczoo.models.backbones import AlexNet
from ttczoo.models.parts import BACKBONES


@pytest.fixture(scope="module")
def alexnet() -> AlexNet:
    torch.manual_seed(0)
    return AlexNet(image_size=64).eval()


def test_alexnet_matches_torchvision_layout_and_count() -> None:
    reference = on_meta(tv.alexnet).features
    backbone = on_meta(AlexNet)
    assert shapes(backbone.features.state_dict()) == shapes(reference.state_dict())
    assert [repr(m) for m in backbone.features] == [repr(m) for m in reference]
    assert num_params(backbone) == num_params(reference) == 2_469_696
    assert backbone.out_channels == 256 and backbone.frame_wise
    assert BACKBONES.get("alexnet") is AlexNet
    assert BACKBONES.accepted_kwargs("alexnet") == ["image_size", "pretrained"]


def test_alexnet_at_224_gives_256x6x6() -> None:
    backbone = on_meta(AlexNet)
    assert backbone.feature_shape(6) == (6, 6, 6) == Backbone.feature_shape(backbone, 6)
    frames = backbone.forward_frames(torch.zeros(1, 3, 224, 224, device="meta"))
    assert frames.shape == (1, 256, 6, 6)


@pytest.mark.parametrize("size", [63, 64, 100, 127, 224])
def test_alexnet_feature_shape_formula(size: int) -> None:
    backbone = on_meta(AlexNet, image_size=size)
    assert backbone.feature_shape(2) == Backbone.feature_shape(backbone, 2)


def test_alexnet_refuses_too_small_images() -> None:
    with pytest.raises(ValueError, match="image_size must be >= 63 .*got 62"):
        AlexNet(image_size=62)


@pytest.mark.parametrize("num_frames", [1, 2, 9])
def test_alexnet_is_frame_wise(alexnet: AlexNet, num_frames: int) -> None:
    torch.manual_seed(num_frames)
    x = torch.randn(2, num_frames, 3, 64, 64, requires_grad=True)
    out = alexnet(x)
    assert out.shape == (2, num_frames, 256, 1, 1)
    torch.testing.assert_close(out[:, -1], alexnet.forward_frames(x[:, -1]))
    out.sum().backward()
    assert x.grad is not None and x.grad[:, 0].abs().sum() > 0


# --- pretrained weights from a local file ----------------------------------------------------


@pytest.fixture(scope="module")
def alexnet_file(tmp_path_factory) -> tuple[Path, dict[str, torch.Tensor]]:
    """A torchvision-format AlexNet state dict; ``classifier.1/4`` (4096 x 9216, ...) left out."""
    layout = on_meta(tv.alexnet).state_dict()
    state = random_like(
        {k: v for k, v in layout.items() if "classifier.1" not in k and "classifier.4" not in k}
    )
    path = tmp_path_factory.mktemp("alexnet") / "alexnet.pth"
    torch.save(state, path)
    return path, state


def test_alexnet_loads_torchvision_state_dict(alexnet_file) -> None:
    path, state = alexnet_file
    backbone = BACKBONES.build("alexnet", image_size=64, pretrained=str(path)).eval()
    reference = on_meta(tv.alexnet).features.to_empty(device="cpu")
    reference.load_state_dict(
        {k.removeprefix("features."): v for k, v in state.items() if k.startswith("features.")}
    )
    x = torch.randn(3, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(backbone.forward_frames(x), reference(x))
    assert backbone.load_pretrained(path) == LoadReport([], [])  # classifier.* ignored silently


def test_alexnet_reports_missing_and_unexpected_keys(alexnet_file, tmp_path: Path) -> None:
    _, state = alexnet_file
    state = {k: v for k, v in state.items() if k != "features.10.bias"}
    state["extra.weight"] = torch.zeros(1)
    torch.save(state, tmp_path / "partial.pth")
    backbone = AlexNet(image_size=64)
    # A key with no place in the net means another architecture: refused, named.
    with pytest.raises(
        ValueError, match=r"partial.pth does not fit AlexNet: not in AlexNet: extra.weight"
    ):
        backbone.load_pretrained(tmp_path / "partial.pth")
    del state["extra.weight"]
    torch.save(state, tmp_path / "partial.pth")
    with pytest.warns(
        UserWarning, match=r"loaded AlexNet with missing keys \['features.10.bias'\]"
    ):
        report = backbone.load_pretrained(tmp_path / "partial.pth")
    assert report == (["features.10.bias"], [])
    torch.testing.assert_close(backbone.features[8].bias, state["features.8.bias"])


def test_alexnet_refuses_shape_mismatch(alexnet_file, tmp_path: Path) -> None:
    _, state = alexnet_file
    state = {**state, "features.3.weight": torch.zeros(192, 64, 3, 3)}
    torch.save(state, tmp_path / "bad.pth")
    message = (
        r"bad.pth does not fit AlexNet: shape mismatch: 'features.3.weight': "
        r"file \(192, 64, 3, 3\), AlexNet \(192, 64, 5, 5\)"
    )
    with pytest.raises(ValueError, match=message):
        on_meta(AlexNet, image_size=64, pretrained=str(tmp_path / "bad.pth"))
