"""One forecast per new frame, with each frame's backbone features computed once.

The paper's ROS node kept the last frames' VGG features in a queue; so does this. For a
frame-wise backbone a new frame costs one backbone pass, then the fuser and head run over the
cached window::

    frame --prepare--> (C, H, W) --encode--> (C', h, w) --ring of the last (N-1)*stride+1-->
      window (1, N, C', h, w) every stride-th --fuse--> prediction (1, K) --decode--> forecast

A backbone that is not frame-wise (I3D) sees the whole window again for every frame; so does any
net with ``cache=False`` (the reference the cached forecasts are tested against).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from ttczoo.models.forecast import decode_forecast
from ttczoo.models.heads import Head
from ttczoo.models.spec import InputSpec
from ttczoo.stream.model import LoadedModel
from ttczoo.stream.runtime import Runtime, TorchRuntime
from ttczoo.task import HORIZON_S

__all__ = ["FrameForecast", "StreamingForecaster", "prepare_frame"]


def prepare_frame(frame: np.ndarray, spec: InputSpec, store_size: int | None = None) -> Tensor:
    """An RGB uint8 frame ``(H, W, 3)`` of any size -> the net's normalised input ``(C, h, w)``.

    The whole frame is resized to the net's input (no crop: a 4:3 frame is squashed to the
    square input) with the antialiased bilinear filter the net's own input adapter uses for a
    clip of another size, then turned grey when the net takes grey and normalised by its mean
    and std. ``store_size`` first resizes to that square side by area averaging, as the training
    loader did with ``data.image_size`` (and video ingestion with its ``store_size``).
    """
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(
            f"expected an RGB uint8 frame (H, W, 3), got {frame.dtype} {tuple(frame.shape)}"
        )
    if store_size:
        frame = cv2.resize(frame, (store_size, store_size), interpolation=cv2.INTER_AREA)
    x = torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1)[None]
    if tuple(x.shape[2:]) != spec.image_size:
        # On uint8 (channels-last) torch takes its vectorised path: ~4x cheaper than OpenCV's
        # area filter for a VGA frame, and the same filter as the net's own resize.
        x = F.interpolate(
            x, size=spec.image_size, mode="bilinear", antialias=True, align_corners=False
        )
    return spec.normalize(x[None])[0, 0]


@dataclass(frozen=True)
class FrameForecast:
    """The forecast made when one frame arrived.

    Attributes:
        ttc_s: Time to near-collision, seconds in ``[0, horizon_s]``.
        ttc_lo: Lower end of the (calibrated) interval, seconds; None without one.
        ttc_hi: Upper end, seconds; None without one.
        p_event: P(near collision within the horizon); None for heads without it.
        latency_ms: Wall time from the frame's arrival to this forecast (preparation included).
    """

    ttc_s: float
    ttc_lo: float | None
    ttc_hi: float | None
    p_event: float | None
    latency_ms: float


class StreamingForecaster:
    """Feed frames one at a time; once a window is held, each frame gives a forecast.

    Args:
        runtime: Runs the net (:class:`TorchRuntime`, or an ONNX runtime from ``export``).
        head: The net's head, to decode predictions.
        input_spec: The net's input.
        num_frames: ``N``, frames per window.
        target_mean: The mean the net's targets were centred on, seconds.
        frame_stride: Frames between a window's frames (at the model's rate).
        level: Nominal level of the intervals (the calibrated one); ignored for heads without
            a variance.
        horizon_s: Forecasts are clamped to ``[0, horizon_s]``.
        cache: Cache per-frame features (frame-wise backbones); False recomputes the window.
        store_size: Square size frames are first resized to (see :func:`prepare_frame`).
    """

    def __init__(
        self,
        runtime: Runtime,
        *,
        head: Head,
        input_spec: InputSpec,
        num_frames: int,
        target_mean: float,
        frame_stride: int = 1,
        level: float | None = 0.9,
        horizon_s: float = HORIZON_S,
        cache: bool = True,
        store_size: int | None = None,
    ) -> None:
        if num_frames < 1 or frame_stride < 1:
            raise ValueError(
                f"num_frames and frame_stride must be >= 1: {num_frames}, {frame_stride}"
            )
        self.runtime, self.head, self.input_spec = runtime, head.eval(), input_spec
        self.num_frames, self.frame_stride = num_frames, frame_stride
        # A head without a variance has no interval, whatever level its model was given.
        level = level if head.has_variance else None
        self.target_mean, self.level, self.horizon_s = float(target_mean), level, horizon_s
        self.cache = bool(cache and runtime.frame_wise)
        self.store_size = store_size
        #: Frames a window spans, at the model's rate.
        self.span = (num_frames - 1) * frame_stride + 1
        self._ring: deque[Tensor] = deque(maxlen=self.span)
        # What the ring holds per frame and how a window of it is fused: the runtime's own
        # cached split where it has one (the fuser's per-frame step once per frame).
        self._encode = getattr(runtime, "encode_cached", runtime.encode)
        self._fuse = getattr(runtime, "fuse_cached", runtime.fuse)

    @classmethod
    def from_model(
        cls,
        model: LoadedModel,
        *,
        runtime: Runtime | None = None,
        cache: bool = True,
        store_size: int | None = None,
    ) -> StreamingForecaster:
        """A forecaster for a loaded zoo entry or checkpoint (PyTorch eager unless given)."""
        net = model.net
        return cls(
            runtime if runtime is not None else TorchRuntime(net),
            head=net.head,
            input_spec=net.input_spec,
            num_frames=net.num_frames,
            target_mean=float(net.target_mean),
            frame_stride=model.frame_stride,
            level=model.level,
            horizon_s=model.horizon_s,
            cache=cache,
            store_size=store_size if store_size is not None else model.store_size,
        )

    @classmethod
    def from_runtime(
        cls, runtime, *, cache: bool = True, store_size: int | None = None
    ) -> StreamingForecaster:
        """A forecaster for a runtime that carries its model's description (an export's
        ``OnnxRuntime``: head, input spec, frames, stride, target mean, level, horizon)."""
        return cls(
            runtime,
            head=runtime.head,
            input_spec=runtime.input_spec,
            num_frames=runtime.num_frames,
            target_mean=float(runtime.target_mean),
            frame_stride=runtime.frame_stride,
            level=runtime.level,
            horizon_s=runtime.horizon_s,
            cache=cache,
            store_size=store_size if store_size is not None else runtime.store_size,
        )

    @property
    def held(self) -> int:
        """Frames held so far (at most the window's span)."""
        return len(self._ring)

    @property
    def ready(self) -> bool:
        """True once a whole window is held: every push gives a forecast."""
        return len(self._ring) == self.span

    def reset(self) -> None:
        """Forget the held frames (a new scene, a jump in the source)."""
        self._ring.clear()

    @torch.inference_mode()
    def push(self, frame: np.ndarray) -> FrameForecast | None:
        """Add the newest frame (RGB uint8 ``(H, W, 3)``); its forecast once a window is held."""
        start = time.perf_counter()
        x = prepare_frame(frame, self.input_spec, self.store_size)
        # Cached: keep the frame's feature map; else the prepared frame, for a whole-window pass.
        self._ring.append(self._encode(x[None])[0] if self.cache else x)
        if not self.ready:
            return None
        window = torch.stack(list(self._ring)[:: self.frame_stride])[None]
        prediction = self._fuse(window) if self.cache else self.runtime.whole(window)
        f = decode_forecast(
            self.head,
            prediction.float(),
            self.target_mean,
            level=self.level,
            horizon_s=self.horizon_s,
        )
        return FrameForecast(
            ttc_s=float(f.ttc_s[0]),
            ttc_lo=None if f.ttc_lo is None else float(f.ttc_lo[0]),
            ttc_hi=None if f.ttc_hi is None else float(f.ttc_hi[0]),
            p_event=None if f.p_event is None else float(f.p_event[0]),
            latency_ms=(time.perf_counter() - start) * 1e3,
        )
