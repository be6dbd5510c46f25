"""The paper's Tables I-III (and the bootstrap's) from runs, as Markdown and CSV.

Runs with the same label and frames are one :class:`Row`: the mean of their metrics over seeds
(:func:`check_groups` refuses runs that are not seeds of one model).
Markdown cells round to 3 decimals; CSV cells keep 6. Nothing here reads a file or depends on
where the runs came from, so a ``runs.json`` renders byte for byte as the run folders did.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ttczoo.report.bootstrap import Bootstrap
from ttczoo.report.runs import Run, data_field

__all__ = [
    "CONSTANT",
    "CONSTANT_ROW",
    "Row",
    "Table",
    "bootstrap_table",
    "bucket_labels",
    "build_tables",
    "check_groups",
    "constant_row",
    "data_sets",
    "display_names",
    "group_rows",
    "table_i_series",
]

#: The label of a constant-baseline run (``baseline --out``'s folder name, its "method").
CONSTANT = "constant"
#: The row made of the runs' own constant block when no constant run is given.
CONSTANT_ROW = "constant (training mean)"
DASH = "–"


@dataclass(frozen=True)
class Row:
    """The runs of one (label, frames): ``metrics`` is the mean of their "model" blocks,
    ``seed_std_s`` the std (n − 1) of their MAE (NaN for one run), ``constant_mae_s`` the
    constant baseline's MAE on the row's own windows."""

    label: str
    num_frames: int
    seeds: int
    metrics: dict[str, float]
    seed_std_s: float
    constant_mae_s: float
    runs: tuple[Run, ...] = ()

    @property
    def windows(self) -> int:
        return int(self.metrics["count"])

    @property
    def ratio(self) -> float:
        c = self.constant_mae_s
        return self.metrics["mae"] / c if c > 0 else math.nan


@dataclass(frozen=True)
class Table:
    """A caption, a Markdown header with its alignment (``l``/``r``) and cells, and the CSV."""

    name: str
    caption: str
    header: tuple[str, ...]
    align: str
    cells: tuple[tuple[str, ...], ...]
    csv_header: tuple[str, ...]
    csv_rows: tuple[tuple[str, ...], ...]

    def markdown(self) -> str:
        """A caption line, a blank line and a GitHub pipe table (newline-terminated)."""
        rule = tuple(":---" if a == "l" else "---:" for a in self.align)
        lines = [self.caption, ""]
        for cells in (self.header, rule, *self.cells):
            lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        return "\n".join(lines) + "\n"

    def csv(self) -> str:
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(self.csv_header)
        writer.writerows(self.csv_rows)
        return out.getvalue()


def _mean(values: Sequence[float]) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def _architecture_difference(a: dict | None, b: dict | None) -> str | None:
    """Where two runs' architectures differ other than in their frames, or None."""
    if a is None or b is None:
        return None if a is b else "one has none (a baseline)"
    keys = sorted({*a, *b} - {"num_frames"})
    key = next((k for k in keys if a.get(k, ...) != b.get(k, ...)), None)
    return None if key is None else f"{key}: {a.get(key)!r} vs {b.get(key)!r}"


def check_groups(runs: Sequence[Run]) -> None:
    """Raise ValueError naming two runs that a label would wrongly put together.

    Runs of one label (a row, or a Table I series) must have one architecture but for the
    frames; the runs of one row (label and frames) are seeds of one model: distinct, non-null
    seeds and not the same checkpoint.
    """
    first: dict[str, Run] = {}
    rows: dict[tuple[str, int], list[Run]] = {}
    hint = "give them labels (LABEL=PATH)"
    for run in runs:
        other = first.setdefault(run.label, run)
        differ = _architecture_difference(other.architecture, run.architecture)
        if differ:
            raise ValueError(
                f"runs {other.source} and {run.source} are both {run.label!r} but their "
                f"architectures differ ({differ}): {hint}"
            )
        for other in rows.setdefault((run.label, run.num_frames), []):
            where = f"runs {other.source} and {run.source}"
            if run.checkpoint is not None and run.checkpoint == other.checkpoint:
                raise ValueError(
                    f"{where} both test {run.checkpoint}: one model tested twice is not two "
                    f"seeds; {hint}"
                )
            if run.seed is None or other.seed is None or run.seed == other.seed:
                raise ValueError(
                    f"{where} are both {run.label!r}, {run.num_frames} frames, with seeds "
                    f"{other.seed} and {run.seed}: not two seeds of one model; {hint}"
                )
        rows[(run.label, run.num_frames)].append(run)


def group_rows(runs: Sequence[Run]) -> list[Row]:
    """One row per (label, frames), in the order the runs first give them (:func:`check_groups`
    first)."""
    check_groups(runs)
    groups: dict[tuple[str, int], list[Run]] = {}
    for run in runs:
        groups.setdefault((run.label, run.num_frames), []).append(run)
    rows = []
    for (label, num_frames), members in groups.items():
        maes = [r.model["mae"] for r in members]
        rows.append(
            Row(
                label=label,
                num_frames=num_frames,
                seeds=len(members),
                metrics={k: _mean([r.model[k] for r in members]) for k in members[0].model},
                seed_std_s=float(np.std(maes, ddof=1)) if len(members) > 1 else math.nan,
                constant_mae_s=_mean([r.constant["mae"] for r in members]),
                runs=tuple(members),
            )
        )
    return rows


def _constant_of(run: Run) -> Row:
    return Row(
        label=CONSTANT_ROW,
        num_frames=run.num_frames,
        seeds=1,
        metrics=dict(run.constant),
        seed_std_s=math.nan,
        constant_mae_s=run.constant["mae"],
    )


def constant_row(rows: Sequence[Row]) -> Row | None:
    """The first run's constant block as a row, or None when a run labelled constant is given."""
    if any(r.label == CONSTANT for r in rows):
        return None
    return _constant_of(rows[0].runs[0])


def display_names(rows: Sequence[Row]) -> list[str]:
    """Each row's label, with its frames where the label has several rows."""
    counts: dict[str, int] = {}
    for r in rows:
        counts[r.label] = counts.get(r.label, 0) + 1
    return [
        r.label if counts[r.label] == 1 else f"{r.label} ({_frames(r.num_frames)})" for r in rows
    ]


def table_i_series(rows: Sequence[Row]) -> list[str]:
    """Labels with rows at two or more frame counts (the constant's own column aside)."""
    frames: dict[str, set[int]] = {}
    for r in rows:
        if r.label != CONSTANT:
            frames.setdefault(r.label, set()).add(r.num_frames)
    return [label for label, f in frames.items() if len(f) >= 2]


def bucket_labels(run: Run) -> list[str]:
    """The bucket labels of a run's metrics ("0-1", ...), in the order its file gives them."""
    return [k[len("mae_") :] for k in run.model if k.startswith("mae_")]


def _f3(x: float) -> str:
    return DASH if x != x else f"{x:.3f}"


def _num(x: float) -> str:
    return "" if x != x else f"{x:.6f}"


def _pm(row: Row) -> str:
    """MAE ± the std of the error over windows, or mean ± std over seeds (noted)."""
    if row.seeds > 1:
        return f"{_f3(row.metrics['mae'])} ± {_f3(row.seed_std_s)} ({row.seeds} seeds)"
    return f"{_f3(row.metrics['mae'])} ± {_f3(row.metrics['std'])}"


def data_sets(runs: Sequence[Run]) -> list[str]:
    """'test split of DATA' for each distinct data of ``runs`` (:func:`data_field`; the first
    run's ``data`` describes it), in order."""
    field = data_field(runs)
    sets: dict[tuple[str, str], str] = {}
    for run in runs:
        sets.setdefault((run.split, getattr(run, field)), f"{run.split} split of {run.data}")
    return list(sets.values())


def _data(rows: Sequence[Row]) -> str:
    """The caption's data: 'test split of DATA, N windows' (a range where the frames differ)."""
    sets = data_sets([run for r in rows for run in r.runs])
    windows = sorted({r.windows for r in rows})
    counted = (
        f"{windows[0]} windows" if len(windows) == 1 else f"{windows[0]}-{windows[-1]} windows"
    )
    return f"{'; '.join(sets)}, {counted}"


def _seeds_note(rows: Sequence[Row]) -> str:
    seeds = sorted({r.seeds for r in rows if r.seeds > 1})
    if not seeds:
        return ""
    n = f"{seeds[0]} seeds" if len(seeds) == 1 else "the seeds noted"
    return f"; with several seeds, the mean ± sample std of the runs' MAE over {n}"


GROUP_CSV = (
    "method",
    "num_frames",
    "seeds",
    "windows",
    "mae_s",
    "mae_std_over_seeds_s",
    "error_std_s",
    "constant_mae_s",
    "ratio_to_constant",
)


def _group_csv(row: Row) -> tuple[str, ...]:
    m = row.metrics
    return (
        row.label,
        str(row.num_frames),
        str(row.seeds),
        str(row.windows),
        _num(m["mae"]),
        _num(row.seed_std_s),
        _num(m["std"]),
        _num(row.constant_mae_s),
        _num(row.ratio),
    )


def _table_i(rows: Sequence[Row]) -> Table | None:
    series = table_i_series(rows)
    if not series:
        return None
    by_key = {(r.label, r.num_frames): r for r in rows}
    frames = sorted({r.num_frames for r in rows if r.label in series})
    # The constant at each frame count: the first run with that many frames (same windows).
    first = {}
    for r in rows:
        first.setdefault(r.num_frames, r.runs[0])
    cells, csv_rows = [], []
    for n in frames:
        constant = _constant_of(first[n])
        row_cells = [str(n), str(constant.windows), _pm(constant)]
        csv_rows.append(_group_csv(constant))
        for label in series:
            row = by_key.get((label, n))
            row_cells.append(_pm(row) if row else DASH)
            if row:
                csv_rows.append(_group_csv(row))
        cells.append(tuple(row_cells))
    series_rows = [r for r in rows if r.label in series]
    caption = (
        f"**Table I.** Test MAE (s) by frames per window, {_data(series_rows)}. "
        f"MAE ± std of the absolute error over windows{_seeds_note(series_rows)}; "
        "constant: the training-mean TTC on the windows of the first run with that many frames."
    )
    return Table(
        name="table_i",
        caption=caption,
        header=("frames", "windows", "constant", *series),
        align="rrr" + "r" * len(series),
        cells=tuple(cells),
        csv_header=GROUP_CSV,
        csv_rows=tuple(csv_rows),
    )


def _with_constant(rows: Sequence[Row]) -> tuple[list[Row], str]:
    """The rows and the constant row (when no constant run is given), and the caption's rule."""
    extra = constant_row(rows)
    if extra is None:
        return list(rows), "constant: the run labelled constant"
    rule = f"{CONSTANT_ROW}: on the windows of {rows[0].label} ({_frames(extra.num_frames)})"
    return [*rows, extra], rule


def _table_ii(rows: Sequence[Row]) -> Table:
    shown, rule = _with_constant(rows)
    cells = [
        (name, str(r.num_frames), str(r.windows), _pm(r), _f3(r.ratio))
        for name, r in zip(display_names(shown), shown)
    ]
    caption = (
        f"**Table II.** Test MAE (s) of every method, {_data(rows)}. "
        f"MAE ± std of the absolute error over windows{_seeds_note(rows)}; "
        "/ constant: the MAE over the constant baseline's (training-mean TTC) on the row's own "
        f"windows; {rule}."
    )
    return Table(
        name="table_ii",
        caption=caption,
        header=("method", "frames", "windows", "MAE ± std (s)", "/ constant"),
        align="lrrrr",
        cells=tuple(cells),
        csv_header=GROUP_CSV,
        csv_rows=tuple(_group_csv(r) for r in shown),
    )


def _table_iii(rows: Sequence[Row]) -> Table:
    shown, rule = _with_constant(rows)
    labels = bucket_labels(rows[0].runs[0])
    keys = ["", *(f"_{b}" for b in labels)]  # "mae" + "" is the whole split's

    def cell(r: Row, key: str) -> str:
        return f"{_f3(r.metrics['mae' + key])} ({int(r.metrics['count' + key])})"

    cells = [
        (name, str(r.num_frames), *(cell(r, k) for k in keys))
        for name, r in zip(display_names(shown), shown)
    ]
    csv_rows = [
        (
            r.label,
            str(r.num_frames),
            str(r.seeds),
            *(
                v
                for k in keys
                for v in (_num(r.metrics["mae" + k]), str(int(r.metrics["count" + k])))
            ),
        )
        for r in shown
    ]
    seeds = " (mean over seeds)" if any(r.seeds > 1 for r in rows) else ""
    caption = (
        f"**Table III.** Test MAE (s){seeds} by bucket of the true TTC, windows in parentheses, "
        f"{_data(rows)}; {rule}."
    )
    return Table(
        name="table_iii",
        caption=caption,
        header=("method", "frames", "all", *(f"{b} s" for b in labels)),
        align="lr" + "r" * len(keys),
        cells=tuple(cells),
        csv_header=(
            "method",
            "num_frames",
            "seeds",
            *(c for k in keys for c in (f"mae{k}_s", f"count{k}")),
        ),
        csv_rows=tuple(csv_rows),
    )


def build_tables(runs: Sequence[Run]) -> list[Table]:
    """Tables I (only where a label has runs at two or more frame counts), II and III."""
    rows = group_rows(runs)
    first = _table_i(rows)
    return [t for t in (first, _table_ii(rows), _table_iii(rows)) if t is not None]


def bootstrap_table(results: Sequence[Bootstrap], *, split: str, seed: int) -> Table:
    """Each pair's MAE difference with its bootstrap SE and 95% interval (pairs of 2 names)."""
    cells, csv_rows = [], []
    for res in results:
        for d in res.differences:
            mae_a, mae_b = res.mae_s[d.a], res.mae_s[d.b]
            cells.append(
                (
                    d.a,
                    d.b,
                    str(res.windows),
                    str(res.recordings),
                    _f3(mae_a),
                    _f3(mae_b),
                    f"{d.diff_s:+.3f}",
                    _f3(d.se_s),
                    f"[{d.lo_s:+.3f}, {d.hi_s:+.3f}]",
                )
            )
            csv_rows.append(
                (
                    d.a,
                    d.b,
                    str(res.windows),
                    str(res.recordings),
                    *(_num(x) for x in (mae_a, mae_b, d.diff_s, d.se_s, d.lo_s, d.hi_s)),
                )
            )
    draws = results[0].draws if results else 0
    caption = (
        f"**Paired bootstrap.** MAE difference A − B (s) on the windows both have (same "
        f"recording and end frame), {draws} draws of the {split} recordings with replacement "
        f"(seed {seed}); several seeds enter as their mean absolute error per window. It "
        "resamples test recordings only: the spread between seeds is not in these intervals "
        "(see the ± over seeds in Tables I and II). "
        "SE: the difference's standard deviation over draws; 95% interval: its 2.5th-97.5th "
        "percentiles."
    )
    return Table(
        name="bootstrap",
        caption=caption,
        header=(
            "A",
            "B",
            "windows",
            "recordings",
            "MAE A",
            "MAE B",
            "A − B",
            "SE",
            "95% interval",
        ),
        align="llrrrrrrr",
        cells=tuple(cells),
        csv_header=(
            "a",
            "b",
            "windows",
            "recordings",
            "mae_a_s",
            "mae_b_s",
            "diff_s",
            "se_s",
            "lo_s",
            "hi_s",
        ),
        csv_rows=tuple(csv_rows),
    )


def _frames(num_frames: int) -> str:
    return f"{num_frames} frame" if num_frames == 1 else f"{num_frames} frames"
