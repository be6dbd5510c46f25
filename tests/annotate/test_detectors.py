"""Detectors: HOG runs offline, Faster R-CNN loads a local state dict (no downloads)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.annotate.helpers import FakeHOG
from ttczoo.annotate.detectors import (
    FasterRCNNDetector,
    HOGDetector,
    PersonDetector,
    hog_descriptor_class,
    make_detector,
)


def _image(height=160, width=200):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 60, (height, width, 3), dtype=np.uint8)
    img[30:150, 80:120] = 200  # a bright upright block, roughly person-shaped
    return img


needs_hog = pytest.mark.skipif(
    hog_descriptor_class() is None, reason="this OpenCV build has no HOGDescriptor (OpenCV 5)"
)


@needs_hog
def test_hog_runs_and_scores_in_unit_interval():
    detector = make_detector("hog", max_width=160)
    assert isinstance(detector, PersonDetector)
    boxes = detector(_image())
    assert boxes.ndim == 2 and boxes.shape[1] == 5
    assert ((boxes[:, 4] > 0) & (boxes[:, 4] < 1)).all()
    assert (boxes[:, 2] <= 200).all() and (boxes[:, 3] <= 160).all()
    assert HOGDetector()(np.zeros((40, 30, 3), np.uint8)).shape == (0, 5)  # below one window


def test_hog_missing_is_explained(monkeypatch):
    import ttczoo.annotate.detectors as detectors

    monkeypatch.setattr(detectors, "hog_descriptor_class", lambda: None)
    with pytest.raises(RuntimeError, match="no HOGDescriptor.*opencv-python-headless<5"):
        make_detector("hog")


def test_unknown_detector():
    with pytest.raises(ValueError, match="unknown detector 'yolo'; choose from hog, frcnn"):
        make_detector("yolo")


def test_faster_rcnn_loads_a_local_state_dict(tmp_path):
    torch = pytest.importorskip("torch")
    from torchvision.models.detection import fasterrcnn_mobilenet_v3_large_320_fpn

    torch.manual_seed(0)
    model = fasterrcnn_mobilenet_v3_large_320_fpn(weights=None, weights_backbone=None)
    path = tmp_path / "frcnn.pt"
    torch.save(model.state_dict(), path)
    detector = make_detector(
        "frcnn", weights=path, arch="mobilenet_v3_large_320_fpn", min_size=64, max_size=96
    )
    for name, value in detector.model.state_dict().items():
        assert torch.equal(value, model.state_dict()[name]), name
    boxes = detector(_image(64, 80))
    assert boxes.ndim == 2 and boxes.shape[1] == 5


def test_faster_rcnn_bad_weights(tmp_path):
    torch = pytest.importorskip("torch")
    with pytest.raises(FileNotFoundError, match="weights file not found"):
        FasterRCNNDetector(tmp_path / "missing.pt")
    torch.save({"model": {"not_a_key": torch.zeros(1)}}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match=r"bad\.pt: not a fasterrcnn_mobilenet_v3_large_320_fpn"):
        FasterRCNNDetector(tmp_path / "bad.pt", arch="mobilenet_v3_large_320_fpn")
    with pytest.raises(ValueError, match="unknown Faster R-CNN arch"):
        FasterRCNNDetector(tmp_path / "bad.pt", arch="vgg")
    # Not a torch file, a bare tensor, a pickled module: a clean message naming the file.
    (tmp_path / "text.pt").write_text("not weights")
    torch.save(torch.zeros(3), tmp_path / "tensor.pt")
    torch.save(torch.nn.Linear(2, 2), tmp_path / "module.pt")
    for name, message in (
        ("text.pt", "that loads without unpickling code"),
        ("tensor.pt", "holds a Tensor, not a"),
        ("module.pt", "that loads without unpickling code"),
    ):
        with pytest.raises(ValueError, match=rf"{name}: .*{message}"):
            FasterRCNNDetector(tmp_path / name, arch="mobilenet_v3_large_320_fpn")


@pytest.fixture
def fake_hog(monkeypatch):
    import ttczoo.annotate.detectors as detectors

    fake = FakeHOG()
    monkeypatch.setattr(detectors, "hog_descriptor_class", lambda: fake)
    return fake


@pytest.mark.parametrize(
    ("kwargs", "seen", "factor"),
    [
        ({"upscale": 2}, (224, 300), 2.0),  # enlarged, boxes divided by 2
        ({"upscale": 1.25}, (140, 188), 1.25),
        ({"upscale": None}, (256, 343), 256 / 112),  # auto: twice the 128 px window tall
        ({"upscale": 8, "max_width": 600}, (448, 600), 4.0),  # max_width caps the enlarged width
    ],
)
def test_hog_upscale_maps_boxes_back(fake_hog, kwargs, seen, factor):
    detector = make_detector("hog", **kwargs)
    boxes = detector(_image(112, 150))
    assert fake_hog.shapes == [seen]
    score = 1 / (1 + np.exp(-2.0 * 1.5))  # unchanged by the upscale
    expected = [40 / factor, 60 / factor, 104 / factor, min(188 / factor, 112), score]
    np.testing.assert_allclose(boxes, [expected])


def test_hog_default_keeps_frames_and_still_shrinks_wide_ones(fake_hog):
    assert make_detector("hog")(_image(112, 150)).shape == (0, 5)  # below one window
    assert make_detector("hog", upscale=0.5)(_image(200, 300)).shape == (0, 5)
    assert fake_hog.shapes == []  # no detection run on either
    make_detector("hog")(_image(130, 150))
    assert fake_hog.shapes == [(130, 150)]  # as it is
    boxes = make_detector("hog", max_width=320)(_image(400, 640))
    assert fake_hog.shapes[-1] == (200, 320)
    np.testing.assert_allclose(boxes[0, :4], [80, 120, 208, 376])


@pytest.mark.parametrize("bad", [0, -1.5, float("nan"), float("inf"), "big"])
def test_hog_invalid_upscale(fake_hog, bad):
    with pytest.raises(ValueError, match=f"HOG upscale must be a number > 0.*got {bad!r}"):
        make_detector("hog", upscale=bad)


@needs_hog
def test_hog_upscale_finds_boxes_on_small_frames_in_original_pixels():
    img = _image(112, 150)
    assert HOGDetector()(img).shape == (0, 5)  # 112 px: below HOG's 128 px window
    boxes = HOGDetector(upscale=2)(img)
    assert boxes.ndim == 2 and boxes.shape[1] == 5
    assert (boxes[:, [0, 2]] <= 150).all() and (boxes[:, [1, 3]] <= 112).all()
    assert repr(HOGDetector(upscale=None)) == "HOGDetector(max_width=640, upscale=auto)"
