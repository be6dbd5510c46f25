"""A report from inputs: the tables' Markdown (:func:`render`) or every file (:func:`write_report`).

``write_report`` writes into its folder ``table_i``, ``table_ii``, ``table_iii`` (``.md``, ``.csv``,
Table I and III as ``.png``), ``bootstrap.md``/``.csv`` (when the runs have predictions) and
``runs.json``, the summary from which :func:`render` gives the same Markdown byte for byte.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ttczoo.report.bootstrap import Bootstrap, bootstrap_errors
from ttczoo.report.figures import plot_buckets, plot_frames
from ttczoo.report.runs import (
    SUMMARY_FILE,
    Run,
    check_comparable,
    check_out_dir,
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


def _window_errors(row: Row) -> dict[tuple[str, int], float]:
    """A row's absolute error per window: over several seeds, their mean on the shared windows."""
    per_run = [read_errors(run) for run in row.runs]
    keys = set.intersection(*(set(e) for e in per_run))
    return {k: sum(e[k] for e in per_run) / len(per_run) for k in keys}


def bootstrap_rows(
    rows: Sequence[Row], *, draws: int = 2000, seed: int = 0
) -> tuple[list[Bootstrap], list[str]]:
    """A paired bootstrap for every pair of rows on the same data with predictions, and notes
    on the rows and pairs left out."""
    named = list(zip(display_names(rows), rows))
    usable = [(n, r) for n, r in named if all(run.predictions is not None for run in r.runs)]
    if not usable:
        return [], ["no predictions (a runs.json holds none): no bootstrap"]
    used = {n for n, _ in usable}
    notes = [f"{n}: no predictions, no bootstrap" for n, _ in named if n not in used]
    errors = {name: _window_errors(row) for name, row in usable}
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


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def write_report(
    inputs: Iterable[str | Path] | Sequence[Run],
    out_dir: str | Path,
    *,
    draws: int = 2000,
    seed: int = 0,
    allow_mixed_data: bool = False,
) -> Report:
    """Read ``inputs`` (as :func:`render`) and write the report's files into ``out_dir``.

    Args:
        draws: bootstrap draws (0: no bootstrap).
        seed: the bootstrap's seed.
        allow_mixed_data: go on when runs differ in data or split (no bootstrap across them).
    """
    inputs = list(inputs)
    check_out_dir([i for i in inputs if not isinstance(i, Run)], out_dir)
    runs, notes = _runs(inputs, allow_mixed_data)
    rows = group_rows(runs)
    tables: list[Table] = build_tables(runs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for t in tables:
        files += [
            _write(out / f"{t.name}.md", t.markdown()),
            _write(out / f"{t.name}.csv", t.csv()),
        ]
    if any(t.name == "table_i" for t in tables):
        files.append(plot_frames(rows, out / "table_i.png"))
    extra = constant_row(rows)
    files.append(plot_buckets([*rows, *([extra] if extra else [])], out / "table_iii.png"))
    if draws > 0:
        results, bootstrap_notes = bootstrap_rows(rows, draws=draws, seed=seed)
        notes += bootstrap_notes
        if results:
            table = bootstrap_table(results, split=runs[0].split, seed=seed)
            files += [_write(out / "bootstrap.md", table.markdown())]
            files += [_write(out / "bootstrap.csv", table.csv())]
    files.append(_write(out / SUMMARY_FILE, summary_json(runs)))
    written = {p.name for p in files}
    for name in REPORT_FILES:  # a previous report's files this one did not write
        if name not in written:
            (out / name).unlink(missing_ok=True)
    return Report(
        tables={t.name: t.markdown() for t in tables},
        files=tuple(files),
        notes=tuple(notes),
    )
