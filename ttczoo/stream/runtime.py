"""How a streaming forecaster runs the net's two halves: PyTorch eager here, ONNX in export.

encode: (n, C, H, W) normalised frames      -> (n, C', h, w) feature maps   (frame-wise nets)
fuse:   (1, T, C', h, w) cached feature maps -> prediction (1, K)           (fuser + head)
whole:  (1, T, C, H, W) normalised window    -> prediction (1, K)           (every net)
"""

from __future__ import annotations

from typing import Protocol

import torch
from torch import Tensor

from ttczoo.models import TTCNet

__all__ = ["Runtime", "TorchRuntime"]


class Runtime(Protocol):
    """The three entry points a :class:`~ttczoo.stream.StreamingForecaster` calls."""

    #: True when the backbone treats frames independently, so features can be cached.
    frame_wise: bool
    name: str

    def encode(self, frames: Tensor) -> Tensor: ...

    def fuse(self, features: Tensor) -> Tensor: ...

    def whole(self, clip: Tensor) -> Tensor: ...


class TorchRuntime:
    """A TTCNet in eval mode, run eagerly without gradients.

    Args:
        net: The net (put in eval mode here: BatchNorm uses its running statistics).
        device: Where to run it.
    """

    name = "torch"

    def __init__(self, net: TTCNet, *, device: str | torch.device = "cpu") -> None:
        self.device = torch.device(device)
        self.net = net.eval().to(self.device)
        self.frame_wise = bool(getattr(net.backbone, "frame_wise", False))

    @torch.inference_mode()
    def encode(self, frames: Tensor) -> Tensor:
        if not self.frame_wise:
            raise TypeError(
                f"{type(self.net.backbone).__name__} is not frame-wise: its features depend on "
                "the whole window, so they cannot be cached; use whole()"
            )
        return self.net.backbone.forward_frames(frames.to(self.device))

    @torch.inference_mode()
    def fuse(self, features: Tensor) -> Tensor:
        return self.net.head(self.net.fuser(features.to(self.device)))

    @torch.inference_mode()
    def whole(self, clip: Tensor) -> Tensor:
        return self.net(clip.to(self.device))
