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
import time

import numpy as np

from ttczoo.baselines import METHODS, forecasts
from ttczoo.cli.baseline import benchmark_entries, entry_forecasts
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.report.bootstrap import bootstrap_errors, format_bootstrap
from ttczoo.world import Benchmark


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--benchmark", default="ttc-synth")
    parser.add_argument("--draws", type=int, default=2000)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--num-workers", type=int, default=2)
    args = parser.parse_args()
    start = time.perf_counter()
    data = ClipDataModule(
        Benchmark(args.benchmark),
        num_frames=6,
        batch_size=args.batch_size,
        num_workers=args.num_workers,
    )
    data.prepare_data()
    windows = data.windows("test")
    errors = {}
    for method in METHODS:
        predicted, target = forecasts(data, method)
        errors[method] = np.abs(predicted - target)
    for name in benchmark_entries(data):
        errors[name] = np.abs(entry_forecasts(name, data, "test").numpy() - windows.ttc_s)
    keys = list(zip(windows.recording.tolist(), windows.end_frame.tolist()))
    print(f"{data.source.describe()} ({time.perf_counter() - start:.0f} s to score)")
    errors = {n: dict(zip(keys, errors[n].tolist())) for n in sorted(errors)}
    print("\n" + format_bootstrap(bootstrap_errors(errors, args.draws)))


if __name__ == "__main__":
    main()
