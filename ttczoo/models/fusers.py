"""Temporal fusers: a window's feature maps -> one feature vector.

    (B, T', C', h, w) -> (B, D),  D = ``out_features``

``concat`` is the multi-stream fusion of Manglik et al. (IROS 2019): a shared 3x3 conv
512 -> 16 on each frame's map, flattened and concatenated oldest frame first (16 x 7 x 7 x 6 = 4704
values for VGG-16 at 224 px over 6 frames). ``pool`` averages over time and space (single frames,
or backbones such as I3D that already mix time). ``lstm`` reduces each frame to a vector and runs
an LSTM over them, oldest first; ``conv3d`` convolves over time and space, then pools:

    lstm:   (B,T',C',h,w) --mean(h,w)--> (B,T',C') --Linear,ReLU--> (B,T',R) --LSTM--> (B,H*dirs)
    conv3d: (B,T',C',h,w) --> (B,C',T',h,w) --[Conv3d kt x3x3, BN, ReLU] x L--> mean(T',h,w) (B,C)

Every fuser is a class registered under its name and built as
``(in_channels, num_frames, feature_size, *, user kwargs)``; the first three are wired from the
backbone.
"""

from __future__ import annotations

from torch import Tensor, nn

from ttczoo.models.parts import FUSERS

__all__ = ["ConcatFuser", "Conv3dFuser", "Fuser", "LSTMFuser", "PoolFuser"]


class Fuser(nn.Module):
    """Base class for fusers.

    Args:
        in_channels: Channels ``C'`` of the backbone's maps.
        num_frames: Time length ``T'`` of the backbone's output.
        feature_size: ``(h, w)`` of the backbone's maps.
    """

    out_features: int

    def __init__(self, in_channels: int, num_frames: int, feature_size: tuple[int, int]) -> None:
        super().__init__()
        if in_channels < 1 or num_frames < 1:
            raise ValueError(
                f"{type(self).__name__} needs in_channels >= 1 and num_frames >= 1, got "
                f"in_channels={in_channels}, num_frames={num_frames}"
            )
        self.in_channels = in_channels
        self.num_frames = num_frames
        self.feature_size = (int(feature_size[0]), int(feature_size[1]))

    def check_input(self, x: Tensor, *, check_size: bool = True) -> None:
        """Raise a ValueError saying what was expected unless ``x`` fits the built shape."""
        name = type(self).__name__
        if x.ndim != 5:
            h, w = self.feature_size
            raise ValueError(
                f"{name} expects feature maps (B, T', C', h, w) = "
                f"(B, {self.num_frames}, {self.in_channels}, {h}, {w}), got shape {tuple(x.shape)}"
            )
        if x.shape[1] != self.num_frames:
            raise ValueError(
                f"{name} was built for {self.num_frames} frame(s) of features (T'), got "
                f"{x.shape[1]} in a tensor of shape {tuple(x.shape)}"
            )
        if x.shape[2] != self.in_channels:
            raise ValueError(
                f"{name} was built for {self.in_channels} channels, got {x.shape[2]} in a tensor "
                f"of shape {tuple(x.shape)}"
            )
        if check_size and tuple(x.shape[3:]) != self.feature_size:
            raise ValueError(
                f"{name} was built for {self.feature_size[0]}x{self.feature_size[1]} feature maps, "
                f"got {x.shape[3]}x{x.shape[4]} (is the input image size the backbone's?)"
            )

    def reduce_frames(self, maps: Tensor) -> Tensor:
        """The per-frame first step of ``forward``, ``(n, C', h, w) -> (n, ...)``; none here."""
        return maps

    def fuse_reduced(self, reduced: Tensor) -> Tensor:
        """The rest of ``forward``, on a window ``(B, T', ...)`` of :meth:`reduce_frames`'s maps."""
        return self(reduced)

    def splits_frames(self) -> bool:
        """True when ``forward`` is :meth:`reduce_frames` then :meth:`fuse_reduced`, so a stream
        may run the first once per frame and cache its output."""

        def owner(name: str) -> type:
            return next(c for c in type(self).__mro__ if name in c.__dict__)

        # A subclass that overrides forward alone no longer equals the pair it inherits.
        forward = owner("forward")
        return owner("reduce_frames") is not Fuser and all(
            issubclass(owner(name), forward) for name in ("reduce_frames", "fuse_reduced")
        )


@FUSERS.register("concat")
class ConcatFuser(Fuser):
    """Shared 3x3 channel reduction per frame, then concatenation in time.

    Manglik et al.'s multi-stream fusion, the paper's fuser.

    Args:
        in_channels: Channels of the backbone's maps (512 for VGG-16).
        num_frames: Frames ``T'`` in the window.
        feature_size: ``(h, w)`` of the backbone's maps.
        reduced_channels: Channels after the 3x3 conv (the paper: 16).
    """

    def __init__(
        self,
        in_channels: int,
        num_frames: int,
        feature_size: tuple[int, int],
        *,
        reduced_channels: int = 16,
    ) -> None:
        super().__init__(in_channels, num_frames, feature_size)
        self.conv = nn.Conv2d(in_channels, reduced_channels, kernel_size=3, padding=1, bias=True)
        h, w = self.feature_size
        self.out_features = reduced_channels * h * w * num_frames

    def forward(self, x: Tensor) -> Tensor:
        """``(B, T', C', h, w) -> (B, T' * reduced_channels * h * w)``, oldest frame first."""
        self.check_input(x)
        b, t = x.shape[:2]
        y = self.reduce_frames(x.reshape(b * t, *x.shape[2:]))
        # Row-major reshape: per frame C,h,w order, frames consecutive -- torch.cat of flattens.
        return y.reshape(b, -1)

    def reduce_frames(self, maps: Tensor) -> Tensor:
        """The shared conv on each frame: ``(n, C', h, w) -> (n, reduced_channels, h, w)``."""
        return self.conv(maps)

    def fuse_reduced(self, reduced: Tensor) -> Tensor:
        """``(B, T', reduced_channels, h, w) -> (B, out_features)``: the concatenation alone."""
        expected = (self.num_frames, self.conv.out_channels, *self.feature_size)
        if reduced.ndim != 5 or tuple(reduced.shape[1:]) != expected:
            raise ValueError(
                f"ConcatFuser.fuse_reduced expects reduced maps (B, *{expected}), got shape "
                f"{tuple(reduced.shape)}"
            )
        return reduced.reshape(reduced.shape[0], -1)


@FUSERS.register("pool")
class PoolFuser(Fuser):
    """Global average over time and space: ``(B, T', C', h, w) -> (B, C')``.

    Args:
        in_channels: Channels of the backbone's maps.
        num_frames: Frames ``T'`` in the window.
        feature_size: ``(h, w)`` of the backbone's maps (any size is accepted at run time).
    """

    def __init__(self, in_channels: int, num_frames: int, feature_size: tuple[int, int]) -> None:
        super().__init__(in_channels, num_frames, feature_size)
        self.out_features = in_channels

    def forward(self, x: Tensor) -> Tensor:
        self.check_input(x, check_size=False)
        return x.mean(dim=(1, 3, 4))


@FUSERS.register("lstm")
class LSTMFuser(Fuser):
    """Per-frame vectors through an LSTM, oldest frame first; returns the last hidden state.

    Each frame's map is reduced by a global average pool over ``(h, w)`` and a shared
    ``Linear(C', reduced_features)`` with ReLU (pool first: cheap, and any map size works), then
    an LSTM runs over the ``T'`` vectors. The output is the top layer's final hidden state, both
    directions concatenated when bidirectional (forward after the newest frame, backward after
    the oldest).

    Args:
        in_channels: Channels of the backbone's maps.
        num_frames: Frames ``T'`` in the window.
        feature_size: ``(h, w)`` of the backbone's maps (any size is accepted at run time).
        hidden_size: LSTM hidden width per direction.
        num_layers: Stacked LSTM layers.
        reduced_features: Width of the per-frame vector fed to the LSTM.
        dropout: Dropout between LSTM layers (used only when ``num_layers > 1``).
        bidirectional: Also run the LSTM newest-to-oldest.
    """

    def __init__(
        self,
        in_channels: int,
        num_frames: int,
        feature_size: tuple[int, int],
        *,
        hidden_size: int = 256,
        num_layers: int = 1,
        reduced_features: int = 256,
        dropout: float = 0.0,
        bidirectional: bool = False,
    ) -> None:
        super().__init__(in_channels, num_frames, feature_size)
        _check_positive(
            self, hidden_size=hidden_size, num_layers=num_layers, reduced_features=reduced_features
        )
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"LSTMFuser dropout must be in [0, 1), got {dropout}")
        self.reduce = nn.Sequential(nn.Linear(in_channels, reduced_features), nn.ReLU())
        self.lstm = nn.LSTM(
            reduced_features,
            hidden_size,
            num_layers=num_layers,
            batch_first=True,
            dropout=dropout if num_layers > 1 else 0.0,
            bidirectional=bidirectional,
        )
        self.num_directions = 2 if bidirectional else 1
        self.out_features = hidden_size * self.num_directions

    def forward(self, x: Tensor) -> Tensor:
        """``(B, T', C', h, w) -> (B, hidden_size * directions)``."""
        self.check_input(x, check_size=False)
        steps = self.reduce(x.mean(dim=(3, 4)))  # (B, T', reduced_features)
        _, (h_n, _) = self.lstm(steps)  # h_n: (num_layers * directions, B, hidden_size)
        last = h_n[-self.num_directions :]  # the top layer's directions
        return last.transpose(0, 1).reshape(x.shape[0], self.out_features)


@FUSERS.register("conv3d")
class Conv3dFuser(Fuser):
    """3D convolutions over time and space, then a global average over ``(T', h, w)``.

    Each layer is Conv3d(kernel ``(kt, 3, 3)``, "same" padding, no bias) -> BatchNorm3d -> ReLU.
    The time kernel is ``min(kernel_time, 2 * num_frames - 1)``: taps further than ``T' - 1``
    frames away would only ever see padding, so a single frame gets a 1x3x3 kernel.

    Args:
        in_channels: Channels of the backbone's maps.
        num_frames: Frames ``T'`` in the window.
        feature_size: ``(h, w)`` of the backbone's maps (any size is accepted at run time).
        channels: Output channels of every layer (= ``out_features``).
        kernel_time: Temporal kernel size (odd).
        num_layers: Conv-BN-ReLU layers.
    """

    def __init__(
        self,
        in_channels: int,
        num_frames: int,
        feature_size: tuple[int, int],
        *,
        channels: int = 256,
        kernel_time: int = 3,
        num_layers: int = 1,
    ) -> None:
        super().__init__(in_channels, num_frames, feature_size)
        _check_positive(self, channels=channels, kernel_time=kernel_time, num_layers=num_layers)
        if kernel_time % 2 == 0:
            raise ValueError(f"Conv3dFuser kernel_time must be odd, got {kernel_time}")
        self.kernel_time = min(kernel_time, 2 * num_frames - 1)
        layers: list[nn.Module] = []
        for i in range(num_layers):
            layers += [
                nn.Conv3d(
                    in_channels if i == 0 else channels,
                    channels,
                    kernel_size=(self.kernel_time, 3, 3),
                    padding=(self.kernel_time // 2, 1, 1),
                    bias=False,
                ),
                nn.BatchNorm3d(channels),
                nn.ReLU(inplace=True),
            ]
        self.layers = nn.Sequential(*layers)
        self.out_features = channels

    def forward(self, x: Tensor) -> Tensor:
        """``(B, T', C', h, w) -> (B, channels)``."""
        self.check_input(x, check_size=False)
        y = self.layers(x.transpose(1, 2))  # (B, C', T', h, w) -> (B, channels, T', h, w)
        return y.mean(dim=(2, 3, 4))


def _check_positive(fuser: Fuser, **values: int) -> None:
    for key, value in values.items():
        if value < 1:
            raise ValueError(f"{type(fuser).__name__} {key} must be >= 1, got {value}")
