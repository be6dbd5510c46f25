"""Parameters, GFLOPs and CPU forward time per clip: every registered backbone and the paper models.

    python benchmarks/models.py [--quick] [--repeats 5] [--threads N] [--config configs/X.yaml ...]

Backbones run at their paper input size (224 px; DroNet's ResNet-8 gray at 200 px) for the
paper's frame counts (1, 4 and 6 frames for the frame-wise 2D nets, 4 for I3D) on normalised
float clips; the ``timm`` backbone is measured with its default ``model_name`` (resnet18).
Whole models are TTCNets built with ``ttczoo.create_model`` from each config's ``model``
section (the five paper configs and the framework's other fusers by default), fed uint8
clips at their input size, normalisation included.

GFLOPs = FLOPs / 1e9 per clip, counted by ``torch.utils.flop_counter.FlopCounterMode`` (a
multiply-add is 2 FLOPs; convolutions and matrix products only, so pooling, activations and
normalisation are left out); LSTM cells, which it does not see, are added analytically. Time is
the median over ``--repeats`` forward passes after a warm-up, batch 1, ``eval()``, ``no_grad``,
measured in this run on this machine's CPU with torch's default thread count unless
``--threads`` is given. Prints Markdown tables.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import OmegaConf
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

import ttczoo
from ttczoo.models.parts import BACKBONES

REPO = Path(__file__).resolve().parents[1]
# The paper's results in its order (DESIGN.md §1), then the framework's other temporal fusers.
DEFAULT_CONFIGS = [
    "configs/paper/resnet8_dronet.yaml",
    "configs/paper/alexnet_gandhi.yaml",
    "configs/paper/vgg16_single.yaml",
    "configs/paper/i3d_4f.yaml",
    "configs/paper/msvgg6.yaml",
    "configs/resnet18_lstm6.yaml",
    "configs/resnet18_conv3d6.yaml",
]
# Backbone keyword arguments of the paper's input, where not 224 px RGB.
PAPER_INPUT = {"resnet8": {"image_size": 200, "in_channels": 1}}
FRAME_WISE_FRAMES = (1, 4, 6)
SPATIOTEMPORAL_FRAMES = (4,)


@dataclass
class Row:
    name: str
    input: str
    frames: int
    params: int
    gflops: float
    ms: float
    note: str = ""


def count_flops(model: nn.Module, x: torch.Tensor) -> int:
    """FLOPs of ``model(x)`` (multiply-add = 2), LSTM cells included."""
    extra = 0

    def lstm_flops(module: nn.LSTM, inputs, output) -> None:
        nonlocal extra
        seq = inputs[0]
        batch, steps = (seq.shape[0], seq.shape[1]) if module.batch_first else seq.shape[1::-1]
        directions = 2 if module.bidirectional else 1
        for layer in range(module.num_layers):
            width_in = module.input_size if layer == 0 else module.hidden_size * directions
            # 4 gates, each W_ih x + W_hh h: a (4H x (I + H)) mat-vec per step and direction.
            gates = 4 * module.hidden_size * (width_in + module.hidden_size)
            extra += 2 * gates * batch * steps * directions

    hooks = [m.register_forward_hook(lstm_flops) for m in model.modules() if isinstance(m, nn.LSTM)]
    try:
        with FlopCounterMode(display=False) as counter:
            model(x)
    finally:
        for hook in hooks:
            hook.remove()
    return int(counter.get_total_flops()) + extra


def median_ms(model: nn.Module, x: torch.Tensor, repeats: int, warmup: int) -> float:
    for _ in range(warmup):
        model(x)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        model(x)
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times)


def measure(model: nn.Module, x: torch.Tensor, args: argparse.Namespace) -> tuple[float, float]:
    """``(GFLOPs, milliseconds)`` per clip of ``model(x)``."""
    with torch.no_grad():
        gflops = count_flops(model, x) / 1e9
        ms = median_ms(model, x, args.repeats, args.warmup)
    return gflops, ms


def num_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def describe_input(spec, dtype: str) -> str:
    h, w = spec.image_size
    return f"{h}x{w} {'gray' if spec.channels == 1 else 'RGB'} {dtype}"


def backbone_rows(args: argparse.Namespace) -> list[Row]:
    rows = []
    for name in BACKBONES.names():
        kwargs = {"image_size": 224, **PAPER_INPUT.get(name, {})}
        backbone = BACKBONES.build(name, **kwargs).eval()
        spec = backbone.input_spec
        frames = FRAME_WISE_FRAMES if backbone.frame_wise else SPATIOTEMPORAL_FRAMES
        for t in frames:
            x = torch.randn(1, t, spec.channels, *spec.image_size)
            gflops, ms = measure(backbone, x, args)
            shown = describe_input(spec, "float")
            rows.append(Row(name, shown, t, num_params(backbone), gflops, ms))
            print(f"  {name:>16} {t} frame(s): {gflops:8.2f} GFLOPs {ms:9.1f} ms", flush=True)
    return rows


def net_from_config(path: Path) -> tuple[ttczoo.TTCNet, dict]:
    """The TTCNet a config trains, built from its model section (random weights)."""
    config = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    model = config["model"]
    net = ttczoo.create_model(
        model.get("backbone", "resnet8"),
        model.get("fuser", "concat"),
        model.get("head", "regression"),
        num_frames=model.get("num_frames", 6),
        backbone_args=model.get("backbone_args"),
        fuser_args=model.get("fuser_args"),
        head_args=model.get("head_args"),
    )
    return net.eval(), model


def paper_mae(path: Path) -> str:
    """The ``MAE a ± b s`` a config's header comment quotes from the paper, if any."""
    header = "".join(line for line in path.read_text().splitlines(True) if line.startswith("#"))
    found = re.search(r"MAE (\d+\.\d+ ± \d+\.\d+) s", header)
    return found.group(1) if found and "paper" in path.parts else ""


def config_rows(paths: list[Path], args: argparse.Namespace) -> list[Row]:
    rows = []
    for path in paths:
        net, model = net_from_config(path)
        spec = net.input_spec
        x = torch.randint(0, 256, (1, net.num_frames, 3, *spec.image_size), dtype=torch.uint8)
        gflops, ms = measure(net, x, args)
        parts = f"{model['backbone']} + {model.get('fuser', 'concat')} + {model.get('head')}"
        label = f"`{path.relative_to(REPO) if path.is_relative_to(REPO) else path}` ({parts})"
        row = Row(label, describe_input(spec, "uint8"), net.num_frames, num_params(net), gflops, ms)
        row.note = paper_mae(path)
        rows.append(row)
        print(f"  {path.name:>24}: {gflops:8.2f} GFLOPs {ms:9.1f} ms", flush=True)
    return rows


def table(rows: list[Row], first: str, with_note: bool = False) -> str:
    head = [first, "input", "frames", "params (M)", "GFLOPs/clip", "CPU ms/clip"]
    if with_note:
        head.append("paper MAE ± std (s)")
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * 5) + "|"]
    if with_note:
        lines[1] += "---:|"
    for r in rows:
        cells = [r.name, r.input, str(r.frames), f"{r.params / 1e6:.2f}", f"{r.gflops:.2f}"]
        cells.append(f"{r.ms:.1f}")
        if with_note:
            cells.append(r.note or "–")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load_average() -> str:
    """The 1-minute load average (other work on the CPU slows the timings), or "n/a"."""
    return f"{os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else "n/a"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 timed runs, 1 warm-up")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs (median reported)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed runs first")
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads")
    parser.add_argument(
        "--config", action="append", type=Path, help="config(s) to build whole models from"
    )
    parser.add_argument("--no-backbones", action="store_true", help="only the whole models")
    args = parser.parse_args()
    if args.quick:
        args.repeats, args.warmup = 2, 1
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    configs = [p if p.is_absolute() else Path.cwd() / p for p in args.config or []] or [
        REPO / p for p in DEFAULT_CONFIGS
    ]

    setup = (
        f"CPU: {cpu_name()}, {torch.get_num_threads()} thread(s), torch {torch.__version__}; "
        f"batch 1, eval, no_grad; median of {args.repeats} runs after {args.warmup} warm-up(s); "
        f"load average at start {load_average()}"
    )
    print(setup, flush=True)
    sections = []
    if not args.no_backbones:
        print("backbones:", flush=True)
        rows = backbone_rows(args)
        sections.append("Backbones (normalised float clips):\n\n" + table(rows, "backbone"))
    print("whole models:", flush=True)
    rows = config_rows(configs, args)
    sections.append(
        "Whole models, TTCNet from each config (uint8 clips, normalisation included):\n\n"
        + table(rows, "config", with_note=True)
    )
    print("\n" + setup + "\n\n" + "\n\n".join(sections))


if __name__ == "__main__":
    main()
