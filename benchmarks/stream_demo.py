"""A streaming demo on a synthetic walk: render one recording as a video, stream a zoo model over
it, and keep the overlay, a few stills and the TTC-over-time plot.

    python benchmarks/stream_demo.py [--out runs/stream_demo] [--model zoo:NAME] [--size 320]

The recording is drawn from the synthetic world (version 3, the world of ``ttc-synth@2``) at
``--size`` px and 10 fps, with its true near-collision labels; it is written as an mp4 and
streamed exactly as a user's video would be (``python -m ttczoo stream walk.mp4 --out ...``).
The true TTC of every frame is written beside the forecasts (``truth.csv``), and the stills are
picked where the true TTC is about 4, 2 and 0.5 s and where nobody is coming.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import cv2
import numpy as np

from ttczoo.cli import main as ttczoo_main
from ttczoo.data.windows import ttc_targets
from ttczoo.world import SyntheticWorld


def pick_recording(world: SyntheticWorld, first: int, tries: int = 40) -> int:
    """The first recording from ``first`` with near collisions that start after 6 s."""
    for index in range(first, first + tries):
        labels = world.simulate(index).near_collision
        starts = np.flatnonzero(np.diff(labels.astype(int)) == 1) + 1
        if len(starts) and starts[0] > 60 and labels.mean() < 0.3:
            return index
    raise SystemExit(f"no recording with a late near collision among {tries} from {first}")


def write_video(world: SyntheticWorld, index: int, path: Path) -> np.ndarray:
    """Render recording ``index`` into ``path`` (kept from an earlier run); its labels."""
    sim = world.simulate(index)
    if path.is_file():
        return sim.near_collision
    size = world.image_size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), world.fps, (size, size))
    for frame in world.render(sim, "left"):
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    return sim.near_collision


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/stream_demo"))
    parser.add_argument("--model", default="zoo:resnet8_concat6_hazard.synth2")
    parser.add_argument("--size", type=int, default=320)
    parser.add_argument("--seed", type=int, default=7, help="world seed (not ttc-synth's)")
    parser.add_argument("--index", type=int, default=0, help="first recording to consider")
    parser.add_argument("--duration-s", type=float, default=30.0)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    world = SyntheticWorld(
        seed=args.seed,
        num_recordings=args.index + 40,
        duration_s=args.duration_s,
        image_size=args.size,
        stereo=False,
    )
    index = pick_recording(world, args.index)
    video = args.out / "walk.mp4"
    labels = write_video(world, index, video)
    truth = ttc_targets(labels, horizon_s=6.0, fps=world.fps)
    with open(args.out / "truth.csv", "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["frame", "time_s", "ttc_s_true"])
        out.writerows(
            [k, f"{k / world.fps:.1f}", "" if np.isnan(t) else f"{t:.1f}"]
            for k, t in enumerate(truth)
        )
    overlay = args.out / "overlay.mp4"
    ttczoo_main(
        [
            "stream",
            str(video),
            "--model",
            args.model,
            "--csv",
            str(args.out / "ttc.csv"),
            "--out",
            str(overlay),
            "--plot",
            str(args.out / "ttc.png"),
            "--quiet",
        ]
    )
    # Stills where the true TTC is about 4, 2 and 0.5 s, and one where nobody is coming.
    wanted = {"ttc4": 4.0, "ttc2": 2.0, "ttc05": 0.5}
    picks = {}
    for name, ttc in wanted.items():
        near = np.flatnonzero(np.abs(np.nan_to_num(truth, nan=99) - ttc) < 0.05)
        if len(near):
            picks[name] = int(near[0])
    clear = np.flatnonzero(np.isnan(truth[: len(truth) - 60]))
    if len(clear):
        picks["clear"] = int(clear[len(clear) // 2])
    capture = cv2.VideoCapture(str(overlay))
    k = 0
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        for name, at in picks.items():
            if at == k:
                cv2.imwrite(str(args.out / f"still_{name}.png"), frame)
        k += 1
    capture.release()
    print(
        f"recording {index} of world seed {args.seed}: {k} frames; wrote {args.out}/ "
        f"(walk.mp4, overlay.mp4, ttc.csv, truth.csv, ttc.png, stills {sorted(picks)})"
    )


if __name__ == "__main__":
    main()
