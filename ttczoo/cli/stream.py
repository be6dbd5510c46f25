"""``python -m ttczoo stream SOURCE``: forecast on a video, image folder, camera or stream URL.

    python -m ttczoo stream walk.mp4 --out overlay.mp4          # CSV + overlay video
    python -m ttczoo stream 0 --show                             # a camera, in a window
    python -m ttczoo stream frames/ --model runs/x/checkpoints/best.ckpt --plot ttc.png
    python -m ttczoo stream walk.mp4 --runtime onnx              # the exported ONNX graphs

Frames are resampled to the model's rate by their timestamps, prepared as training prepared
them (the whole frame squashed to the model's square input, no crop; RGB, or grey for a grey
net; the model's mean/std), and once the model's window is held every kept frame gives a forecast:
a row ``frame, time_s, ttc_s, ttc_lo, ttc_hi, p_event, latency_ms`` of the CSV, flushed as it
goes. For frame-wise backbones each new frame costs one backbone pass: the last frames' feature
maps are cached (``--cache false`` recomputes the window, the reference).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from ttczoo.cli.arguments import (
    CommandParser,
    output_file,
    positive_float,
    positive_int,
)
from ttczoo.cli.errors import USAGE, UserError

__all__ = ["main"]

DEFAULT_MODEL = "zoo:resnet8_concat6_hazard.synth2"


def _parser() -> argparse.ArgumentParser:
    p = CommandParser(
        prog="python -m ttczoo stream",
        description="Forecast time to near-collision on a video, image folder, camera or stream.",
    )
    p.add_argument("source", help="a video file, an image folder, a camera index (0) or a URL")
    p.add_argument(
        "--model",
        default=None,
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
        help="run this export folder (python -m ttczoo export) on onnxruntime instead of "
        "--model; --runtime onnx alone exports --model into the cache first",
    )
    p.add_argument(
        "--cache",
        type=_bool,
        default=True,
        help="cache per-frame features (default true; false recomputes every window)",
    )
    p.add_argument(
        "--source_fps",
        type=positive_float,
        default=None,
        help="the source's frame rate, over its timestamps (image folders: default 10)",
    )
    p.add_argument(
        "--store_size",
        type=positive_int,
        default=None,
        help="area-resize frames to this square side first, as training did (default: "
        "a checkpoint's data.image_size, else straight to the model's input size)",
    )
    p.add_argument(
        "--timeout_s",
        type=positive_float,
        default=10.0,
        help="how long a camera or stream may take to open or to give a frame",
    )
    p.add_argument("--threads", type=positive_int, default=None, help="CPU threads for the model")
    p.add_argument(
        "--device", default="cpu", help="torch device for --runtime torch (cpu, cuda:0, ...)"
    )
    p.add_argument(
        "--max_frames", type=positive_int, default=None, help="stop after this many frames"
    )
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


def _torch_threads(threads: int | None) -> None:
    if threads is not None:
        import torch

        torch.set_num_threads(threads)  # the process's: frame preparation and decoding too


def _forecaster(args):
    """The forecaster and what the overlay says of its model: (forecaster, name, threshold,
    coverage, horizon_s, fps)."""
    from ttczoo.stream.model import load_model
    from ttczoo.stream.predictor import StreamingForecaster

    if args.onnx_dir is not None:
        # The export describes its model (head, mean, level, frames): --model is not needed.
        from ttczoo.export.runtime import OnnxRuntime

        runtime = OnnxRuntime.from_dir(args.onnx_dir, threads=args.threads)
        forecaster = StreamingForecaster.from_runtime(
            runtime, cache=args.cache, store_size=args.store_size
        )
        return (
            forecaster,
            runtime.model_name,
            runtime.event_threshold,
            runtime.coverage,
            runtime.horizon_s,
            runtime.fps,
        )
    loaded = load_model(args.model or DEFAULT_MODEL)
    if args.runtime == "onnx":
        from ttczoo.export.onnx import cached_export
        from ttczoo.export.runtime import OnnxRuntime

        runtime = OnnxRuntime.from_dir(cached_export(loaded), threads=args.threads)
    else:
        from ttczoo.stream.runtime import TorchRuntime

        runtime = TorchRuntime(loaded.net, device=args.device)
    forecaster = StreamingForecaster.from_model(
        loaded, runtime=runtime, cache=args.cache, store_size=args.store_size
    )
    return (
        forecaster,
        loaded.name,
        loaded.event_threshold,
        loaded.coverage,
        loaded.horizon_s,
        loaded.fps,
    )


def _devices_here() -> str:
    """The torch devices this machine has, e.g. ``cpu, cuda:0..1``."""
    import torch

    found = ["cpu"]
    for kind in ("cuda", "mps", "xpu"):
        count = _device_count(torch, kind)
        if count:
            found.append(f"{kind}:0" if count == 1 else f"{kind}:0..{count - 1}")
    return ", ".join(found)


def _device_count(torch, kind: str) -> int:
    """How many ``kind`` devices torch sees here (0 without the backend or its driver)."""
    backend = getattr(torch, kind, None)
    try:
        return int(backend.device_count()) if hasattr(backend, "device_count") else 0
    except (RuntimeError, AssertionError):  # a build without that backend
        return 0


def _check_device(text: str) -> None:
    """Raise UserError unless ``--device`` names a torch device that exists here: torch says
    so only when the model moves there, in a long message or one about drivers."""
    import torch

    try:
        device = torch.device(text)
    except (RuntimeError, ValueError, TypeError):
        raise UserError(
            f"--device {text}: not a torch device (devices here: {_devices_here()})", code=USAGE
        ) from None
    if device.type == "cpu" or (device.index or 0) < _device_count(torch, device.type):
        return
    raise UserError(
        f"--device {text}: no such device here (devices here: {_devices_here()})", code=USAGE
    )


def _check_outputs(args, csv_path: Path) -> None:
    """Raise UserError naming the option unless every file the stream writes can be written:
    found now, not after the stream (the plot) or half-way through opening them."""
    from ttczoo.stream.writers import video_codec

    output_file("--csv", csv_path)
    if args.out is not None:
        output_file("--out", args.out)
        try:
            video_codec(args.out)
        except ValueError as e:
            raise UserError(f"--out {e}", code=USAGE) from None
    if args.plot is not None:
        output_file("--plot", args.plot)


def _check(args) -> None:
    """The checks of arguments that argparse's types cannot make alone, before any work."""
    if args.onnx_dir is not None and args.model is not None:
        raise UserError(
            f"--model {args.model} --onnx_dir {args.onnx_dir}: give one (an export carries "
            "its model), not both",
            code=USAGE,
        )
    if args.runtime == "torch":
        _check_device(args.device)
    _check_outputs(args, args.csv or _default_csv(args.source))
    if args.show:
        from ttczoo.stream.writers import window_problem

        problem = window_problem()
        if problem is not None:
            raise UserError(problem)


def main(argv: list[str]) -> None:
    args = _parser().parse_args(argv)
    if args.onnx_dir is not None:
        args.runtime = "onnx"
    _check(args)
    try:
        _stream(args)
    except KeyboardInterrupt:
        # Ctrl-C while the model loads, the export runs or a camera opens: nothing to close.
        print("stopped", file=sys.stderr)
        raise SystemExit(130) from None


def _stream(args) -> None:
    from ttczoo.stream.model import ModelLoadError
    from ttczoo.stream.overlay import OverlayStyle
    from ttczoo.stream.run import run_stream
    from ttczoo.stream.source import SourceError, open_source
    from ttczoo.stream.writers import WindowUnavailable

    # On onnxruntime, torch only prepares frames and decodes (tiny): one thread, so that idle
    # torch threads do not spin on the cores onnxruntime works on (25 % faster at 224 px).
    _torch_threads(args.threads if args.runtime == "torch" else 1)
    try:
        forecaster, name, threshold, coverage, horizon_s, model_fps = _forecaster(args)
        source = open_source(args.source, source_fps=args.source_fps, timeout_s=args.timeout_s)
    except (ModelLoadError, SourceError, ValueError, OSError) as e:
        raise SystemExit(f"error: {e}") from None
    style = OverlayStyle(
        name,
        event_threshold=threshold,
        level=coverage if forecaster.level is not None else None,
        horizon_s=horizon_s,
    )
    csv_path = args.csv or _default_csv(args.source)
    try:
        summary = run_stream(
            source,
            forecaster,
            model_fps=model_fps,
            style=style,
            csv_path=csv_path,
            overlay_path=args.out,
            show=args.show,
            progress=not args.quiet,
            max_frames=args.max_frames,
        )
    except (WindowUnavailable, ValueError, OSError) as e:
        raise SystemExit(f"error: {e}") from None
    written = [str(csv_path)] + ([str(args.out)] if args.out is not None else [])
    if args.plot is not None and summary.forecasts:
        from ttczoo.plots import plot_stream_csv

        plot_stream_csv(csv_path, args.plot, title=f"{name} on {source.name}")
        written.append(str(args.plot))
    elif args.plot is not None:
        print(f"note: no forecast was made, so no plot ({args.plot})", file=sys.stderr)
    if not args.quiet or summary.stopped != "end":
        mode = "cached features" if forecaster.cache else "whole window"
        print(
            f"{source.name}: {summary.frames} frames, {summary.forecasts} forecasts "
            f"({forecaster.runtime.name}, {mode}); latency p50 "
            f"{summary.latency_percentile(50):.1f} ms, p95 {summary.latency_percentile(95):.1f} "
            f"ms; {summary.fps:.1f} frames/s end to end",
            file=sys.stderr,
        )
        print(f"wrote {', '.join(written)}", file=sys.stderr)
    if summary.stopped == "broken":
        raise SystemExit(f"error: {summary.error}; the files hold every frame before it")
    if summary.stopped == "interrupted":
        raise SystemExit(130)
