"""A report from inputs: the tables' Markdown (:func:`render`) or every file (:func:`write_report`).

``write_report`` writes into its folder ``table_i``, ``table_ii``, ``table_iii`` (``.md``, ``.csv``,
Table I and III as ``.png``), ``bootstrap.md``/``.csv`` (when the runs have predictions) and
``runs.json``, the summary from which :func:`render` gives the same Markdown byte for byte.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ttczoo.files import staged_into
from ttczoo.report.bootstrap import Bootstrap, bootstrap_errors
from ttczoo.report.figures import plot_buckets, plot_frames
from ttczoo.report.runs import (
    SUMMARY_FILE,
    Run,
    check_comparable,
    check_out_dir,
    check_out_of_runs,
    data_field,
    load_runs,
    read_errors,
    summary_json,
)
from ttczoo.report.tables import (
    Row,
    Table,
    bootstrap_table,
    build_tables,
    constant_row,
    display_names,
    group_rows,
)

__all__ = ["REPORT_FILES", "Report", "bootstrap_rows", "render", "write_report"]

#: Every file a report may write; those a report does not write are removed (no stale tables).
REPORT_FILES = (
    *(f"{t}.{ext}" for t in ("table_i", "table_ii", "table_iii") for ext in ("md", "csv")),
    "table_i.png",
    "table_iii.png",
    "bootstrap.md",
    "bootstrap.csv",
    SUMMARY_FILE,
)


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` wrote: the tables' Markdown by name, the files, the notes."""

    tables: dict[str, str]
    files: tuple[Path, ...]
    notes: tuple[str, ...]


def _runs(inputs: Iterable[str | Path] | Sequence[Run], allow_mixed_data: bool):
    inputs = list(inputs)
    if inputs and all(isinstance(i, Run) for i in inputs):
        return inputs, check_comparable(inputs, allow_mixed_data=allow_mixed_data)
    return load_runs(inputs, allow_mixed_data=allow_mixed_data)


def render(
    inputs: Iterable[str | Path] | Sequence[Run], *, allow_mixed_data: bool = False
) -> dict[str, str]:
    """Tables I-III as Markdown by name (``table_i`` only where a label spans several frame
    counts) from run/sweep folders, ``LABEL=PATH``, a ``runs.json``, or :class:`Run` records."""
    runs, _ = _runs(inputs, allow_mixed_data)
    return {t.name: t.markdown() for t in build_tables(runs)}


#: A run's absolute error per window, by (recording, end frame).
Errors = dict[tuple[str, int], float]


def _window_errors(row: Row, read: Callable[[Run], Errors] = read_errors) -> Errors:
    """A row's absolute error per window: over several seeds, their mean on the shared windows."""
    per_run = [read(run) for run in row.runs]
    keys = set.intersection(*(set(e) for e in per_run))
    return {k: sum(e[k] for e in per_run) / len(per_run) for k in keys}


def bootstrap_rows(
    rows: Sequence[Row],
    *,
    draws: int = 2000,
    seed: int = 0,
    read: Callable[[Run], Errors] = read_errors,
) -> tuple[list[Bootstrap], list[str]]:
    """A paired bootstrap for every pair of rows on the same data with predictions, and notes
    on the rows and pairs left out (``read``: a run's errors per window, e.g. read before)."""
    named = list(zip(display_names(rows), rows))
    usable = [(n, r) for n, r in named if all(run.predictions is not None for run in r.runs)]
    if not usable:
        return [], ["no predictions (a runs.json holds none): no bootstrap"]
    used = {n for n, _ in usable}
    notes = [f"{n}: no predictions, no bootstrap" for n, _ in named if n not in used]
    errors = {name: _window_errors(row, read) for name, row in usable}
    field = data_field([run for r in rows for run in r.runs])
    results = []
    for i, (a, row_a) in enumerate(usable):
        for b, row_b in usable[i + 1 :]:
            data_a = {getattr(run, field) for run in row_a.runs}
            if data_a != {getattr(run, field) for run in row_b.runs}:
                notes.append(f"{a} and {b}: different data, no bootstrap")
                continue
            try:
                results.append(bootstrap_errors({a: errors[a], b: errors[b]}, draws, seed))
            except ValueError as e:  # no shared window
                notes.append(f"{a} and {b}: {e}, no bootstrap")
    if any(r.recordings < 2 for r in results):
        notes.append("a single test recording: the bootstrap has nothing to resample (SE 0)")
    return results, notes


def read_predictions(runs: Sequence[Run]) -> dict[Path, Errors]:
    """Every run's predictions file read and checked against its metrics (one window a
    prediction, as many as it counts), by file: a file that is missing, empty or short is an
    error naming it, whether or not a bootstrap reads it."""
    return {run.predictions: read_errors(run) for run in runs if run.predictions is not None}


@dataclass(frozen=True)
class _Contents:
    """What a report writes, all of it computed before the first file is written."""

    tables: list[Table]
    rows: list[Row]
    bootstrap: Table | None
    summary: str


def _compose(runs: list[Run], notes: list[str], *, draws: int, seed: int) -> _Contents:
    """Read and check every input file (the predictions too) and compute every table; the
    bootstrap's notes are appended to ``notes``."""
    errors = read_predictions(runs)
    rows = group_rows(runs)
    tables = build_tables(runs)
    bootstrap = None
    if draws > 0:
        results, bootstrap_notes = bootstrap_rows(
            rows, draws=draws, seed=seed, read=lambda run: errors[run.predictions]
        )
        notes += bootstrap_notes
        if results:
            bootstrap = bootstrap_table(results, split=runs[0].split, seed=seed)
    return _Contents(tables, rows, bootstrap, summary_json(runs))


def _write_files(contents: _Contents, folder: Path) -> list[str]:
    """Write the report's files into ``folder``; their names, in order."""
    written = []

    def write(name: str, text: str) -> None:
        (folder / name).write_text(text)
        written.append(name)

    for t in contents.tables:
        write(f"{t.name}.md", t.markdown())
        write(f"{t.name}.csv", t.csv())
    if any(t.name == "table_i" for t in contents.tables):
        written.append(plot_frames(contents.rows, folder / "table_i.png").name)
    extra = constant_row(contents.rows)
    bars = [*contents.rows, *([extra] if extra else [])]
    written.append(plot_buckets(bars, folder / "table_iii.png").name)
    if contents.bootstrap is not None:
        write("bootstrap.md", contents.bootstrap.markdown())
        write("bootstrap.csv", contents.bootstrap.csv())
    write(SUMMARY_FILE, contents.summary)
    return written


def _publish(contents: _Contents, out: Path) -> tuple[Path, ...]:
    """Write the files into a hidden folder inside ``out``, then rename each into place (so a
    failure, a plot's or a full disk's, leaves ``out`` as it was) and remove a previous
    report's files this one did not write; the paths written."""
    with staged_into(out, prefix=".report-", stale=REPORT_FILES) as staging:
        names = _write_files(contents, staging)
    return tuple(out / name for name in names)


def write_report(
    inputs: Iterable[str | Path] | Sequence[Run],
    out_dir: str | Path,
    *,
    draws: int = 2000,
    seed: int = 0,
    allow_mixed_data: bool = False,
) -> Report:
    """Read ``inputs`` (as :func:`render`) and write the report's files into ``out_dir``;
    every input is read and checked, and every table computed, before a file is written.

    Args:
        draws: bootstrap draws (0: no bootstrap).
        seed: the bootstrap's seed.
        allow_mixed_data: go on when runs differ in data or split (no bootstrap across them).

    Raises:
        InputError: ``out_dir`` is an input or lies in a run or sweep folder read.
        ValueError: an input that cannot be read or used.
    """
    inputs = list(inputs)
    check_out_dir([i for i in inputs if not isinstance(i, Run)], out_dir)
    runs, notes = _runs(inputs, allow_mixed_data)
    check_out_of_runs(runs, out_dir)
    contents = _compose(runs, notes, draws=draws, seed=seed)
    files = _publish(contents, Path(out_dir))
    return Report(
        tables={t.name: t.markdown() for t in contents.tables},
        files=files,
        notes=tuple(notes),
    )
