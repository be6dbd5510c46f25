"""An export folder's ONNX graphs on onnxruntime (CPU), behind the streaming :class:`Runtime`.

    encode: (n, C, H, W) normalised frames       -> (n, C', h, w)   encoder.onnx  (frame-wise)
    fuse:   (B, T', C', h, w) cached feature maps -> (B, K)          fuser_head.onnx
    whole:  (B, T, C, H, W) normalised window     -> (B, K)          net.onnx

and, where the export has them (the stream cache's do), the cached split with the fuser's
per-frame step in the encoder: ``encode_cached`` (encoder_reduced.onnx) and ``fuse_cached``
(fuser_head_reduced.onnx); else those two are ``encode`` and ``fuse``.

Torch tensors in and out. Besides the graphs it holds what a forecaster needs to decode: the head
rebuilt from ``export.json`` and ``head.safetensors``, the target mean, the input spec, frames,
stride, fps, horizon, level and alarm threshold.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ttczoo.export.common import ExportError, build_head, input_spec_of, read_metadata
from ttczoo.models.forecast import Forecast, decode_forecast
from ttczoo.models.heads import Head
from ttczoo.models.spec import InputSpec

__all__ = ["OnnxRuntime"]


class OnnxRuntime:
    """The graphs of an ONNX export folder, each session opened on its first call.

    Args:
        folder: The export folder (``python -m ttczoo export MODEL --out DIR``).
        metadata: Its ``export.json``.
        head: The rebuilt head, in eval mode.
        threads: Intra-op threads per session (None: onnxruntime's default, every core).

    Attributes:
        name: ``"onnx"``, the runtime's name (``model_name`` is the model's).
        frame_wise: True when there is a per-frame encoder, so features can be cached.
        model_name, input_spec, num_frames, frame_stride, fps, horizon_s, target_mean, level,
        coverage, event_threshold, store_size: As exported (``target_mean`` a 0-d float
            tensor, as the net's).
    """

    name = "onnx"
    # Frames are prepared and forecasts decoded in torch around these graphs: give torch one
    # thread (torch.set_num_threads(1), as ``stream --runtime onnx`` does), else its idle
    # threads spin on the cores onnxruntime works on.

    def __init__(
        self, folder: Path, metadata: dict[str, Any], head: Head, *, threads: int | None = None
    ) -> None:
        self.folder, self.metadata, self.head, self.threads = folder, metadata, head, threads
        self.frame_wise = bool(metadata["frame_wise"]) and "encoder" in metadata["graphs"]
        #: True when the fuser's per-frame step runs in ``encode_cached``, not ``fuse_cached``.
        self.reduces_frames = self.frame_wise and all(
            g in metadata["graphs"] for g in ("encoder_reduced", "fuser_head_reduced")
        )
        self.model_name: str = metadata["name"]
        self.input_spec: InputSpec = input_spec_of(metadata)
        self.num_frames = int(metadata["num_frames"])
        self.frame_stride = int(metadata["input"]["frame_stride"])
        self.fps = float(metadata["input"]["fps"])
        self.horizon_s = float(metadata["horizon_s"])
        self.target_mean = torch.tensor(float(metadata["target_mean"]), dtype=torch.float32)
        self.level = float(metadata["level"])
        self.coverage = float(metadata.get("coverage", 0.9))
        store = metadata["input"].get("store_size")
        self.store_size = None if store is None else int(store)
        threshold = metadata.get("event_threshold")
        self.event_threshold = None if threshold is None else float(threshold)
        self._sessions: dict[str, Any] = {}

    @classmethod
    def from_dir(cls, folder: str | Path, *, threads: int | None = None) -> OnnxRuntime:
        """Open an export folder.

        Raises:
            ExportError: Not an ONNX export folder, a graph file missing, or a head that
                cannot be rebuilt.
        """
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        folder = Path(folder)
        metadata = read_metadata(folder, graph_format="onnx")
        for entry in metadata["graphs"].values():
            if not (folder / entry["file"]).is_file():
                raise ExportError(f"{folder}: {entry['file']} is missing (export again)")
        head_meta = metadata["head"]
        try:
            state = load_file(str(folder / head_meta["weights"]))
        except (OSError, SafetensorError) as e:
            raise ExportError(f"{folder}: head weights unreadable ({e})") from e
        head = build_head(head_meta, state, float(metadata["horizon_s"]))
        return cls(folder, metadata, head, threads=threads)

    def __repr__(self) -> str:
        return f"OnnxRuntime({str(self.folder)!r}, model={self.model_name!r})"

    def _run(self, graph: str, x: Tensor) -> Tensor:
        session = self._sessions.get(graph)
        if session is None:
            import onnxruntime as ort

            options = ort.SessionOptions()
            # onnxruntime's default is a thread per physical core; no spin-waiting between
            # runs, which would take those cores from torch's frame preparation and decoding.
            if self.threads is not None:
                options.intra_op_num_threads = int(self.threads)
            options.inter_op_num_threads = 1
            options.add_session_config_entry("session.intra_op.allow_spinning", "0")
            file = self.folder / self.metadata["graphs"][graph]["file"]
            session = ort.InferenceSession(str(file), options, providers=["CPUExecutionProvider"])
            self._sessions[graph] = session
        array = np.ascontiguousarray(x.detach().to("cpu", torch.float32).numpy())
        name = self.metadata["graphs"][graph]["input"]["name"]
        return torch.from_numpy(session.run(None, {name: array})[0])

    def encode(self, frames: Tensor) -> Tensor:
        """``(n, C, H, W)`` normalised frames -> ``(n, C', h, w)`` feature maps."""
        if not self.frame_wise:
            why = self.metadata.get("skipped", {}).get("encoder", "no encoder.onnx")
            raise TypeError(f"{self.model_name}: {why}")
        return self._run("encoder", frames)

    def fuse(self, features: Tensor) -> Tensor:
        """``(B, T', C', h, w)`` cached feature maps -> prediction ``(B, K)``."""
        return self._run("fuser_head", features)

    def whole(self, clip: Tensor) -> Tensor:
        """``(B, T, C, H, W)`` normalised window -> prediction ``(B, K)``."""
        return self._run("net", clip)

    def encode_cached(self, frames: Tensor) -> Tensor:
        """``(n, C, H, W)`` -> what a forecaster caches per frame: the encoder's maps, after the
        fuser's per-frame step where the export has it."""
        if not self.reduces_frames:
            return self.encode(frames)
        return self._run("encoder_reduced", frames)

    def fuse_cached(self, cached: Tensor) -> Tensor:
        """A window ``(B, T', ...)`` of :meth:`encode_cached`'s maps -> prediction ``(B, K)``."""
        if not self.reduces_frames:
            return self.fuse(cached)
        return self._run("fuser_head_reduced", cached)

    def decode(self, prediction: Tensor, *, level: float | None = None) -> Forecast:
        """A prediction in seconds, interval (at ``level``, default the export's) and P(event)."""
        return decode_forecast(
            self.head,
            prediction,
            self.target_mean,
            level=self.level if level is None else level,
            horizon_s=self.horizon_s,
        )
