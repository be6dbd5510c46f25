"""Person detectors: an image in, boxes ``x1 y1 x2 y2 score`` (original pixels) out.

- ``hog``: OpenCV's HOG + linear SVM people detector (Dalal & Triggs 2005; the model ships with
  OpenCV, nothing downloads). OpenCV 5 moved it to the contrib module ``xobjdetect``: it needs
  ``opencv-python-headless<5`` or ``opencv-contrib-python-headless``. Its SVM margins are
  mapped to scores in (0, 1) with ``score = sigmoid(margin_scale · margin)``; with the default
  ``margin_scale = 2`` the paper's 0.8 threshold keeps detections whose margin exceeds 0.69.
  Its window is 64×128 px: ``upscale`` enlarges small frames so that near people are found.
- ``frcnn``: torchvision's Faster R-CNN (COCO, person = class 1) built without any pretrained
  weights and loaded from a local state-dict file the user gives (e.g. torchvision's
  ``fasterrcnn_resnet50_fpn_coco-258fb6c6.pth``); ``arch`` picks the ResNet-50 FPN or the smaller
  MobileNet-v3 320 FPN variant.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from ttczoo.data.errors import DataError

__all__ = [
    "DETECTORS",
    "FasterRCNNDetector",
    "HOGDetector",
    "PersonDetector",
    "hog_descriptor_class",
    "make_detector",
]


@runtime_checkable
class PersonDetector(Protocol):
    """Anything that maps an (H, W, 3) uint8 RGB image to (n, 5) boxes with scores."""

    def __call__(self, image_rgb: np.ndarray) -> np.ndarray: ...


def hog_descriptor_class():
    """OpenCV's ``HOGDescriptor`` (main module in 4.x, ``xobjdetect`` in 5.x contrib) or None."""
    for module in (cv2, getattr(cv2, "xobjdetect", None)):
        found = getattr(module, "HOGDescriptor", None)
        if found is not None:
            return found
    return None


_AUTO_HEIGHT = 2 * 128  # upscale=None: frames at least twice HOG's window height


def _positive_factor(value) -> float:
    try:
        factor = float(value)
    except (TypeError, ValueError):
        factor = float("nan")
    if not (0 < factor < float("inf")):
        raise ValueError(f"HOG upscale must be a number > 0 (None: automatic), got {value!r}")
    return factor


class HOGDetector:
    """OpenCV's default HOG people detector.

    HOG slides a fixed 64×128 px window over an image pyramid that only ever shrinks the image,
    so a person must stand at least about 128 px tall to be found: on small frames (e.g. 112 px
    synthetic ones) nobody near is detected at all. ``upscale`` enlarges such frames first.

    Args:
        max_width: Images wider than this are shrunk before detection (HOG's 64×128 window
            then finds people who stand close); boxes are scaled back. It also caps the width
            that ``upscale`` enlarges a frame to.
        win_stride: Sliding-window step in pixels.
        scale: Image pyramid factor.
        margin_scale: Slope of the margin → score logistic (see the module docstring).
        upscale: Enlarge frames this many times (``cv2.INTER_CUBIC``) before detection; boxes
            come back in the original pixels (``x1 y1 x2 y2`` divided by the factor, scores
            unchanged). ``1`` (default) leaves frames as they are; ``None`` picks
            ``max(1, 256 / height)``, so the frame is at least twice the window's 128 px tall.
            The enlarged width never exceeds ``max_width``.
    """

    name = "hog"

    def __init__(
        self,
        *,
        max_width: int = 640,
        win_stride: int = 8,
        scale: float = 1.05,
        margin_scale: float = 2.0,
        upscale: float | None = 1.0,
    ) -> None:
        self.max_width, self.win_stride, self.scale = int(max_width), int(win_stride), scale
        self.margin_scale = float(margin_scale)
        self.upscale = None if upscale is None else _positive_factor(upscale)
        hog_class = hog_descriptor_class()
        if hog_class is None:
            raise RuntimeError(
                f"OpenCV {cv2.__version__} has no HOGDescriptor (OpenCV 5 moved it to the "
                "contrib module xobjdetect): install opencv-python-headless<5 or "
                "opencv-contrib-python-headless, or use --detector frcnn / --boxes"
            )
        self._hog = hog_class()
        self._hog.setSVMDetector(hog_class.getDefaultPeopleDetector())

    def __call__(self, image_rgb: np.ndarray) -> np.ndarray:
        image = np.asarray(image_rgb)
        height, width = image.shape[:2]
        upscale = self.upscale
        if upscale is None:  # automatic: at least twice the 128 px window tall
            upscale = max(1.0, _AUTO_HEIGHT / height)
        factor = min(upscale, self.max_width / width)
        if factor != 1.0:
            size = (max(1, round(width * factor)), max(1, round(height * factor)))
            method = cv2.INTER_CUBIC if factor > 1.0 else cv2.INTER_AREA
            image = cv2.resize(image, size, interpolation=method)
        if image.shape[0] < 128 or image.shape[1] < 64:  # smaller than one detection window
            return np.zeros((0, 5))
        gray = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
        stride = (self.win_stride, self.win_stride)
        rects, margins = self._hog.detectMultiScale(
            gray, winStride=stride, padding=(8, 8), scale=self.scale
        )
        if len(rects) == 0:
            return np.zeros((0, 5))
        rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4) / factor
        margins = np.asarray(margins, dtype=np.float64).reshape(-1)
        scores = 1.0 / (1.0 + np.exp(-self.margin_scale * margins))
        x1, y1 = rects[:, 0], rects[:, 1]
        boxes = np.stack([x1, y1, x1 + rects[:, 2], y1 + rects[:, 3], scores], axis=1)
        boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(0, width)
        boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(0, height)
        return boxes

    def __repr__(self) -> str:
        upscale = "auto" if self.upscale is None else f"{self.upscale:g}"
        return f"HOGDetector(max_width={self.max_width}, upscale={upscale})"


_FRCNN_ARCHS = {
    "resnet50_fpn": "fasterrcnn_resnet50_fpn",
    "mobilenet_v3_large_320_fpn": "fasterrcnn_mobilenet_v3_large_320_fpn",
    "mobilenet_v3_large_fpn": "fasterrcnn_mobilenet_v3_large_fpn",
}
_PERSON = 1  # COCO category id in torchvision's detection models


class FasterRCNNDetector:
    """torchvision Faster R-CNN from a local weights file; keeps the person class.

    Args:
        weights: A state dict (``torch.save(model.state_dict())``; a dict holding it under
            ``model`` or ``state_dict`` also works), loaded with ``weights_only=True``.
        arch: ``resnet50_fpn`` (default), ``mobilenet_v3_large_fpn`` or
            ``mobilenet_v3_large_320_fpn``.
        device: Torch device.
        num_classes: Classes of the weights (91 for torchvision's COCO models).
        **model_kwargs: Passed to the torchvision builder (e.g. ``min_size``, ``max_size``,
            ``box_score_thresh``).
    """

    name = "frcnn"

    def __init__(
        self,
        weights: str | Path,
        *,
        arch: str = "resnet50_fpn",
        device: str = "cpu",
        num_classes: int = 91,
        **model_kwargs,
    ) -> None:
        import torch
        import torchvision.models.detection as detection

        if arch not in _FRCNN_ARCHS:
            raise ValueError(
                f"unknown Faster R-CNN arch {arch!r}; choose from {', '.join(_FRCNN_ARCHS)}"
            )
        weights = Path(weights)
        if not weights.is_file():
            raise FileNotFoundError(f"Faster R-CNN weights file not found: {weights}")
        builder = getattr(detection, _FRCNN_ARCHS[arch])
        model = builder(
            weights=None, weights_backbone=None, num_classes=num_classes, **model_kwargs
        )
        try:
            state = torch.load(weights, map_location="cpu", weights_only=True)
        except Exception as e:  # not a torch file, or a pickle beyond plain tensors
            raise DataError(
                f"{weights}: not a {_FRCNN_ARCHS[arch]} state dict that loads without "
                f"unpickling code ({type(e).__name__}: {str(e).splitlines()[0][:200]})"
            ) from None
        for key in ("model", "state_dict"):
            if isinstance(state, dict) and isinstance(state.get(key), dict):
                state = state[key]
        if not isinstance(state, dict):
            raise DataError(
                f"{weights}: holds a {type(state).__name__}, not a {_FRCNN_ARCHS[arch]} state dict"
            )
        try:
            model.load_state_dict(state)
        except RuntimeError as e:
            raise DataError(
                f"{weights}: not a {_FRCNN_ARCHS[arch]} state dict with {num_classes} classes "
                f"({str(e).splitlines()[0]}...)"
            ) from None
        self.arch, self.device = arch, torch.device(device)
        self.model = model.eval().to(self.device)

    def __call__(self, image_rgb: np.ndarray) -> np.ndarray:
        import torch

        image = torch.from_numpy(np.ascontiguousarray(image_rgb)).to(self.device)
        image = image.permute(2, 0, 1).float().div_(255)
        with torch.inference_mode():
            out = self.model([image])[0]
        person = out["labels"] == _PERSON
        boxes = out["boxes"][person].cpu().double().numpy()
        scores = out["scores"][person].cpu().double().numpy()
        return np.concatenate([boxes.reshape(-1, 4), scores.reshape(-1, 1)], axis=1)

    def __repr__(self) -> str:
        return f"FasterRCNNDetector(arch={self.arch!r})"


#: Detector names for :func:`make_detector` and ``--detector``.
DETECTORS = {"hog": HOGDetector, "frcnn": FasterRCNNDetector}


def make_detector(name: str, **kwargs) -> PersonDetector:
    """A detector by name (``hog`` or ``frcnn``) with its keyword arguments."""
    if name not in DETECTORS:
        raise ValueError(f"unknown detector {name!r}; choose from {', '.join(DETECTORS)}")
    return DETECTORS[name](**kwargs)
