"""What a backbone expects of its input pixels, and the one batched step that gets them there.

Clips travel as uint8 RGB ``(B, T, 3, H, W)`` until the net's input adapter; ``normalize`` turns
them into the backbone's float input in one batched pass:

    uint8 (B,T,3,H,W) --gray?--> (B,T,C,H,W) --resize--> (B,T,C,H',W') --/255, -mean, /std--> float
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["IMAGENET_MEAN", "IMAGENET_STD", "InputSpec"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

# ITU-R BT.601 luma weights, as used by PIL's convert("L") and OpenCV's RGB2GRAY.
_GRAY_WEIGHTS = (0.299, 0.587, 0.114)


@dataclass(frozen=True)
class InputSpec:
    """Input a backbone expects.

    Attributes:
        image_size: ``(H, W)`` in pixels.
        channels: 3 for RGB, 1 for gray.
        mean: Per-channel mean, in [0, 1] pixel units.
        std: Per-channel standard deviation, in [0, 1] pixel units.
    """

    image_size: tuple[int, int]
    channels: int = 3
    mean: tuple[float, ...] = IMAGENET_MEAN
    std: tuple[float, ...] = IMAGENET_STD

    def __post_init__(self) -> None:
        # Frozen: normalise lists from YAML/JSON into tuples through object.__setattr__.
        object.__setattr__(self, "image_size", tuple(int(s) for s in self.image_size))
        object.__setattr__(self, "mean", tuple(float(m) for m in self.mean))
        object.__setattr__(self, "std", tuple(float(s) for s in self.std))
        if len(self.image_size) != 2 or min(self.image_size) < 1:
            raise ValueError(
                f"image_size must be (H, W) with positive sizes, got {self.image_size}"
            )
        if self.channels not in (1, 3):
            raise ValueError(f"channels must be 1 (gray) or 3 (RGB), got {self.channels}")
        if len(self.mean) != self.channels or len(self.std) != self.channels:
            raise ValueError(
                f"mean and std need one value per channel ({self.channels}); "
                f"got mean={self.mean}, std={self.std}"
            )
        if min(self.std) <= 0:
            raise ValueError(f"std must be positive, got {self.std}")

    def normalize(self, clip: Tensor) -> Tensor:
        """Turn a uint8 RGB clip into the backbone's normalised float input.

        Args:
            clip: ``(B, T, 3, H, W)`` uint8 RGB, any ``H, W``.

        Returns:
            ``(B, T, channels, *image_size)`` float32 on the clip's device.
        """
        if clip.ndim != 5 or clip.shape[2] != 3:
            raise ValueError(
                f"expected a uint8 RGB clip of shape (B, T, 3, H, W), got {tuple(clip.shape)}"
            )
        if clip.dtype != torch.uint8:
            raise TypeError(f"expected a uint8 clip, got dtype {clip.dtype}")
        b, t, _, h, w = clip.shape
        gray, mean, std = _constants(self, clip.device)
        x = clip.reshape(b * t, 3, h, w).float()
        if gray is not None:
            # Gray before resizing: both are linear, and resizing one channel is 3x cheaper.
            x = (x * gray).sum(dim=1, keepdim=True)
        if (h, w) != self.image_size:
            x = F.interpolate(
                x, size=self.image_size, mode="bilinear", align_corners=False, antialias=True
            )
        # (x/255 - mean)/std == (x - 255 mean)/(255 std): one fewer pass over the clip; in place,
        # as x is this call's own copy (the float conversion or the resize made it).
        x = x.sub_(mean).div_(std)
        return x.reshape(b, t, self.channels, *self.image_size)


@functools.lru_cache(maxsize=64)
def _constants(spec: InputSpec, device: torch.device) -> tuple[Tensor | None, Tensor, Tensor]:
    """``normalize``'s gray weights (None for RGB), 255·mean and 255·std on ``device``, made once
    per spec and device: building them costs a stream a tenth of a small net's frame."""
    with torch.inference_mode(False):  # kept for calls outside inference mode too
        gray = None
        if spec.channels == 1:
            gray = torch.tensor(_GRAY_WEIGHTS, device=device).view(1, 3, 1, 1)
        mean = torch.tensor(spec.mean, device=device).view(1, -1, 1, 1) * 255.0
        std = torch.tensor(spec.std, device=device).view(1, -1, 1, 1) * 255.0
    return gray, mean, std
