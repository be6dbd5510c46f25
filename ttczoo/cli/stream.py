"""``python -m ttczoo stream SOURCE``: forecast on a video, image folder, camera or stream URL.

    python -m ttczoo stream walk.mp4 --out overlay.mp4          # CSV + overlay video
    python -m ttczoo stream 0 --show                             # a camera, in a window
    python -m ttczoo stream frames/ --model runs/x/checkpoints/best.ckpt --plot ttc.png
    python -m ttczoo stream walk.mp4 --runtime onnx              # the exported ONNX graphs

Frames are resampled to the model's rate by their timestamps, prepared as training prepared
them (the whole frame squashed to the model's square input by area averaging, no crop; RGB;
the model's mean/std), and once the model's window is held every kept frame gives a forecast:
a row ``frame, time_s, ttc_s, ttc_lo, ttc_hi, p_event, latency_ms`` of the CSV, flushed as it
goes. For frame-wise backbones each new frame costs one backbone pass: the last frames' feature
maps are cached (``--cache false`` recomputes the window, the reference).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

__all__ = ["main"]

DEFAULT_MODEL = "zoo:resnet8_concat6_hazard.synth2"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m ttczoo stream",
        description="Forecast time to near-collision on a video, image folder, camera or stream.",
    )
    p.add_argument("source", help="a video file, an image folder, a camera index (0) or a URL")
    p.add_argument(
        "--model",
        default=DEFAULT_MODEL,
        help=f"zoo:NAME or a checkpoint (.ckpt) written by fit (default {DEFAULT_MODEL})",
    )
    p.add_argument(
        "--csv", type=Path, default=None, help="forecasts CSV (default runs/stream/<source>.csv)"
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="write the overlay video here (.mp4, .avi, ...): every source frame, "
        "at the source's rate",
    )
    p.add_argument("--show", action="store_true", help="show the overlay in a window (q stops)")
    p.add_argument(
        "--plot",
        type=Path,
        default=None,
        help="write the TTC-over-time plot of the CSV here (PNG) at the end",
    )
    p.add_argument(
        "--runtime",
        choices=("torch", "onnx"),
        default="torch",
        help="PyTorch eager, or the model's ONNX graphs on onnxruntime",
    )
    p.add_argument(
        "--onnx_dir",
        type=Path,
        default=None,
        help="an export folder (python -m ttczoo export) for --runtime onnx; default: "
        "export the model into the cache first",
    )
    p.add_argument(
        "--cache",
        type=_bool,
        default=True,
        help="cache per-frame features (default true; false recomputes every window)",
    )
    p.add_argument(
        "--source_fps",
        type=float,
        default=None,
        help="the source's rate when its timestamps are missing (image folders: 10)",
    )
    p.add_argument(
        "--store_size",
        type=int,
        default=None,
        help="resize frames to this square size first, as the training recordings "
        "were stored (default: straight to the model's input size)",
    )
    p.add_argument(
        "--timeout_s",
        type=float,
        default=10.0,
        help="how long a camera or stream may take to open or to give a frame",
    )
    p.add_argument("--threads", type=int, default=None, help="CPU threads for the model")
    p.add_argument("--device", default="cpu", help="torch device for --runtime torch")
    p.add_argument("--max_frames", type=int, default=None, help="stop after this many frames")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    return p


def _bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _default_csv(source: str) -> Path:
    stem = Path(source.rstrip("/")).stem if "://" not in source else "stream"
    stem = f"camera{source}" if source.isdigit() else stem
    return Path("runs") / "stream" / (re.sub(r"[^\w.-]+", "_", stem) + ".csv")


def _runtime(args, loaded):
    if args.runtime == "torch":
        from ttczoo.stream.runtime import TorchRuntime

        return TorchRuntime(loaded.net, device=args.device, threads=args.threads)
    from ttczoo.export.runtime import OnnxRuntime

    folder = args.onnx_dir
    if folder is None:
        from ttczoo.export.onnx import cached_export

        folder = cached_export(loaded)
    return OnnxRuntime.from_dir(folder, threads=args.threads)


def main(argv: list[str]) -> None:
    args = _parser().parse_args(argv)
    from ttczoo.stream.model import ModelLoadError, load_model
    from ttczoo.stream.overlay import OverlayStyle
    from ttczoo.stream.predictor import StreamingForecaster
    from ttczoo.stream.run import run_stream
    from ttczoo.stream.source import SourceError, open_source
    from ttczoo.stream.writers import WindowUnavailable

    try:
        loaded = load_model(args.model)
        runtime = _runtime(args, loaded)
        source = open_source(args.source, source_fps=args.source_fps, timeout_s=args.timeout_s)
    except (ModelLoadError, SourceError, ValueError, FileNotFoundError) as e:
        raise SystemExit(f"error: {e}") from None
    forecaster = StreamingForecaster.from_model(
        loaded, runtime=runtime, cache=args.cache, store_size=args.store_size
    )
    style = OverlayStyle(
        loaded.name,
        event_threshold=loaded.event_threshold,
        level=loaded.coverage if forecaster.level is not None else None,
        horizon_s=loaded.horizon_s,
    )
    csv_path = args.csv or _default_csv(args.source)
    try:
        summary = run_stream(
            source,
            forecaster,
            model_fps=loaded.fps,
            style=style,
            csv_path=csv_path,
            overlay_path=args.out,
            show=args.show,
            progress=not args.quiet,
            max_frames=args.max_frames,
        )
    except (WindowUnavailable, ValueError) as e:
        raise SystemExit(f"error: {e}") from None
    if args.plot is not None and summary.forecasts:
        from ttczoo.plots import plot_stream_csv

        plot_stream_csv(csv_path, args.plot, title=f"{loaded.name} on {source.name}")
    if not args.quiet or summary.stopped != "end":
        mode = "cached features" if forecaster.cache else "whole window"
        print(
            f"{source.name}: {summary.frames} frames, {summary.forecasts} forecasts "
            f"({runtime.name}, {mode}); latency p50 {summary.latency_percentile(50):.1f} ms, "
            f"p95 {summary.latency_percentile(95):.1f} ms; {summary.fps:.1f} frames/s end to end",
            file=sys.stderr,
        )
        written = [str(csv_path)] + [str(p) for p in (args.out, args.plot) if p is not None]
        print(f"wrote {', '.join(written)}", file=sys.stderr)
    if summary.stopped == "broken":
        raise SystemExit(f"error: {summary.error}; the files hold every frame before it")
    if summary.stopped == "interrupted":
        raise SystemExit(130)
