"""How a streaming forecaster runs the net's two halves: PyTorch eager here, ONNX in export.

encode: (n, C, H, W) normalised frames      -> (n, C', h, w) feature maps   (frame-wise nets)
fuse:   (1, T, C', h, w) cached feature maps -> prediction (1, K)           (fuser + head)
whole:  (1, T, C, H, W) normalised window    -> prediction (1, K)           (every net)

A runtime may also offer ``encode_cached`` / ``fuse_cached``, the same split with the fuser's
per-frame step (the concat fuser's conv) moved into the encoder, so that it runs once per frame
and the cache holds its smaller maps; a forecaster uses them where they exist.
"""

from __future__ import annotations

from typing import Protocol

import torch
from torch import Tensor

from ttczoo.models import TTCNet, set_channels_last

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
        channels_last: Store its convolution weights channels-last (in place; see
            :func:`~ttczoo.models.set_channels_last`): a frame then stays in the layout it was
            decoded in, and the quickstart ResNet-8's frame pass runs 1.2x as fast on a CPU.
    """

    name = "torch"

    def __init__(
        self, net: TTCNet, *, device: str | torch.device = "cpu", channels_last: bool = True
    ) -> None:
        self.device = torch.device(device)
        self.net = set_channels_last(net.eval().to(self.device), channels_last)
        self.frame_wise = bool(getattr(net.backbone, "frame_wise", False))
        splits = getattr(net.fuser, "splits_frames", None)
        #: True when the fuser's per-frame step runs in ``encode_cached``, not ``fuse_cached``.
        self.reduces_frames = self.frame_wise and callable(splits) and bool(splits())

    @torch.inference_mode()
    def encode(self, frames: Tensor) -> Tensor:
        return self._encode(frames)

    def _encode(self, frames: Tensor) -> Tensor:
        """``encode`` without entering inference mode again (its callers are in it)."""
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
    def encode_cached(self, frames: Tensor) -> Tensor:
        """``(n, C, H, W)`` -> what a forecaster caches per frame: the backbone's maps, after
        the fuser's per-frame step where it has one (computed once, not once per window)."""
        features = self._encode(frames)
        return self.net.fuser.reduce_frames(features) if self.reduces_frames else features

    @torch.inference_mode()
    def fuse_cached(self, cached: Tensor) -> Tensor:
        """A window ``(1, T, ...)`` of :meth:`encode_cached`'s maps -> prediction ``(1, K)``."""
        fuse = self.net.fuser.fuse_reduced if self.reduces_frames else self.net.fuser
        return self.net.head(fuse(cached.to(self.device)))

    @torch.inference_mode()
    def whole(self, clip: Tensor) -> Tensor:
        return self.net(clip.to(self.device))
