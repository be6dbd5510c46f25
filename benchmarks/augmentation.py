"""What the training augmentation costs a clip: ttczoo's colour jitter against torchvision's.

    python benchmarks/augmentation.py [--sizes 64,112] [--frames 6] [--repeats 300]

One thread (torch's and OpenCV's), as in a loader worker. Per image size it times, in turns in
one run (medians, ms a clip of 6 RGB frames): torchvision's ``v2.ColorJitter`` and
:class:`ttczoo.data.transforms.ColourJitter` with the quickstart's ranges (``colour_jitter:
0.3``: brightness, contrast and saturation 0.3, hue 0.075), and the quickstart's whole training
augmentation (crop, flip, colour jitter, frame jitter) with each. Frames are a rendered
synthetic-world clip, so the pixels are what the loader sees.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import cv2
import numpy as np
import torch
from torchvision.transforms import v2

from ttczoo.data.transforms import ClipTransform, ColourJitter, train_transform
from ttczoo.world.synthetic import SyntheticWorld


def world_clip(size: int, frames: int) -> torch.Tensor:
    """``(frames, 3, size, size)`` uint8 frames of one rendered recording."""
    world = SyntheticWorld(num_recordings=1, duration_s=2.0, image_size=size, seed=3)
    rendered = world.render(world.simulate(0))
    clip = np.stack([next(rendered) for _ in range(frames)])
    return torch.from_numpy(clip).permute(0, 3, 1, 2).contiguous()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="64,112")
    parser.add_argument("--frames", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    torch.manual_seed(0)
    print(f"# augmentation, ms a clip of {args.frames} frames, one thread")
    print(f"machine: {platform.processor() or platform.machine()}, torch {torch.__version__}\n")
    print(
        "| size | torchvision jitter | ttczoo jitter | ratio | whole, torchvision | whole, ttczoo |"
    )
    print("|---:|---:|---:|---:|---:|---:|")
    s = 0.3
    for size in (int(x) for x in args.sizes.split(",")):
        clip = world_clip(size, args.frames)
        theirs = ClipTransform(v2.ColorJitter(s, s, s, s / 4))
        ours = ClipTransform(ColourJitter(s, s, s, s / 4))
        whole_ours = train_transform(0.5, colour_jitter=s, crop_scale=0.7, frame_jitter_p=0.2)
        steps = list(whole_ours.transform.transforms)
        steps[[isinstance(t, ColourJitter) for t in steps].index(True)] = theirs.transform
        whole_theirs = ClipTransform(v2.Compose(steps))
        timed = {
            "theirs": theirs,
            "ours": ours,
            "whole_theirs": whole_theirs,
            "whole_ours": whole_ours,
        }
        times: dict[str, list[float]] = {k: [] for k in timed}
        for i in range(args.repeats + 10):
            for name, transform in timed.items():
                start = time.perf_counter()
                transform(clip)
                if i >= 10:
                    times[name].append((time.perf_counter() - start) * 1e3)
        m = {k: statistics.median(v) for k, v in times.items()}
        print(
            f"| {size} | {m['theirs']:.2f} | {m['ours']:.2f} | {m['theirs'] / m['ours']:.2f} | "
            f"{m['whole_theirs']:.2f} | {m['whole_ours']:.2f} |"
        )


if __name__ == "__main__":
    main()
