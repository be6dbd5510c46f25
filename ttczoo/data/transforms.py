"""Clip augmentations on uint8 tensors, one random draw per clip.

torchvision's v2 transforms treat a ``tv_tensors.Video`` (T, C, H, W) as one sample, so a flip,
a colour jitter or a crop drawn for a clip applies to every frame of it alike: the scene's
geometry and its looming (the rate at which things grow, which a crop's zoom leaves unchanged)
stay consistent in time. Frame jitter changes the clip's timing instead: one inner frame is
replaced by a neighbour, as a camera that drops or repeats a frame does; the end frame, and so
the target, stay.

The colour jitter is torchvision's ``ColorJitter`` (the same factor ranges, four adjustments in
a random order, each rounded back to uint8) done with OpenCV's saturating uint8 arithmetic and
its 8-bit HSV for the hue, 3.4-3.7x cheaper a clip than torchvision's float HSV round trip
(``benchmarks/augmentation.py``): on a 2-core machine the loader's workers share the cores with
the training step, so what they spend, training waits for.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
from torchvision import tv_tensors
from torchvision.transforms import v2
from torchvision.transforms.v2 import functional as F

__all__ = [
    "ClipTransform",
    "ColourJitter",
    "ConsistentResizedCrop",
    "FrameJitter",
    "train_transform",
]


class ClipTransform:
    """Applies a v2 transform to a (T, C, H, W) uint8 clip as one video."""

    def __init__(self, transform: v2.Transform) -> None:
        self.transform = transform

    def __call__(self, clip: torch.Tensor) -> torch.Tensor:
        return self.transform(tv_tensors.Video(clip)).as_subclass(torch.Tensor)

    def __repr__(self) -> str:
        return f"ClipTransform({self.transform})"


class ConsistentResizedCrop(torch.nn.Module):
    """A random crop of ``scale`` of the area (aspect 3:4 .. 4:3 of the frame's), resized back
    to the clip's own size; one crop for all frames."""

    def __init__(self, scale: tuple[float, float]) -> None:
        super().__init__()
        self.scale = scale

    def forward(self, clip: torch.Tensor) -> torch.Tensor:
        h, w = clip.shape[-2:]
        top, left, ch, cw = v2.RandomResizedCrop.get_params(
            clip, scale=list(self.scale), ratio=[3 / 4, 4 / 3]
        )
        return F.resized_crop(clip, top, left, ch, cw, [h, w], antialias=True)

    def extra_repr(self) -> str:
        return f"scale={self.scale}"


class ColourJitter(torch.nn.Module):
    """Brightness, contrast, saturation and hue of a ``(T, 3, H, W)`` uint8 RGB clip, one draw
    for the whole clip, in a random order.

    As torchvision's ``ColorJitter(brightness, contrast, saturation, hue)``: factors uniform in
    ``[1 - x, 1 + x]`` and a hue shift uniform in ``[-hue, hue]`` turns; brightness scales,
    contrast blends with each frame's mean grey, saturation with each pixel's grey, hue rotates
    in HSV. Each step rounds to uint8 (torchvision truncates), and the hue turns in OpenCV's
    8-bit HSV (hue in 1/256 turns; a shift under half a step is none), so pixels may differ
    from torchvision's by a few levels.
    """

    def __init__(self, brightness: float, contrast: float, saturation: float, hue: float) -> None:
        super().__init__()
        for name, value, hi in (
            ("brightness", brightness, 1.0),
            ("contrast", contrast, 1.0),
            ("saturation", saturation, 1.0),
            ("hue", hue, 0.5),
        ):
            if not 0.0 <= value <= hi:
                raise ValueError(f"{name} jitter must be in [0, {hi:g}], got {value}")
        self.brightness, self.contrast = float(brightness), float(contrast)
        self.saturation, self.hue = float(saturation), float(hue)

    def draw(self) -> tuple[list[int], float, float, float, float]:
        """The order of the four steps and their factors (torch's RNG, as workers seed it)."""
        order = torch.randperm(4).tolist()

        def factor(x: float) -> float:
            return float(torch.empty(()).uniform_(1.0 - x, 1.0 + x)) if x > 0 else 1.0

        b, c, s = factor(self.brightness), factor(self.contrast), factor(self.saturation)
        h = float(torch.empty(()).uniform_(-self.hue, self.hue)) if self.hue > 0 else 0.0
        return order, b, c, s, h

    def forward(self, clip: torch.Tensor) -> torch.Tensor:
        if clip.dtype != torch.uint8 or clip.ndim != 4 or clip.shape[1] != 3:
            raise ValueError(
                f"ColourJitter expects a (T, 3, H, W) uint8 clip, got {clip.dtype} "
                f"{tuple(clip.shape)}"
            )
        order, b, c, s, h = self.draw()
        frames = [np.ascontiguousarray(f) for f in clip.permute(0, 2, 3, 1).numpy()]
        for step in order:
            if step == 0 and b != 1.0:
                frames = [cv2.addWeighted(f, b, f, 0.0, 0.0) for f in frames]
            elif step == 1 and c != 1.0:
                frames = [cv2.addWeighted(f, c, f, 0.0, (1 - c) * _mean_grey(f)) for f in frames]
            elif step == 2 and s != 1.0:
                frames = [cv2.addWeighted(f, s, _grey(f), 1.0 - s, 0.0) for f in frames]
            elif step == 3 and round(h * 256) % 256:
                frames = [_turn_hue(f, h) for f in frames]
        out = torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).contiguous()
        return tv_tensors.wrap(out, like=clip) if isinstance(clip, tv_tensors.Video) else out

    def extra_repr(self) -> str:
        return (
            f"brightness={self.brightness}, contrast={self.contrast}, "
            f"saturation={self.saturation}, hue={self.hue}"
        )


def _mean_grey(frame: np.ndarray) -> float:
    """A frame's mean grey (luma) level."""
    return cv2.mean(cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY))[0]


def _grey(frame: np.ndarray) -> np.ndarray:
    """Each pixel's grey (luma), in all three channels, uint8."""
    return cv2.cvtColor(cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB)


def _turn_hue(frame: np.ndarray, turns: float) -> np.ndarray:
    """An ``(H, W, 3)`` uint8 RGB frame with its hue turned by ``turns`` (of a full circle)."""
    hsv = cv2.cvtColor(frame, cv2.COLOR_RGB2HSV_FULL)
    # uint8 addition wraps around the 256-step hue circle (OpenCV reads it back on 255 steps:
    # a turn off by under 0.4 %). The round trip alone moves pixels by ~0.5 levels, so a
    # shift that rounds to 0 steps is skipped by the caller.
    hsv[..., 0] += np.uint8(round(turns * 256) % 256)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB_FULL)


class FrameJitter(torch.nn.Module):
    """With probability ``p``, one frame (not the last) repeats its predecessor or successor."""

    def __init__(self, p: float) -> None:
        super().__init__()
        self.p = p

    def forward(self, clip: torch.Tensor) -> torch.Tensor:
        t = clip.shape[0]
        if t < 3 or torch.rand(()) >= self.p:
            return clip
        k = int(torch.randint(1, t - 1, ()))  # inner frames only: the end frame is the target's
        src = k + (1 if torch.rand(()) < 0.5 else -1)
        out = clip.clone()
        out[k] = clip[src]
        return out

    def extra_repr(self) -> str:
        return f"p={self.p}"


def train_transform(
    flip_p: float = 0.5,
    colour_jitter: float = 0.0,
    crop_scale: float = 1.0,
    frame_jitter_p: float = 0.0,
) -> ClipTransform | None:
    """The training augmentation (None when all is off).

    Args:
        flip_p: Probability of a horizontal flip.
        colour_jitter: Brightness, contrast and saturation jitter (fraction, 0 = off), hue a
            quarter of it (at most 0.1).
        crop_scale: Smallest area share of a random resized crop (1 = no crop).
        frame_jitter_p: Probability that one inner frame is repeated (dropped frame).
    """
    for name, value, lo, hi in (
        ("flip_p", flip_p, 0.0, 1.0),
        ("colour_jitter", colour_jitter, 0.0, 1.0),
        ("crop_scale", crop_scale, 0.05, 1.0),
        ("frame_jitter_p", frame_jitter_p, 0.0, 1.0),
    ):
        if not lo <= value <= hi:
            raise ValueError(f"{name} must be in [{lo:g}, {hi:g}], got {value}")
    steps: list[torch.nn.Module] = []
    if crop_scale < 1.0:
        steps.append(ConsistentResizedCrop((crop_scale, 1.0)))
    if flip_p > 0.0:
        steps.append(v2.RandomHorizontalFlip(p=flip_p))
    if colour_jitter > 0.0:
        s = colour_jitter
        steps.append(ColourJitter(s, s, s, hue=min(s / 4, 0.1)))
    if not steps and frame_jitter_p == 0.0:
        return None
    if frame_jitter_p > 0.0:
        steps.append(FrameJitter(frame_jitter_p))
    return ClipTransform(steps[0] if len(steps) == 1 else v2.Compose(steps))
