"""Clip augmentations on uint8 tensors, one random draw per clip.

torchvision's v2 transforms treat a ``tv_tensors.Video`` (T, C, H, W) as one sample, so a flip,
a colour jitter or a crop drawn for a clip applies to every frame of it alike: the scene's
geometry and its looming (the rate at which things grow, which a crop's zoom leaves unchanged)
stay consistent in time. Frame jitter changes the clip's timing instead: one inner frame is
replaced by a neighbour, as a camera that drops or repeats a frame does; the end frame, and so
the target, stay.
"""

from __future__ import annotations

import torch
from torchvision import tv_tensors
from torchvision.transforms import v2
from torchvision.transforms.v2 import functional as F

__all__ = ["ClipTransform", "ConsistentResizedCrop", "FrameJitter", "train_transform"]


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
        steps.append(v2.ColorJitter(brightness=s, contrast=s, saturation=s, hue=min(s / 4, 0.1)))
    if not steps and frame_jitter_p == 0.0:
        return None
    if frame_jitter_p > 0.0:
        steps.append(FrameJitter(frame_jitter_p))
    return ClipTransform(steps[0] if len(steps) == 1 else v2.Compose(steps))
