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
run or sweep folder read (given, or found below an input); each run is read once (an input given
twice, or a run under two inputs, is an error). Every input file, a run's predictions too, is
read and checked before anything is written.

Written into --out: ``table_i`` (when there is a series), ``table_ii``, ``table_iii`` as ``.md``
and ``.csv``, ``table_i.png``, ``table_iii.png``, ``bootstrap.md``/``.csv`` (the MAE difference
of each pair of rows on the windows both have, resampling test recordings: not the spread
between seeds) and ``runs.json`` (the runs used, from which the same tables render again).
"""

from __future__ import annotations

import argparse

from ttczoo.cli.arguments import CommandParser, output_folder
from ttczoo.cli.errors import USAGE, UserError

__all__ = ["main"]

PROG = "python -m ttczoo report"


def _draws(text: str) -> int:
    try:
        draws = int(text)
    except ValueError:
        draws = -1
    if draws < 0:
        raise argparse.ArgumentTypeError(f"expected a count >= 0, got {text!r}")
    return draws


def _parser() -> CommandParser:
    p = CommandParser(
        prog=PROG,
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
    from ttczoo.report.runs import InputError, check_out_dir

    args = _parser().parse_args(argv)
    output_folder("--out", args.out)
    try:
        check_out_dir(args.inputs, args.out)
        report = write_report(
            args.inputs,
            args.out,
            draws=args.bootstrap,
            seed=args.seed,
            allow_mixed_data=args.allow_mixed_data == "true",
        )
    except (InputError, FileNotFoundError) as e:  # the arguments, not the files read
        raise UserError(str(e), hint=f"{PROG} --help lists the inputs", code=USAGE) from None
    except ValueError as e:  # a file that cannot be read or used: exit 1
        raise SystemExit(f"error: {e}") from None
    print("\n".join(report.tables.values()))
    for note in report.notes:
        print(f"note: {note}")
    print(
        f"wrote {len(report.files)} files into {args.out}: "
        + " ".join(p.name for p in report.files)
    )
