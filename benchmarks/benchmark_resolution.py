"""How small a difference a benchmark resolves: the standard error of two methods' MAE difference.

    python benchmarks/benchmark_resolution.py [--benchmark ttc-synth@2] [--draws 2000]

Scores every tracking baseline and every zoo entry reporting on the benchmark on the same test
windows (left camera), then bootstraps over test recordings (windows of one recording are
correlated, so recordings are the unit that is resampled): the standard error of each method's
MAE and of each pair's MAE difference. The benchmark was sized so that the difference of two
methods has a standard error of about 0.01 s.
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np
import torch
from torch.utils.data import DataLoader

import ttczoo.zoo
from ttczoo.baselines import METHODS, forecasts
from ttczoo.cli.baseline import benchmark_entries
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.dataset import ClipDataset
from ttczoo.world import Benchmark


def entry_forecasts(name: str, data: ClipDataModule, batch_size: int) -> np.ndarray:
    """The zoo entry's TTC for every test window, in the window index's order."""
    net = ttczoo.zoo.load(name, progress=False)
    dataset = ClipDataset(data.source.frames(), data.windows("test"), cameras=("left",))
    loader = DataLoader(dataset, batch_size=batch_size, num_workers=data.num_workers)
    out = []
    with torch.inference_mode():
        for batch in loader:
            out.append(net.seconds(net(batch["clip"])).clamp(0.0, data.horizon_s))
    return torch.cat(out).numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--benchmark", default="ttc-synth")
    parser.add_argument("--draws", type=int, default=2000)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--num-workers", type=int, default=2)
    args = parser.parse_args()
    start = time.perf_counter()
    data = ClipDataModule(Benchmark(args.benchmark), num_frames=6, num_workers=args.num_workers)
    data.prepare_data()
    windows = data.windows("test")
    errors = {}
    for method in METHODS:
        predicted, target = forecasts(data, method)
        errors[method] = np.abs(predicted - target)
    for name in benchmark_entries(data):
        errors[name] = np.abs(entry_forecasts(name, data, args.batch_size) - windows.ttc_s)
    recs, rec_of = np.unique(windows.recording, return_inverse=True)
    counts = np.bincount(rec_of, minlength=len(recs))
    sums = {n: np.bincount(rec_of, e, len(recs)) for n, e in errors.items()}
    rng = np.random.default_rng(0)
    weights = rng.multinomial(len(recs), np.full(len(recs), 1 / len(recs)), size=args.draws)
    mae = {n: (weights @ s) / (weights @ counts) for n, s in sums.items()}
    print(
        f"{data.source.describe()}\n{len(windows)} test windows in {len(recs)} recordings, "
        f"{args.draws} bootstrap draws over recordings ({time.perf_counter() - start:.0f} s)"
    )
    for n, e in errors.items():
        print(f"  {n:<26} MAE {e.mean():.4f} s, standard error {mae[n].std():.4f} s")
    for a, b in itertools.combinations(errors, 2):
        diff = mae[a] - mae[b]
        lo, hi = np.percentile(diff, [2.5, 97.5])
        print(
            f"  {a} - {b}: {errors[a].mean() - errors[b].mean():+.4f} s, standard error "
            f"{diff.std():.4f} s, 95% interval [{lo:+.4f}, {hi:+.4f}]"
        )


if __name__ == "__main__":
    main()
