"""Peak memory of one training epoch over two data sets of different sizes.

    python benchmarks/memory.py [--sizes 12 48] [--image-size 64] [--workers 0 2]

Generates one synthetic world of ``max(--sizes)`` recordings (cached), exposes its first ``n``
recordings as a folder of links for each size, and trains one epoch of a tiny model (ResNet-8 +
pool fuser, stereo, flips) with a real ``Trainer.fit`` in a fresh process per (size, workers).
Each process reports

- ``ru_maxrss``: ``resource.getrusage`` peak RSS of the trainer process and of its largest
  child (``RUSAGE_CHILDREN``: a loader worker, or a helper process forked at start-up when
  there are no workers), as the kernel counts it — including pages of the
  memory-mapped frame files that are resident while mapped (page cache, reclaimable);
- ``anon``: the peak of anonymous memory (``RssAnon`` in ``/proc``, trainer + workers summed),
  sampled every 20 ms: the memory the process really owns.

A data module that held the data set's pixels would show ``anon`` growing with the data set.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

MIB = 1024 * 1024


def _status(pid: int | str = "self") -> dict[str, int]:
    out = {}
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key in ("VmRSS", "RssAnon", "RssFile"):
                    out[key] = int(value.split()[0]) * 1024
    except OSError:
        pass
    return out


def _children() -> list[str]:
    try:
        with open(f"/proc/self/task/{os.getpid()}/children") as f:
            return f.read().split()
    except OSError:
        return []


class AnonSampler(threading.Thread):
    """Samples RssAnon of this process plus its children; keeps the peak."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.peak_anon = self.peak_file = 0
        self.running = True

    def run(self) -> None:
        while self.running:
            stats = [_status()] + [_status(pid) for pid in _children()]
            self.peak_anon = max(self.peak_anon, sum(s.get("RssAnon", 0) for s in stats))
            self.peak_file = max(self.peak_file, sum(s.get("RssFile", 0) for s in stats))
            time.sleep(0.02)


def child(args: argparse.Namespace) -> None:
    """One measured epoch (run in a fresh process)."""
    import lightning as L
    import torch

    from ttczoo.data.datamodule import ClipDataModule
    from ttczoo.data.sources import Recordings
    from ttczoo.module import TTCModule

    workers = args.workers[0]
    torch.set_num_threads(max(1, (os.cpu_count() or 2) - workers))
    sampler = AnonSampler()
    sampler.start()
    data = ClipDataModule(
        Recordings(args.root),
        num_frames=6,
        batch_size=32,
        num_workers=workers,
        window_step=args.window_step,
        stereo=True,
    )
    data.setup("fit")
    model = TTCModule(
        backbone="resnet8",
        backbone_args={"in_channels": 3, "image_size": args.image_size},
        fuser="pool",
        head_args={"hidden_features": 64},
        num_frames=6,
        target_mean=data.target_mean,
    )
    trainer = L.Trainer(
        max_epochs=1,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        num_sanity_val_steps=0,
    )
    start = time.perf_counter()
    trainer.fit(model, datamodule=data)
    seconds = time.perf_counter() - start
    sampler.running = False
    sampler.join()
    frames = sum(r.num_frames * len(r.cameras) for r in data.source.recordings())
    pixels = frames * args.image_size**2 * 3
    print(
        json.dumps(
            {
                "self_maxrss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
                "children_maxrss": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024,
                "anon": sampler.peak_anon,
                "file": sampler.peak_file,
                "samples": len(data.dataset("train")),
                "seconds": seconds,
                "pixels": pixels,
            }
        )
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[12, 48])
    parser.add_argument("--workers", type=int, nargs="+", default=[0, 2])
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--duration", type=float, default=30.0, help="seconds per recording")
    parser.add_argument("--window-step", type=int, default=4, help="every k-th training window")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--root", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args)
        return
    from ttczoo.data.recordings import find_recordings
    from ttczoo.world.synthetic import SyntheticWorld

    world = SyntheticWorld(
        seed=11,
        num_recordings=max(args.sizes),
        duration_s=args.duration,
        image_size=args.image_size,
    )
    recordings = find_recordings(world.generate())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes:
            root = Path(tmp) / f"n{size}"
            root.mkdir()
            for rec in recordings[:size]:
                (root / rec.name).symlink_to(rec)
            for workers in args.workers:
                command = [sys.executable, __file__, "--child", "--root", str(root)]
                command += ["--workers", str(workers), "--image-size", str(args.image_size)]
                command += ["--window-step", str(args.window_step)]
                done = subprocess.run(command, capture_output=True, text=True, check=False)
                if done.returncode != 0:
                    sys.exit(f"measurement failed:\n{done.stderr[-3000:]}")
                rows.append((size, workers, json.loads(done.stdout.strip().splitlines()[-1])))
    print(
        f"peak memory of one training epoch (ResNet-8 + pool, {args.image_size} px, 6 frames, "
        f"batch 32, stereo + flips, every {args.window_step}th window), MiB"
    )
    print(
        f"{'recs':>5} {'pixels':>7} {'workers':>7} {'samples':>7} {'s':>6} "
        f"{'maxrss main':>11} {'maxrss child':>12} {'anon peak':>9} {'file peak':>9}"
    )
    for size, workers, r in rows:
        print(
            f"{size:>5} {r['pixels'] / MIB:>7.0f} {workers:>7} {r['samples']:>7} "
            f"{r['seconds']:>6.1f} {r['self_maxrss'] / MIB:>11.0f} "
            f"{r['children_maxrss'] / MIB:>12.0f} {r['anon'] / MIB:>9.0f} {r['file'] / MIB:>9.0f}"
        )
    small, large = min(args.sizes), max(args.sizes)
    for workers in args.workers:
        a = next(r for s, w, r in rows if s == small and w == workers)
        b = next(r for s, w, r in rows if s == large and w == workers)
        print(
            f"workers {workers}: {large}/{small} recordings ({b['pixels'] / a['pixels']:.1f}x "
            f"pixels): maxrss main x{b['self_maxrss'] / a['self_maxrss']:.2f}, "
            f"anon peak x{b['anon'] / a['anon']:.2f}"
        )


if __name__ == "__main__":
    main()
