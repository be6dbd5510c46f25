"""Reproduce the metrics of zoo entries: test each shipped TTCNet entry on its benchmark.

    python benchmarks/zoo_reproduce.py [NAME ...] [--batch-size 64] [--num-workers 2]

For every entry (default: all ``ttcnet`` entries with metrics on a named benchmark) this runs
what a user runs, ``python -m ttczoo test --config zoo:NAME --data.source Benchmark
--data.source.name BENCH``, in this
process, and prints the manifest's MAE beside the reproduced one (they must agree within
0.001 s), with the per-bucket MAE and, for heads with a variance, the interval coverage.
The benchmark's world is generated into the cache on first use.

It then predicts every test window and bootstraps over test recordings (``--bootstrap`` draws):
the standard error of each entry's MAE and, for each pair of entries, of their MAE difference on
the same windows, which says how large a difference the benchmark resolves.
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
from pathlib import Path

import ttczoo.zoo
from ttczoo.cli.train import run_training
from ttczoo.report.bootstrap import bootstrap_errors, format_bootstrap
from ttczoo.world.benchmark import BENCHMARKS, Benchmark


def _entries(names: list[str]) -> list:
    out = []
    for name in names or ttczoo.zoo.list():
        m = ttczoo.zoo.info(name)
        bench = (m.metrics or {}).get("benchmark", "")
        if m.kind == "ttcnet" and bench in BENCHMARKS and not m.needs_import:
            out.append(m)
        elif names:
            raise SystemExit(f"{name}: not a shipped ttcnet entry with metrics on a benchmark")
    return out


def _zoo_args(m, args) -> list[str]:
    """What a user types to evaluate entry ``m`` on its benchmark (quiet), rendered at the
    entry's input size."""
    rendering = Benchmark(m.metrics["benchmark"]).at_size(int(m.input["image_size"][0]))
    size = (
        []
        if rendering.render_size is None
        else ["--data.source.render_size", str(rendering.render_size)]
    )
    return [
        "--config",
        f"zoo:{m.name}",
        "--data.source",
        "Benchmark",
        "--data.source.name",
        m.metrics["benchmark"],
        "--data.batch_size",
        str(args.batch_size),
        "--data.num_workers",
        str(args.num_workers),
        "--trainer.logger",
        "false",
        "--trainer.enable_progress_bar",
        "false",
        *size,
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--num-workers", type=int, default=2)
    parser.add_argument("--bootstrap", type=int, default=2000)
    args = parser.parse_args()
    rows, errors = [], {}
    for m in _entries(args.names):
        start = time.perf_counter()
        cli = run_training(["test", *_zoo_args(m, args)])
        got = cli.model.test_results
        rows.append((m, got, time.perf_counter() - start))
        errors[m.name] = _window_errors(m, args)
    print(
        f"\n{'entry':<34} {'windows':>7} {'manifest MAE':>12} {'reproduced':>10} {'diff':>8} "
        f"{'cov90':>6} {'time s':>6}"
    )
    worst = 0.0
    for m, got, seconds in rows:
        mae = got["model"]["mae"]
        diff = abs(mae - m.metrics["mae_s"])
        worst = max(worst, diff)
        cov = f"{got['coverage']:.3f}" if "coverage" in got else "-"
        print(
            f"{m.name:<34} {int(got['model']['count']):>7} {m.metrics['mae_s']:>12.4f} "
            f"{mae:>10.4f} {diff:>8.5f} {cov:>6} {seconds:>6.0f}"
        )
    if rows:
        print(f"largest difference {worst:.5f} s ({'within' if worst <= 1e-3 else 'OVER'} 0.001 s)")
        # Entries are compared window by window on their own benchmark only.
        for bench in sorted({m.metrics["benchmark"] for m, _, _ in rows}):
            group = {m.name: errors[m.name] for m, _, _ in rows if m.metrics["benchmark"] == bench}
            result = bootstrap_errors(dict(sorted(group.items())), args.bootstrap)
            print(f"\n{bench}:\n{format_bootstrap(result)}")
        if worst > 1e-3:
            raise SystemExit(1)


def _window_errors(m, args) -> dict[tuple[str, int], float]:
    """|prediction - target| per (recording, end frame) of the test windows with a target."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "pred.csv"
        run_training(["predict", *_zoo_args(m, args), "--prediction_writer.output", str(out)])
        rows = list(csv.DictReader(out.open()))
    return {
        (r["recording"], int(r["end_frame"])): abs(float(r["ttc_s_pred"]) - float(r["ttc_s"]))
        for r in rows
        if r["ttc_s"] != ""
    }


if __name__ == "__main__":
    main()
