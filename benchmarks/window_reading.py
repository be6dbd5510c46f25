"""Windows per second read from ttczoo recordings (and ``.h5`` windows), 0 and 2 workers.

    python benchmarks/window_reading.py [--image-size 112] [--num-frames 6] [--seconds 10]
                                        [--h5 FILE | --h5-from-world] [--h5-windows 2000]

Generates (or reuses) a synthetic world in the cache, then iterates the training loader
(stereo, flips, shuffled: the access pattern of training) for a fixed time per setting and
prints windows/s and the ratio between the settings. ``--h5 FILE`` also measures the training
loader of a window file in the paper's layout (e.g. the published ``6ImageTrain.h5``);
``--h5-from-world`` first writes such a file from the world's training windows (same frames,
size and frame count; one HDF5 chunk per window, uncompressed) into a temporary folder.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.sources import H5Windows
from ttczoo.world.synthetic import SyntheticWorld


def windows_per_second(data: ClipDataModule, seconds: float) -> float:
    loader = data.train_dataloader()
    count, start = 0, None
    while True:
        for batch in loader:
            if start is None:  # exclude worker start-up from the rate
                start = time.perf_counter()
                continue
            count += len(batch["ttc_s"])
            if time.perf_counter() - start >= seconds:
                return count / (time.perf_counter() - start)


def write_h5_from(data: ClipDataModule, path: Path, max_windows: int) -> Path:
    """The training windows of `data` (left camera) as an .h5 file in the paper's layout."""
    import h5py

    windows = data.windows("train")
    picked = np.linspace(0, len(windows) - 1, min(max_windows, len(windows))).astype(int)
    recordings = data.source.recordings()
    first = recordings[0]
    shape = (len(picked), windows.num_frames, first.height, first.width, 3)
    with h5py.File(path, "w") as f:
        rgb = f.create_dataset("rgb", shape=shape, dtype=np.uint8, chunks=(1, *shape[1:]))
        for k, w in enumerate(picked):
            recording = recordings[windows.recording[w]]
            rgb[k] = recording.frames("left", windows.frame_numbers(w))
        labels = windows.ttc_s[picked]
        f.create_dataset("labels", data=labels.astype(np.float64))
        f.create_dataset("Mean", data=float(labels.mean()))
        f.create_dataset("Variance", data=float(labels.var()))
    return path


def h5_rates(path: Path, args: argparse.Namespace) -> dict[int, float]:
    rates = {}
    for workers in (0, 2):
        data = ClipDataModule(
            H5Windows(files={"train": str(path)}, val_fraction=0.0),
            num_frames=args.num_frames,
            image_size=args.image_size,
            batch_size=args.batch_size,
            num_workers=workers,
        )
        rates[workers] = windows_per_second(data, args.seconds)
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--image-size", type=int, default=112)
    parser.add_argument("--num-frames", type=int, default=6)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--recordings", type=int, default=12)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--h5", type=Path, help="also measure this .h5 window file")
    parser.add_argument(
        "--h5-from-world", action="store_true", help="write an .h5 from the world and measure it"
    )
    parser.add_argument("--h5-windows", type=int, default=2000, help="windows in that .h5")
    args = parser.parse_args()
    world = SyntheticWorld(seed=123, num_recordings=args.recordings, image_size=args.image_size)
    world.generate()
    rates = {}
    for workers in (0, 2):
        data = ClipDataModule(
            world,
            num_frames=args.num_frames,
            image_size=args.image_size,
            batch_size=args.batch_size,
            num_workers=workers,
        )
        data.setup("fit")
        rates[workers] = windows_per_second(data, args.seconds)
    h5_rate, h5_note = None, ""
    if args.h5 is not None:
        h5_rate, h5_note = h5_rates(args.h5, args), str(args.h5)
    elif args.h5_from_world:
        with tempfile.TemporaryDirectory() as tmp:
            path = write_h5_from(data, Path(tmp) / "world.h5", args.h5_windows)
            size = path.stat().st_size / 2**20
            h5_rate = h5_rates(path, args)
            source = H5Windows(files={"train": str(path)}, val_fraction=0.0)
            count = len(ClipDataModule(source, num_frames=args.num_frames).windows("train"))
            h5_note = f"{count} windows from the world, {size:.0f} MiB"
    print(
        f"windows/s of the training loader ({args.num_frames} frames, {args.image_size} px, "
        f"batch {args.batch_size}, flips; recordings: stereo, {args.recordings} recordings)"
    )
    print(f"{'workers':>8} {'recordings':>11}" + (f" {'.h5':>8}" if h5_rate else ""))
    for workers, rate in rates.items():
        line = f"{workers:>8} {rate:>11.0f}"
        print(line + (f" {h5_rate[workers]:>8.0f}" if h5_rate else ""))
    print(f"ratio 2 workers / 0 workers: recordings {rates[2] / rates[0]:.2f}", end="")
    print(f", .h5 {h5_rate[2] / h5_rate[0]:.2f} (.h5: {h5_note})" if h5_rate else "")


if __name__ == "__main__":
    main()
