"""VGG-16 against torchvision's layout, and its torchvision-format weights files."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import torch

from tests.models.helpers import num_params, on_meta, shapes
from ttczoo.models import Backbone, LoadReport
from ttczoo.models.backbones import VGG16
from ttczoo.models.parts import BACKBONES


def test_vgg16_matches_torchvision_layout() -> None:
    tv_vgg = pytest.importorskip("torchvision.models.vgg")
    backbone = on_meta(VGG16)
    # torchvision's own builder of vgg16().features, without the 120M-value classifier.
    reference = on_meta(tv_vgg.make_layers, tv_vgg.cfgs["D"], batch_norm=False)
    assert shapes(backbone.features.state_dict()) == shapes(reference.state_dict())
    assert [repr(m) for m in backbone.features] == [repr(m) for m in reference]
    assert len(backbone.features) == 31
    assert num_params(backbone) == 14_714_688
    assert next(iter(backbone.state_dict())) == "features.0.weight"
    assert BACKBONES.get("vgg16") is VGG16
    assert BACKBONES.accepted_kwargs("vgg16") == ["image_size", "pretrained"]
    assert backbone.out_channels == 512 and backbone.frame_wise


def test_vgg16_at_224_gives_512x7x7() -> None:
    backbone = on_meta(VGG16)
    assert backbone.input_spec.image_size == (224, 224)
    assert backbone.feature_shape(6) == (6, 7, 7) == Backbone.feature_shape(backbone, 6)
    frames = backbone.forward_frames(torch.zeros(1, 3, 224, 224, device="meta"))
    assert frames.shape == (1, 512, 7, 7)


@pytest.mark.slow
def test_vgg16_at_224_gives_512x7x7_on_the_cpu() -> None:
    backbone = VGG16().eval()
    with torch.no_grad():
        assert backbone.forward_frames(torch.zeros(1, 3, 224, 224)).shape == (1, 512, 7, 7)


@pytest.mark.parametrize("size", [32, 50, 63, 100])
def test_vgg16_feature_shape_formula(size: int) -> None:
    backbone = on_meta(VGG16, image_size=size)
    assert backbone.feature_shape(2) == Backbone.feature_shape(backbone, 2)


def test_vgg16_refuses_too_small_images() -> None:
    with pytest.raises(ValueError, match="image_size must be >= 32 .*got 31"):
        VGG16(image_size=31)


# --- pretrained weights from a local file ----------------------------------------------------


@pytest.fixture(scope="module")
def vgg_state() -> dict[str, torch.Tensor]:
    """A torchvision-format state dict with the paper's 20-way (VOC) classifier."""
    torch.manual_seed(1)
    state = {f"features.{k}": v for k, v in VGG16(image_size=32).features.state_dict().items()}
    # A real file also holds classifier.0/3 (4096 x 25088, ...); the 20-way layer is enough here.
    state["classifier.6.weight"] = torch.zeros(20, 4096)
    state["classifier.6.bias"] = torch.zeros(20)
    return state


@pytest.fixture(scope="module")
def vgg_file(vgg_state, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("vgg") / "vgg16_voc.pth"
    torch.save(vgg_state, path)
    return path


def test_pretrained_vgg16_loads_features_and_ignores_classifier(vgg_state, vgg_file) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the classifier is ignored without a word
        backbone = BACKBONES.build("vgg16", image_size=32, pretrained=str(vgg_file))
    torch.testing.assert_close(backbone.features[28].bias, vgg_state["features.28.bias"])
    torch.testing.assert_close(backbone.features[0].weight, vgg_state["features.0.weight"])
    assert backbone.load_pretrained(vgg_file) == LoadReport([], [])


def test_pretrained_vgg16_reports_missing_and_unexpected_keys(vgg_state, tmp_path: Path) -> None:
    state = {k: v for k, v in vgg_state.items() if k != "features.28.bias"}
    state["extra.weight"] = torch.zeros(1)
    path = tmp_path / "partial.pth"
    torch.save(state, path)
    backbone = VGG16(image_size=32)
    # A key with no place in the net means another architecture: refused, named.
    with pytest.raises(ValueError, match=r"partial.pth does not fit VGG-16: not in VGG-16: extra"):
        backbone.load_pretrained(path)
    del state["extra.weight"]
    torch.save(state, path)
    with pytest.warns(UserWarning, match=r"loaded VGG-16 with missing keys \['features.28.bias'\]"):
        report = backbone.load_pretrained(path)
    assert report == (["features.28.bias"], [])
    torch.testing.assert_close(backbone.features[26].bias, vgg_state["features.26.bias"])


def test_pretrained_vgg16_refuses_shape_mismatch(vgg_state, tmp_path: Path) -> None:
    state = dict(vgg_state)
    state["features.0.weight"] = torch.zeros(64, 1, 3, 3)  # a gray-input VGG
    path = tmp_path / "gray.pth"
    torch.save(state, path)
    message = (
        r"gray.pth does not fit VGG-16: shape mismatch: 'features.0.weight': "
        r"file \(64, 1, 3, 3\), VGG-16 \(64, 3, 3, 3\)"
    )
    with pytest.raises(ValueError, match=message):
        on_meta(VGG16, image_size=32, pretrained=str(path))


def test_pretrained_vgg16_refuses_a_foreign_state_dict(tmp_path: Path) -> None:
    path = tmp_path / "multistream.pth"
    torch.save({"rgb_net.0.0.weight": torch.zeros(64, 3, 3, 3)}, path)
    message = (
        r"multistream.pth: no .*, so these are not VGG-16 weights "
        r"\(first keys: rgb_net.0.0.weight\)"
    )
    with pytest.raises(ValueError, match=message):
        VGG16(image_size=32, pretrained=str(path))
    with pytest.raises(FileNotFoundError, match="weights not found: .*nowhere.pth"):
        VGG16(image_size=32, pretrained=str(tmp_path / "nowhere.pth"))
