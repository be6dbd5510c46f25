"""The report's plots: Table I as MAE against frames, Table III as bars per bucket and method.

matplotlib only through its object-oriented ``Figure`` (no pyplot state), imported when a plot
is drawn, as in :mod:`ttczoo.plots`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ttczoo.plots import BASELINE_COLOUR, DPI
from ttczoo.report.tables import (
    CONSTANT,
    Row,
    bucket_labels,
    data_sets,
    display_names,
    table_i_series,
)

__all__ = ["plot_buckets", "plot_frames"]

#: matplotlib's default colours without its grey (C7), which is the constant baseline's.
PALETTE = ("C0", "C1", "C2", "C3", "C4", "C5", "C6", "C8", "C9")


def _figure(width: float, height: float):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    return fig, fig.subplots()


def _subtitle(rows: Sequence[Row]) -> str:
    return "; ".join(data_sets([run for r in rows for run in r.runs]))


def plot_frames(rows: Sequence[Row], png_path: str | Path) -> Path:
    """Table I: each series' MAE against frames per window (error bars: std over seeds, where
    a point has several), and the constant baseline on the same windows, dashed."""
    series = table_i_series(rows)
    fig, ax = _figure(7.2, 4.4)
    frames = sorted({r.num_frames for r in rows if r.label in series})
    first = {}
    for r in rows:
        first.setdefault(r.num_frames, r.runs[0])
    ax.plot(
        frames,
        [first[n].constant["mae"] for n in frames],
        ls="--",
        marker=".",
        color=BASELINE_COLOUR,
        label="constant baseline (training mean, same windows)",
    )
    for label in series:
        points = sorted((r for r in rows if r.label == label), key=lambda r: r.num_frames)
        seeds = sorted({r.seeds for r in points})
        spread = np.array([0.0 if r.seeds < 2 else r.seed_std_s for r in points])
        how = (
            "one run a point"
            if seeds == [1]
            else f"mean ± std over {'/'.join(map(str, seeds))} seeds"
        )
        ax.errorbar(
            [r.num_frames for r in points],
            [r.metrics["mae"] for r in points],
            yerr=spread if spread.any() else None,
            marker="o",
            capsize=3,
            label=f"{label} ({how})",
        )
    ax.set_xticks(frames)
    ax.set_xlabel("frames per window")
    ax.set_ylabel("test MAE (s)")
    ax.set_ylim(0, max(1e-3, np.nanmax(ax.dataLim.y1)) * 1.1)  # room above the top points
    ax.grid(alpha=0.3)
    ax.set_title(f"Test MAE by frames per window (Table I)\n{_subtitle(rows)}", fontsize=10)
    fig.legend(loc="outside lower center", ncols=min(2, len(series) + 1), fontsize=8)
    return _save(fig, png_path)


def plot_buckets(rows: Sequence[Row], png_path: str | Path) -> Path:
    """Table III: grouped bars, the MAE of each row per bucket of the true TTC (constant grey);
    a bucket without windows has no bar but "n=0" where its bar would be."""
    labels = bucket_labels(next(r for r in rows if r.runs).runs[0])
    names = display_names(rows)
    k, n = len(labels), len(rows)
    fig, ax = _figure(max(7.2, 0.25 * k * n + 2.5), 4.6)
    x, width = np.arange(k), 0.8 / n
    colours = iter(PALETTE[i % len(PALETTE)] for i in range(n))
    for i, (name, r) in enumerate(zip(names, rows)):
        maes = np.array([r.metrics[f"mae_{b}"] for b in labels])
        at, drawn = x + (i - (n - 1) / 2) * width, np.isfinite(maes)
        colour = BASELINE_COLOUR if r.label == CONSTANT or not r.runs else next(colours)
        ax.bar(
            at[drawn],
            maes[drawn],
            width,
            label=f"{name} (all: {r.metrics['mae']:.3f} s)",
            color=colour,
        )
        for where, b in zip(at[~drawn], np.asarray(labels)[~drawn]):
            text = "n=0" if r.metrics.get(f"count_{b}", 0) == 0 else "no MAE"
            ax.text(where, 0, text, ha="center", va="bottom", rotation=90, fontsize=7, color=colour)
    counts = [int(rows[0].metrics[f"count_{b}"]) for b in labels]
    ax.set_xticks(x, [f"{b}\nn={c}" for b, c in zip(labels, counts)])
    ax.set_xlabel(f"true TTC bucket (s); n: windows of {names[0]}")
    ax.set_ylabel("test MAE (s)")
    ax.grid(axis="y", alpha=0.3)
    ax.set_title(f"Test MAE by horizon bucket (Table III)\n{_subtitle(rows)}", fontsize=10)
    fig.legend(loc="outside lower center", ncols=min(3, n), fontsize=8)
    return _save(fig, png_path)


def _save(fig, png_path: str | Path) -> Path:
    path = Path(png_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path
