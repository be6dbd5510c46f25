"""Peak memory of annotating one large raw recording, against the recording's size on disk.

    python benchmarks/annotate_memory.py [--frames 300] [--width 1344] [--height 798]
        [--points 30000] [--versions 7.3 5] [--work DIR]

Writes one raw ``.mat`` recording per MATLAB version at the released rigs' image size (left and
right images, a LIDAR cloud per frame, one person box per frame), then runs ``python -m ttczoo
annotate`` on it in a fresh process and reports that process's peak RSS next to the file's size,
and the peak of ``annotate --help`` (the fixed cost of the process). A v7.3 file is
read a frame at a time; a v5 file one variable (e.g. all left images) at a time, because
``scipy.io.loadmat`` cannot read part of a cell array.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ttczoo.data.mat import write_raw_mat

#: Runs a command and prints the peak RSS (bytes) of that child alone.
_MEASURE = (
    "import resource, subprocess, sys; "
    "rc = subprocess.run(sys.argv[1:]).returncode; "
    "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024); "
    "sys.exit(rc)"
)


def peak_rss(args: list[str]) -> tuple[int, float]:
    """Peak RSS in bytes and wall seconds of ``python ARGS`` in a fresh process."""
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", _MEASURE, sys.executable, *args],
        capture_output=True,
        text=True,
        check=False,
    )
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"python {' '.join(args)} failed:\n{done.stderr[-2000:]}")
    return int(done.stdout.strip().splitlines()[-1]), seconds


def write_recording(path: Path, frames: int, width: int, height: int, points: int, version: str):
    """A raw recording of ``frames`` distinct frames (noise shifted by 7 px a frame).

    The right images repeat the left ones and every frame has the same cloud: what is measured
    is the reader's memory, which does not depend on the pixel values.
    """
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    lefts = [np.roll(base, 7 * k, axis=1) for k in range(frames)]
    cloud = np.c_[rng.uniform(0.5, 20, (points, 3)), rng.integers(0, 16, (points, 1))]
    write_raw_mat(path, lefts, lefts, [cloud] * frames, version=version)


def write_boxes(folder: Path, frames: int, width: int, height: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    box = f"{width * 0.4:.1f} {height * 0.2:.1f} {width * 0.6:.1f} {height * 0.95:.1f} 0.99\n"
    for k in range(frames):
        (folder / f"{k:06d}.txt").write_text(box)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--width", type=int, default=1344)
    parser.add_argument("--height", type=int, default=798)
    parser.add_argument("--points", type=int, default=30000, help="LIDAR points per frame")
    parser.add_argument("--versions", nargs="+", default=["7.3", "5"], choices=["7.3", "5"])
    parser.add_argument("--work", type=Path, default=None, help="keep the files here")
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="ttczoo_annotate_memory_"))
    work.mkdir(parents=True, exist_ok=True)

    fixed, _ = peak_rss(["-m", "ttczoo", "annotate", "--help"])
    fixed_mib = fixed / 2**20
    print(
        f"{args.frames} frames of {args.width}x{args.height} (left + right), "
        f"{args.points} LIDAR points per frame; work dir {work}"
    )
    print(f"python -m ttczoo annotate --help: peak RSS {fixed_mib:.0f} MiB")
    print(
        f"{'version':>7} {'file MiB':>9} {'peak RSS MiB':>13} {'minus fixed':>14} "
        f"{'peak / file':>11} {'frames/s':>9}"
    )
    for version in args.versions:
        mat = work / f"big_v{version.replace('.', '')}.mat"
        if not mat.is_file():
            write_recording(mat, args.frames, args.width, args.height, args.points, version)
        boxes = work / f"boxes_{mat.stem}"
        write_boxes(boxes, args.frames, args.width, args.height)
        out = work / f"out_{mat.stem}"
        subprocess.run(["rm", "-rf", str(out)], check=True)
        cmd = ["-m", "ttczoo", "annotate", str(mat), "--calib", "rig1", "--boxes", str(boxes)]
        cmd += ["--out", str(out), "--image-size", "224", "--no-progress"]
        peak, seconds = peak_rss(cmd)
        size = mat.stat().st_size / 2**20
        print(
            f"{version:>7} {size:>9.0f} {peak / 2**20:>13.0f} {peak / 2**20 - fixed_mib:>14.0f} "
            f"{peak / 2**20 / size:>11.2f} {args.frames / seconds:>9.1f}"
        )


if __name__ == "__main__":
    main()
