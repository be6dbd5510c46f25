"""The backbone contract every registered backbone follows.

    (B, T, C, H, W) float, normalised per ``input_spec``  ->  (B, T', C', h, w) feature maps

A frame-wise (2D) backbone subclasses :class:`FrameBackbone` and implements ``forward_frames`` on
``(N, C, H, W)``; the base class folds time into the batch around it, so ``T' == T``. A
spatio-temporal backbone (I3D) subclasses :class:`Backbone` and implements ``forward``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from pathlib import Path
from typing import ClassVar

import torch
from torch import Tensor, nn

from ttczoo.models.spec import InputSpec
from ttczoo.models.weights import LoadReport, WeightLayout, load_weights

__all__ = ["Backbone", "FrameBackbone"]


class Backbone(nn.Module, ABC):
    """Base class for backbones.

    Args:
        out_channels: Channels ``C'`` of the returned feature maps.
        input_spec: Image size, channels and mean/std the backbone expects.

    Attributes:
        frame_wise: True when frames are processed independently (``T' == T``).

    Pretrained weights: a subclass says how its published files are laid out in
    :meth:`weight_layout`, and its constructor calls ``self.load_pretrained(pretrained)``; the
    loading itself is :func:`ttczoo.models.weights.load_weights`, shared by every backbone.
    """

    frame_wise: ClassVar[bool] = False

    def __init__(self, *, out_channels: int, input_spec: InputSpec) -> None:
        super().__init__()
        self.out_channels = out_channels
        self.input_spec = input_spec

    @abstractmethod
    def forward(self, x: Tensor) -> Tensor:
        """Map a clip ``(B, T, C, H, W)`` to feature maps ``(B, T', C', h, w)``."""

    def weight_layout(self) -> WeightLayout:
        """How this backbone's weights files are laid out (default: its own keys, all of them)."""
        return WeightLayout(what=type(self).__name__, strict=True)

    def load_pretrained(self, weights: str | Path | Mapping[str, Tensor]) -> LoadReport:
        """Load a weights file (a reference such as ``zoo:NAME``, or a state dict) through
        :meth:`weight_layout`.

        Raises:
            FileNotFoundError: If there is no such file.
            ValueError: If a tensor's shape differs or keys do not fit (the message names them).
        """
        return load_weights(self, weights, self.weight_layout())

    def check_input(self, x: Tensor) -> None:
        """Raise a readable error unless ``x`` is ``(B, T, channels, H, W)``."""
        if x.ndim != 5:
            raise ValueError(
                f"{type(self).__name__} expects a clip (B, T, C, H, W), got shape {tuple(x.shape)}"
            )
        if x.shape[2] != self.input_spec.channels:
            raise ValueError(
                f"{type(self).__name__} expects {self.input_spec.channels} channel(s), "
                f"got a clip of shape {tuple(x.shape)}"
            )

    @staticmethod
    def fold_time(x: Tensor) -> tuple[Tensor, int]:
        """``(B, T, C, H, W)`` -> ``(B*T, C, H, W)`` and ``B``."""
        b, t = x.shape[:2]
        return x.reshape(b * t, *x.shape[2:]), b

    @staticmethod
    def unfold_time(x: Tensor, batch: int) -> Tensor:
        """``(B*T, C', h, w)`` -> ``(B, T, C', h, w)``."""
        return x.reshape(batch, x.shape[0] // batch, *x.shape[1:])

    def feature_shape(self, num_frames: int) -> tuple[int, int, int]:
        """``(T', h, w)`` of the output for ``num_frames`` frames at ``input_spec.image_size``.

        The default runs the net once on zeros (batch 1, eval mode, no grad), so batch-norm
        running statistics are untouched; subclasses override it with a formula when the dry run
        would be slow.
        """
        param = next(self.parameters(), None)
        device = param.device if param is not None else torch.device("cpu")
        dtype = param.dtype if param is not None else torch.float32
        size = (1, num_frames, self.input_spec.channels, *self.input_spec.image_size)
        x = torch.zeros(size, device=device, dtype=dtype)
        was_training = self.training
        self.eval()
        try:
            with torch.no_grad():
                out = self(x)
        finally:
            self.train(was_training)
        return int(out.shape[1]), int(out.shape[3]), int(out.shape[4])


class FrameBackbone(Backbone):
    """A 2D backbone applied to every frame alike: implement ``forward_frames``."""

    frame_wise: ClassVar[bool] = True

    def forward(self, x: Tensor) -> Tensor:
        self.check_input(x)
        frames, batch = self.fold_time(x)
        return self.unfold_time(self.forward_frames(frames), batch)

    @abstractmethod
    def forward_frames(self, x: Tensor) -> Tensor:
        """Map frames ``(N, C, H, W)`` to feature maps ``(N, C', h, w)``."""
