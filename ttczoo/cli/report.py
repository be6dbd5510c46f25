"""``python -m ttczoo report``: the paper's Tables I-III from run and sweep folders.

    python -m ttczoo report runs/sweeps/frames baselines/ --out runs/report
    python -m ttczoo report "ResNet-8=runs/sweeps/frames" "VGG-16=runs/sweeps/vgg" --out runs/report
    python -m ttczoo report runs/report/runs.json --out docs/paper     # re-render, no bootstrap

An input is a run folder (``test_metrics.json`` + ``test_predictions.csv`` written by ``test`` or
``fit --test_after_fit true``), a sweep folder (``sweep.json``: its finished runs; unfinished ones
are noted and left out), a ``runs.json`` a report wrote (or a folder holding one that is neither a
run nor a sweep folder), or any other folder (every run and sweep below it, e.g. ``baseline
--out``'s). ``LABEL=PATH`` labels the runs under PATH (default: a run's method without its frames;
a sweep's folder name and the grid keys other than the frames).

Runs with the same label and frames are one row, mean ± std over their seeds; a label at two or
more frame counts is a Table I series. A label's runs must share the architecture (but for the
frames), and a row's runs be seeds of one model (distinct seeds, not null, not one checkpoint):
otherwise label them apart. Every run must share the data (its data_id where every run has one,
else its description), split, horizon and bucket edges. --out may not be an input, nor lie in a
run or sweep folder given as input.

Written into --out: ``table_i`` (when there is a series), ``table_ii``, ``table_iii`` as ``.md``
and ``.csv``, ``table_i.png``, ``table_iii.png``, ``bootstrap.md``/``.csv`` (the MAE difference
of each pair of rows on the windows both have, resampling test recordings: not the spread
between seeds) and ``runs.json`` (the runs used, from which the same tables render again).
"""

from __future__ import annotations

import argparse

__all__ = ["main"]


def _draws(text: str) -> int:
    try:
        draws = int(text)
    except ValueError:
        draws = -1
    if draws < 0:
        raise argparse.ArgumentTypeError(f"expected a count >= 0, got {text!r}")
    return draws


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m ttczoo report",
        description=__doc__.split("\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        usage="%(prog)s [LABEL=]RUN_OR_SWEEP [...] [--out DIR] [--bootstrap N]",
    )
    p.add_argument(
        "inputs",
        nargs="+",
        metavar="[LABEL=]RUN_OR_SWEEP",
        help="run folders, sweep folders, folders of runs, or a runs.json",
    )
    p.add_argument(
        "--out",
        default="runs/report",
        metavar="DIR",
        help="the report folder (default runs/report)",
    )
    p.add_argument(
        "--bootstrap",
        type=_draws,
        default=2000,
        metavar="N",
        help="bootstrap draws over test recordings (default 2000; 0: none)",
    )
    p.add_argument("--seed", type=int, default=0, help="the bootstrap's seed (default 0)")
    p.add_argument(
        "--allow_mixed_data",
        type=str.lower,
        choices=("true", "false"),
        default="false",
        help="true: go on when runs differ in data or split (no bootstrap across them)",
    )
    return p


def main(argv: list[str] | None = None) -> None:
    from ttczoo.report import write_report
    from ttczoo.report.runs import check_out_dir

    parser = _parser()
    args = parser.parse_args(argv)
    try:
        check_out_dir(args.inputs, args.out)
    except ValueError as e:
        parser.error(str(e))
    try:
        report = write_report(
            args.inputs,
            args.out,
            draws=args.bootstrap,
            seed=args.seed,
            allow_mixed_data=args.allow_mixed_data == "true",
        )
    except FileNotFoundError as e:
        parser.error(str(e))
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    print("\n".join(report.tables.values()))
    for note in report.notes:
        print(f"note: {note}")
    print(
        f"wrote {len(report.files)} files into {args.out}: "
        + " ".join(p.name for p in report.files)
    )
