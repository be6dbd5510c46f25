"""Synthetic world benchmark: rendering speed and the spread of time-to-collision targets.

    python benchmarks/world_render.py [--sizes 64 112] [--sheet /tmp/world_sheet.png]

Prints frames per second of one process (one core) per image size for world versions 2 and 3
side by side (and their ratio), the simulation cost per recording, the histogram of TTC targets
of each version's windows in 1-s buckets (targets by the task's rule, computed here from the
labels), and the share of positive frames. With
``--sheet`` it also saves a contact sheet: rows are recordings, columns frames 6, 3 and 1 s
before a near collision, the first near-collision frame, and the right camera at that frame.
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np

from ttczoo.world.synthetic import SyntheticWorld


def ttc_targets(labels: np.ndarray, fps: float, horizon_s: float, num_frames: int) -> np.ndarray:
    """TTC (s) of every window of ``num_frames`` with a positive label in its horizon."""
    horizon = int(round(horizon_s * fps))
    out = []
    for n in range(num_frames - 1, len(labels)):
        ahead = np.flatnonzero(labels[n + 1 : n + 1 + horizon])
        if len(ahead):
            out.append((ahead[0] + 1) / fps)
    return np.asarray(out)


def bench_render(world: SyntheticWorld, index: int, frames: int) -> tuple[float, float, float]:
    """(setup s, steady frames/s, frames/s including setup) for the left camera."""
    sim = world.simulate(index)
    start = time.perf_counter()
    it = world.render(sim, "left")
    next(it)
    setup = time.perf_counter() - start
    t0 = time.perf_counter()
    count = 1
    for _ in it:
        count += 1
        if count >= frames:
            break
    steady = (count - 1) / (time.perf_counter() - t0)
    return setup, steady, count / (time.perf_counter() - start)


def contact_sheet(world: SyntheticWorld, path: str, rows: int = 6) -> None:
    tiles, index = [], 0
    while len(tiles) < rows and index < 60:
        sim = world.simulate(index)
        index += 1
        starts = np.flatnonzero(np.diff(np.r_[0, sim.near_collision]) == 1)
        if not len(starts) and len(tiles) < rows - 1:
            continue
        e = int(starts[0]) if len(starts) else sim.num_frames // 2
        picks = [max(e - 60, 0), max(e - 30, 0), max(e - 10, 0), e]
        left = list(world.render(sim, "left"))
        row = [left[k].copy() for k in picks] + [list(world.render(sim, "right"))[e]]
        for img, k in zip(row, picks + [e]):
            for box in sim.boxes[k]:
                if np.isfinite(box).all():
                    x1, y1, x2, y2 = box.astype(int)
                    cv2.rectangle(img, (x1, y1), (x2 - 1, y2 - 1), (255, 255, 0), 1)
        tiles.append(np.concatenate(row, 1))
    sheet = np.concatenate(tiles, 0)
    scale = max(1, 224 // world.image_size)
    sheet = cv2.resize(sheet, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    cv2.imwrite(path, sheet[..., ::-1])
    print(f"contact sheet: {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 112])
    parser.add_argument("--frames", type=int, default=150, help="frames timed per recording")
    parser.add_argument("--recordings", type=int, default=4, help="recordings timed per size")
    parser.add_argument("--num-recordings", type=int, default=24)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--window", type=int, default=6, help="frames per window")
    parser.add_argument("--sheet", default=None, help="save a contact sheet PNG here")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    print(f"rendering, one process (cv2 threads 1, {os.cpu_count()} cpus on this machine), mean")
    print(f"over recordings 0-{args.recordings - 1} of each world version, left camera")
    print(
        f"{'size':>6} {'version':>7} {'setup s':>8} {'fps':>8} {'fps incl. setup':>16} {'v3/v2':>6}"
    )
    for size in args.sizes:
        steady_of = {}
        for version, world in _versions(size):
            runs = [bench_render(world, i, args.frames) for i in range(args.recordings)]
            setup, steady, overall = (float(np.mean(v)) for v in zip(*runs))
            steady_of[version] = steady
            ratio = f"{steady / steady_of[2]:.2f}" if version == 3 else ""
            print(
                f"{size:>6} {version:>7} {setup:>8.3f} {steady:>8.0f} {overall:>16.0f} {ratio:>6}"
            )

    for version, world in _versions(64, args.num_recordings, args.duration):
        t0 = time.perf_counter()
        sims = [world.simulate(i) for i in range(world.num_recordings)]
        sim_s = (time.perf_counter() - t0) / max(1, len(sims))
        print(
            f"\nversion {version}: simulate (ground truth, silhouettes) {sim_s:.3f} s per recording"
        )
        _targets(world, sims, args.window)
    if args.sheet:
        contact_sheet(SyntheticWorld(), args.sheet)


def _versions(size: int, num_recordings: int = 24, duration_s: float = 30.0):
    common = dict(image_size=size, num_recordings=num_recordings, duration_s=duration_s)
    yield 2, SyntheticWorld(version=2, max_people=5, **common)  # the world of ttc-synth@1
    yield 3, SyntheticWorld(**common)


def _targets(world: SyntheticWorld, sims, window: int) -> None:
    labels = [s.near_collision for s in sims]
    ttc = np.concatenate([ttc_targets(lab, world.fps, world.horizon_s, window) for lab in labels])
    frames = sum(len(lab) for lab in labels)
    windows = sum(max(0, len(lab) - window + 1) for lab in labels)
    positives = sum(int(lab.sum()) for lab in labels)
    with_event = sum(bool(lab.any()) for lab in labels)
    print(
        f"TTC targets ({world.num_recordings} recordings x "
        f"{world.duration_s:g} s, windows of {window} frames):"
    )
    edges = np.arange(0, world.horizon_s + 1)
    counts, _ = np.histogram(ttc, bins=edges)  # numpy's last bin is closed, as in DESIGN
    for lo, count in zip(edges[:-1], counts):
        print(
            f"  [{lo:.0f}, {lo + 1:.0f}{']' if lo + 1 == edges[-1] else ')'}  {count:6d}  "
            f"{'#' * int(60 * count / max(1, counts.max()))}"
        )
    print(
        f"  windows with a target: {len(ttc)} of {windows} "
        f"(mean TTC {ttc.mean() if len(ttc) else float('nan'):.2f} s)"
    )
    print(
        f"  positive frames: {positives} of {frames} ({100 * positives / frames:.1f}%), "
        f"recordings with a near collision: {with_event} of {len(sims)}"
    )


if __name__ == "__main__":
    main()
