"""Streaming latency: cached features against the recomputed window, PyTorch against ONNX, and a
whole video end to end, in one run on this machine.

    python benchmarks/streaming.py [--quick] [--repeats 60] [--threads N] [--no-onnx]
        [--models resnet8] [--no-video]

Each model is a TTCNet (random weights: speed does not depend on them) over N = 6 frames with
the concat fuser, as the paper's multi-stream nets; frames arrive as 640x480 RGB (a VGA camera)
and every push includes preparing the frame (area resize to the input, normalisation), the
fuser and head, and decoding seconds. Per model it prints:

- ``backbone``: one backbone pass on one prepared frame (p50);
- ``frame``: preparing a VGA frame and its backbone pass (p50), the floor for any per-frame path
  (a push must prepare its frame);
- ``cached``: :class:`~ttczoo.stream.StreamingForecaster` with the feature cache, p50 / p95,
  and the ratio of its p50 to the backbone pass (the issue's goal: <= 1.15) and to the frame;
- ``recomputed``: the same forecaster with ``cache=False`` (N backbone passes per frame);
- forecasts/s at the cached p50;
- ``onnx``: the exported encoder alone, the cached path on onnxruntime (encoder and fuser + head
  graphs; frames still prepared and forecasts decoded in torch), its ratios to the encoder pass
  and to the frame (preparation + encoder), and forecasts/s.

Then decoding one forecast (batch 1, a 90 % interval) for every registered head, its readings one
by one (``Head.readings``'s default: point, interval, P(event)) against the head's own
``readings`` (the hazard head reads them in one pass), alternating, p50 microseconds.

Then the quickstart model on a 30 fps 640x480 video file resampled to 10 fps: decoded frames per
second and forecasts per second end to end (decoding, resampling, forecasting, CSV), against
the model-only figure, to show whether decoding starves the model.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from ttczoo.models import create_model
from ttczoo.models.heads import Head
from ttczoo.models.parts import HEADS
from ttczoo.stream import StreamingForecaster, TorchRuntime, prepare_frame
from ttczoo.stream.model import LoadedModel
from ttczoo.stream.overlay import OverlayStyle
from ttczoo.stream.run import run_stream
from ttczoo.stream.source import open_source

NUM_FRAMES = 6
# (label, backbone, backbone_args, fuser_args, head_args)
MODELS = [
    (
        "resnet8 64px (quickstart)",
        "resnet8",
        {"image_size": 64, "in_channels": 3},
        {"reduced_channels": 16},
        {"hidden_features": 256},
    ),
    (
        "resnet8 200px gray (DroNet)",
        "resnet8",
        {"image_size": 200, "in_channels": 1},
        {"reduced_channels": 16},
        {"hidden_features": 256},
    ),
    (
        "resnet18 112px",
        "resnet18",
        {"image_size": 112},
        {"reduced_channels": 16},
        {"hidden_features": 512},
    ),
    (
        "resnet18 224px",
        "resnet18",
        {"image_size": 224},
        {"reduced_channels": 16},
        {"hidden_features": 512},
    ),
    (
        "vgg16 224px (msvgg6, paper)",
        "vgg16",
        {"image_size": 224},
        {"reduced_channels": 16},
        {"hidden_features": 2048},
    ),
]
QUICK = {"resnet8 64px (quickstart)", "resnet18 112px"}


def _net(backbone, backbone_args, fuser_args, head_args):
    torch.manual_seed(0)
    net = create_model(
        backbone,
        "concat",
        "regression",
        num_frames=NUM_FRAMES,
        backbone_args=backbone_args,
        fuser_args=fuser_args,
        head_args=head_args,
        target_mean=2.0,
    )
    return net.eval()


def _frames(count: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (480, 640, 3), dtype=np.uint8) for _ in range(count)]


def _percentiles(times_ms: list[float]) -> tuple[float, float]:
    return float(np.percentile(times_ms, 50)), float(np.percentile(times_ms, 95))


def time_backbone(net, frames, repeats: int, runtime=None, *, prepare: bool = False) -> float:
    """p50 ms of one backbone pass on one prepared frame (PyTorch eager unless given); with
    ``prepare``, of preparing a VGA frame and its pass."""
    runtime = runtime if runtime is not None else TorchRuntime(net)
    x = prepare_frame(frames[0], net.input_spec)[None]
    out = []
    for i in range(repeats + 3):
        start = time.perf_counter()
        runtime.encode(
            prepare_frame(frames[i % len(frames)], net.input_spec)[None] if prepare else x
        )
        if i >= 3:
            out.append((time.perf_counter() - start) * 1e3)
    return _percentiles(out)[0]


def time_stream(forecaster: StreamingForecaster, frames, repeats: int) -> tuple[float, float]:
    """p50, p95 ms of a push once the window is held (warm-up pushes left out)."""
    out = []
    for i in range(forecaster.span + 3 + repeats):
        f = forecaster.push(frames[i % len(frames)])
        if f is not None and i >= forecaster.span + 3:
            out.append(f.latency_ms)
    return _percentiles(out)


def onnx_forecaster(net, folder: Path) -> StreamingForecaster | None:
    try:
        from ttczoo.export.onnx import export_onnx
        from ttczoo.export.runtime import OnnxRuntime
    except ImportError:
        return None
    model = LoadedModel(net=net, name="bench")
    # As stream --runtime onnx's cached export: with the reduced graphs its cache runs.
    export_onnx(model, folder, reduced=True)
    return StreamingForecaster.from_model(model, runtime=OnnxRuntime.from_dir(folder))


def time_readings(repeats: int) -> list[tuple[str, float, float]]:
    """Per head: p50 us of its readings one by one and of its own ``readings``, in turns."""
    rows = []
    for name in HEADS.names():
        torch.manual_seed(0)
        head = HEADS.build(name, 256).eval()
        with torch.inference_mode():
            prediction = head(torch.randn(1, 256))
            separate, own = [], []
            for _ in range(repeats + 20):
                for read, out in ((Head.readings, separate), (type(head).readings, own)):
                    start = time.perf_counter()
                    read(head, prediction, 0.9)
                    out.append((time.perf_counter() - start) * 1e6)
        rows.append((name, float(np.median(separate[20:])), float(np.median(own[20:]))))
    return rows


def write_vga_video(path: Path, seconds: float, fps: float = 30.0) -> Path:
    """A 640x480 video of a disc that grows, as someone walking up to the camera."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (640, 480))
    rng = np.random.default_rng(0)
    background = rng.integers(40, 200, (480, 640, 3), dtype=np.uint8)
    for i in range(int(seconds * fps)):
        frame = background.copy()
        cv2.circle(frame, (320 + int(80 * np.sin(i / 20)), 260), 10 + i % 150, (60, 120, 200), -1)
        writer.write(frame)
    writer.release()
    return path


def end_to_end(net, seconds: float) -> dict[str, float]:
    """The quickstart net on a 30 fps VGA file: frames/s and forecasts/s, decoding included."""
    with tempfile.TemporaryDirectory() as tmp:
        video = write_vga_video(Path(tmp) / "walk.mp4", seconds)
        model = LoadedModel(net=net, name="bench")
        # Decoding alone, for reference.
        start, decoded = time.perf_counter(), 0
        with open_source(video) as source:
            for _ in source:
                decoded += 1
        decode_fps = decoded / (time.perf_counter() - start)
        forecaster = StreamingForecaster.from_model(model)
        with open_source(video) as source:
            summary = run_stream(
                source,
                forecaster,
                model_fps=10.0,
                style=OverlayStyle("bench"),
                csv_path=Path(tmp) / "f.csv",
                progress=False,
            )
    return {
        "frames": summary.frames,
        "forecasts": summary.forecasts,
        "decode_fps": decode_fps,
        "frames_per_s": summary.frames / summary.wall_s,
        "forecasts_per_s": summary.forecasts / summary.wall_s,
        "video_s": seconds,
        "wall_s": summary.wall_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="two models, fewer repeats")
    parser.add_argument("--repeats", type=int, default=60)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--no-onnx", action="store_true", help="leave the onnxruntime path out")
    parser.add_argument("--video-s", type=float, default=30.0, help="length of the test video")
    parser.add_argument(
        "--models",
        nargs="+",
        default=None,
        metavar="TEXT",
        help="only the models whose label contains one of these (default: all)",
    )
    parser.add_argument("--no-video", action="store_true", help="leave the end-to-end run out")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    repeats = 15 if args.quick else args.repeats
    print(f"# streaming latency, N = {NUM_FRAMES}, 640x480 RGB frames in, batch 1")
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, torch "
        f"{torch.__version__}, {torch.get_num_threads()} threads\n"
    )
    print(
        "| model | backbone p50 ms | frame p50 ms | cached p50 / p95 ms | cached / backbone | "
        "cached / frame | recomputed p50 / p95 ms | forecasts/s | onnx encoder p50 ms | onnx "
        "frame p50 ms | onnx cached p50 / p95 ms | onnx cached / encoder | onnx cached / frame "
        "| onnx forecasts/s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    quickstart = None
    for label, backbone, b_args, f_args, h_args in MODELS:
        if args.quick and label not in QUICK:
            continue
        if args.models and not any(m in label for m in args.models):
            continue
        net = _net(backbone, b_args, f_args, h_args)
        quickstart = net if label == MODELS[0][0] else quickstart
        n = max(8, repeats // 4) if backbone == "vgg16" else repeats
        frames = _frames(8)
        model = LoadedModel(net=net, name=label)
        base = time_backbone(net, frames, n)
        frame = time_backbone(net, frames, n, prepare=True)
        cached = time_stream(StreamingForecaster.from_model(model, cache=True), frames, n)
        whole = time_stream(
            StreamingForecaster.from_model(model, cache=False), frames, max(5, n // 3)
        )
        onnx = "- | - | - | - | - | -"
        if not args.no_onnx:
            with tempfile.TemporaryDirectory() as tmp:
                f = onnx_forecaster(net, Path(tmp))
                if f is not None:
                    # As stream --runtime onnx: torch (frame preparation, decoding) on one
                    # thread, so that its idle threads do not spin against onnxruntime's.
                    threads = torch.get_num_threads()
                    torch.set_num_threads(1)
                    encoder = time_backbone(net, frames, n, runtime=f.runtime)
                    o_frame = time_backbone(net, frames, n, runtime=f.runtime, prepare=True)
                    o = time_stream(f, frames, n)
                    torch.set_num_threads(threads)
                    onnx = (
                        f"{encoder:.2f} | {o_frame:.2f} | {o[0]:.2f} / {o[1]:.2f} | "
                        f"{o[0] / encoder:.2f} | {o[0] / o_frame:.2f} | {1e3 / o[0]:.0f}"
                    )
        print(
            f"| {label} | {base:.2f} | {frame:.2f} | {cached[0]:.2f} / {cached[1]:.2f} | "
            f"{cached[0] / base:.2f} | {cached[0] / frame:.2f} | {whole[0]:.2f} / {whole[1]:.2f} | "
            f"{1e3 / cached[0]:.0f} | {onnx} |",
            flush=True,
        )
    print("\n| head | readings one by one p50 us | own readings p50 us | ratio |")
    print("|---|---|---|---|")
    for name, separate, own in time_readings(20 if args.quick else 500):
        print(f"| {name} | {separate:.0f} | {own:.0f} | {separate / own:.2f} |")
    if args.no_video:
        return
    # The quickstart net, also where --models left its row out.
    quickstart = quickstart if quickstart is not None else _net(*MODELS[0][1:])
    r = end_to_end(quickstart, 10.0 if args.quick else args.video_s)
    print(
        f"\nend to end, resnet8 64px on a {r['video_s']:.0f} s 30 fps 640x480 mp4 resampled to "
        f"10 fps: {r['frames']} frames, {r['forecasts']} forecasts in {r['wall_s']:.2f} s"
    )
    print(f"- decoding alone: {r['decode_fps']:.0f} frames/s")
    print(
        f"- end to end: {r['frames_per_s']:.0f} frames/s decoded and handled, "
        f"{r['forecasts_per_s']:.0f} forecasts/s ({r['frames_per_s'] / 30:.1f}x real time)"
    )


if __name__ == "__main__":
    main()
