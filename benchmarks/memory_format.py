"""Channels-last against NCHW convolution weights: training steps and single-frame passes, both
layouts in one run, alternating, on this machine.

    python benchmarks/memory_format.py [--repeats 12] [--threads N] [--quick]

Each row builds one net twice from the same seed, one with ``set_channels_last`` (what
``TTCModule`` and ``stream``'s PyTorch runtime do by default) and one left NCHW, and times them
in turns (ABAB...) so that the machine's drift falls on both alike:

- ``train``: one optimisation step (forward, loss, backward, AdamW) on a batch of float clips,
  as ``fit`` runs it; clips/s at the median step;
- ``frame``: one backbone pass on one frame in inference mode, as ``stream`` runs it per frame;
  ms at the median.

It prints the ratio (NCHW time / channels-last time: above 1 means channels-last is faster) and
the largest difference of the two layouts' outputs relative to their largest value (float
rounding: the layouts sum in different orders).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import torch

from ttczoo.models import create_model, set_channels_last

# (label, backbone, backbone_args, fuser, batch)
TRAIN = [
    ("resnet8 64px concat6 (quickstart)", "resnet8", {"image_size": 64, "in_channels": 3}, 32),
    ("resnet8 112px concat6", "resnet8", {"image_size": 112, "in_channels": 3}, 32),
    ("resnet18 112px concat6", "resnet18", {"image_size": 112}, 16),
    ("alexnet 112px concat6", "alexnet", {"image_size": 112}, 16),
]
FRAME = [
    ("resnet8 64px", "resnet8", {"image_size": 64, "in_channels": 3}),
    ("resnet8 200px grey (DroNet)", "resnet8", {"image_size": 200, "in_channels": 1}),
    ("resnet18 224px", "resnet18", {"image_size": 224}),
    ("vgg16 224px", "vgg16", {"image_size": 224}),
]
QUICK = {"resnet8 64px concat6 (quickstart)", "resnet8 64px", "resnet18 224px"}


def _pair(backbone: str, backbone_args: dict) -> tuple[torch.nn.Module, torch.nn.Module]:
    nets = []
    for channels_last in (False, True):
        torch.manual_seed(0)
        net = create_model(
            backbone,
            "concat",
            "regression",
            num_frames=6,
            backbone_args=backbone_args,
            fuser_args={"reduced_channels": 16},
            head_args={"hidden_features": 256},
            target_mean=2.0,
        )
        nets.append(set_channels_last(net, channels_last))
    return nets[0], nets[1]


def _alternate(steps: list, repeats: int, warmup: int = 2) -> list[float]:
    """Median seconds of each callable in ``steps``, run in turns."""
    times: list[list[float]] = [[] for _ in steps]
    for i in range(warmup + repeats):
        for j, step in enumerate(steps):
            start = time.perf_counter()
            step()
            if i >= warmup:
                times[j].append(time.perf_counter() - start)
    return [float(np.median(t)) for t in times]


def _difference(a: torch.Tensor, b: torch.Tensor) -> float:
    """Largest difference of two outputs relative to their largest value (float rounding:
    the layouts sum in different orders)."""
    return float((a - b).abs().max() / a.abs().max().clamp_min(1e-12))


def train_row(label: str, backbone: str, args: dict, batch: int, repeats: int) -> str:
    nets = _pair(backbone, args)
    size = args["image_size"]
    clip = torch.randn(batch, 6, args.get("in_channels", 3), size, size)
    target = torch.randn(batch, 1)
    optimisers = [torch.optim.AdamW(n.parameters(), lr=1e-4) for n in nets]
    with torch.no_grad():  # the same function in both layouts
        nets[0].eval(), nets[1].eval()
        same = _difference(nets[0](clip[:2]), nets[1](clip[:2]))
        nets[0].train(), nets[1].train()

    def step(net, opt):
        def run():
            loss = (net(clip) - target).square().mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        return run

    nchw, cl = _alternate([step(n, o) for n, o in zip(nets, optimisers)], repeats)
    return (
        f"| train | {label} | {batch} | {batch / nchw:.1f} | {batch / cl:.1f} | "
        f"{nchw / cl:.2f} | {same:.1e} |"
    )


def frame_row(label: str, backbone: str, args: dict, repeats: int) -> str:
    nets = [n.eval() for n in _pair(backbone, args)]
    size = args["image_size"]
    frame = torch.randn(1, args.get("in_channels", 3), size, size)
    with torch.inference_mode():
        same = _difference(
            nets[0].backbone.forward_frames(frame), nets[1].backbone.forward_frames(frame)
        )

    def run(net):
        @torch.inference_mode()
        def step():
            net.backbone.forward_frames(frame)

        return step

    nchw, cl = _alternate([run(n) for n in nets], repeats * 10, warmup=5)
    return (
        f"| frame | {label} | 1 | {nchw * 1e3:.2f} ms | {cl * 1e3:.2f} ms | {nchw / cl:.2f} | "
        f"{same:.1e} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=12, help="timed steps per layout")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--quick", action="store_true", help="three rows, fewer repeats")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    repeats = 4 if args.quick else args.repeats
    print("# convolution weights channels-last vs NCHW, N = 6 frames, concat fuser")
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, torch "
        f"{torch.__version__}, {torch.get_num_threads()} threads\n"
    )
    print(
        "| pass | model | batch | NCHW | channels-last | NCHW / channels-last "
        "| largest difference |"
    )
    print("|---|---|---:|---:|---:|---:|---|")
    for label, backbone, b_args, batch in TRAIN:
        if not args.quick or label in QUICK:
            print(train_row(label, backbone, b_args, batch, repeats), flush=True)
    for label, backbone, b_args in FRAME:
        if not args.quick or label in QUICK:
            n = max(2, repeats // 4) if backbone == "vgg16" else repeats
            print(frame_row(label, backbone, b_args, n), flush=True)
    print("\ntrain: clips/s at the median step; frame: median ms of one backbone pass")


if __name__ == "__main__":
    main()
