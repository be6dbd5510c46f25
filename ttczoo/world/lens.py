"""From the rendered canvas to the recorded image: camera sway and lens distortion.

World version 3 renders each frame with the camera's mean pose into a canvas a little larger
than the image (same focal length), then resamples it once per frame:

    final pixel --undistort--> ideal ray (swayed camera) --sway R--> mean-camera ray --> canvas

A rotation about the optical centre is an exact homography, so the sway costs one
``cv2.remap``; the same model maps ground-truth points forward (canvas -> image) for the boxes
and the in-view test. Distortion is OpenCV's radial term ``x_rec = x_ideal * (1 + k1 r^2)`` on
normalised coordinates (``k1 < 0`` is the barrel of wide-angle webcams), so a calibration
file's ``distortion: [k1, 0, 0, 0, 0]`` describes it.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = ["FrameWarp", "canvas_margin"]

#: Largest canvas margin as a share of the image size; pixels beyond it are mirrored in.
MAX_MARGIN = 0.25


class FrameWarp:
    """Resamples canvases of one camera into recorded frames.

    Args:
        image_size: Side of the recorded (square) image.
        margin_px: Canvas margin on each side (canvas side ``image_size + 2 * margin_px``).
        focal_px: Focal length of both (the canvas only sees more around the image).
        k1: OpenCV's first radial distortion coefficient (negative: barrel).
    """

    def __init__(self, image_size: int, margin_px: int, focal_px: float, k1: float = 0.0) -> None:
        self.size, self.margin, self.focal, self.k1 = image_size, margin_px, focal_px, k1
        c = np.arange(image_size, dtype=np.float64) + 0.5 - image_size / 2
        xd, yd = np.meshgrid(c / focal_px, c / focal_px)
        scale = _undistort_scale(np.hypot(xd, yd), k1)
        # Rays of the recorded pixels in the swayed camera (x right, y up, z forward).
        self._rays = np.stack([xd * scale, -yd * scale, np.ones_like(xd)], -1).reshape(-1, 3)

    @property
    def canvas_size(self) -> int:
        return self.size + 2 * self.margin

    def maps(self, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """cv2.remap maps (float32, (S, S)) for a swayed-to-mean camera ``rotation (3, 3)``."""
        d = self._rays @ rotation.T
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.canvas_size / 2 + self.focal * d[:, 0] / d[:, 2] - 0.5
            v = self.canvas_size / 2 - self.focal * d[:, 1] / d[:, 2] - 0.5
        shape = (self.size, self.size)
        return u.reshape(shape).astype(np.float32), v.reshape(shape).astype(np.float32)

    def warp(self, canvas: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """The recorded ``(S, S, 3)`` frame from a canvas ``(C, C, 3)``."""
        mx, my = self.maps(rotation)
        return cv2.remap(canvas, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)

    def points(self, canvas_px: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Canvas pixel coordinates ``(..., 2)`` to recorded-image coordinates ``(..., 2)``
        (NaN behind the camera)."""
        p = np.asarray(canvas_px, np.float64)
        c = self.canvas_size / 2
        ray = np.stack(
            [(p[..., 0] - c) / self.focal, -(p[..., 1] - c) / self.focal, np.ones(p.shape[:-1])], -1
        )
        return self.rays_to_pixels(ray @ rotation)  # mean-camera ray into the swayed camera

    def rays_to_pixels(self, rays: np.ndarray) -> np.ndarray:
        """Swayed-camera rays or points ``(..., 3)`` to recorded pixels ``(..., 2)``."""
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(rays[..., 2] > 1e-9, rays[..., 2], np.nan)
            xi, yi = rays[..., 0] / z, -rays[..., 1] / z
        # Far off-axis points would fold back under a barrel term; keep them outside the image.
        r2 = np.minimum(xi * xi + yi * yi, _max_r2(self.k1))
        f = 1 + self.k1 * r2
        xd, yd = xi * f, yi * f
        half = self.size / 2
        return np.stack([half + self.focal * xd, half + self.focal * yd], -1)


def _max_r2(k1: float) -> float:
    # r (1 + k1 r^2) grows with r up to r^2 = -1 / (3 k1) for a barrel term.
    return -1 / (3 * k1) if k1 < 0 else np.inf


def _undistort_scale(rd: np.ndarray, k1: float) -> np.ndarray:
    """``r_ideal / r_rec`` for recorded radii ``rd`` (Newton steps on ``r (1 + k1 r^2) = rd``)."""
    if not k1:
        return np.ones_like(rd)
    r = rd.copy()
    for _ in range(12):
        g = r * (1 + k1 * r * r) - rd
        r = r - g / (1 + 3 * k1 * r * r)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(rd > 0, r / rd, 1.0)


def canvas_margin(image_size: int, focal_px: float, k1: float, rotations: np.ndarray) -> int:
    """The canvas margin (px per side) that every recorded pixel of every frame falls in,
    capped at ``MAX_MARGIN * image_size``."""
    warp = FrameWarp(image_size, 0, focal_px, k1)
    border = np.zeros((image_size, image_size), bool)
    border[[0, -1], :] = border[:, [0, -1]] = True
    rays = warp._rays[border.ravel()]
    worst = 0.0
    for rot in rotations:
        d = rays @ rot.T
        u = image_size / 2 + focal_px * d[:, 0] / d[:, 2]
        v = image_size / 2 - focal_px * d[:, 1] / d[:, 2]
        worst = max(
            worst,
            float(np.max(-u)),
            float(np.max(u - image_size)),
            float(np.max(-v)),
            float(np.max(v - image_size)),
        )
    return int(min(math.ceil(max(worst, 0.0)) + 1, math.ceil(MAX_MARGIN * image_size)))
