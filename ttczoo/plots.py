"""Plots of test results and stream CSVs: each function takes arrays (or a CSV) and writes a PNG.

    bucket_mae.png      MAE by horizon bucket beside the constant baseline (the paper's Table III)
    ttc_over_time.png   predicted vs true TTC over time for a few test recordings (its figures)
    error_hist.png      histogram of predicted − true seconds over windows with a target
    plot_stream_csv     predicted TTC over time of a ``stream`` CSV, interval and P(event)

matplotlib is imported inside the functions (importing ttczoo stays light) and only through its
object-oriented ``Figure`` (no pyplot: no global backend or figure state, safe in any process).
Inputs with nothing to show (no targets, no finite predictions) give a PNG that says so.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ttczoo.task import FPS, HORIZON_S

__all__ = [
    "AMBER_S",
    "RED_S",
    "bucket_mae",
    "choose_recordings",
    "plot_bucket_mae",
    "plot_error_hist",
    "plot_stream_csv",
    "plot_ttc_over_time",
    "read_stream_csv",
    "write_test_plots",
]

#: The stream overlay's warning levels, seconds: amber below 3 s, red below 1 s.
AMBER_S, RED_S = 3.0, 1.0
DPI = 110
MODEL_COLOUR, BASELINE_COLOUR, TRUE_COLOUR = "tab:blue", "tab:gray", "black"


def _figure(width: float, height: float, rows: int = 1, *, sharex: bool = False):
    """A pyplot-free figure and its axes (one, or a column of ``rows``)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    axes = fig.subplots(rows, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, axes


def _save(fig, png_path: str | Path) -> Path:
    path = Path(png_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path


def _message(png_path: str | Path, title: str, message: str) -> Path:
    """A PNG that says there is nothing to plot (so a run folder always has every file)."""
    fig, (ax,) = _figure(6.4, 2.4)
    ax.set_title(title)
    ax.text(0.5, 0.5, message, ha="center", va="center", wrap=True, transform=ax.transAxes)
    ax.set_axis_off()
    return _save(fig, png_path)


def _arrays(*arrays: Sequence[float]) -> list[np.ndarray]:
    out = [np.asarray(a, dtype=np.float64).reshape(-1) for a in arrays]
    if len({len(a) for a in out}) > 1:
        raise ValueError(f"arrays of different lengths: {[len(a) for a in out]}")
    return out


def bucket_mae(
    pred_s: Sequence[float], true_s: Sequence[float], edges: Sequence[float]
) -> tuple[np.ndarray, np.ndarray]:
    """Windows and MAE per bucket of the true TTC, as :class:`ttczoo.metrics.HorizonMAE` counts.

    Args:
        pred_s, true_s: (N,) seconds; windows with a NaN target are left out.
        edges: (K+1,) increasing bucket edges; buckets ``[e0, e1), …, [e_{K-1}, e_K]``.

    Returns:
        counts (K,) and MAEs (K,), NaN for an empty bucket (or one with a NaN prediction).
    """
    pred, true = _arrays(pred_s, true_s)
    edges_a = np.asarray(edges, dtype=np.float64)
    keep = ~np.isnan(true)
    pred, true = pred[keep], true[keep]
    bucket = np.searchsorted(edges_a, true, side="right") - 1
    bucket[true == edges_a[-1]] = len(edges_a) - 2  # the last bucket is closed
    k = len(edges_a) - 1
    counts, maes = np.zeros(k, dtype=np.int64), np.full(k, np.nan)
    for b in range(k):
        inside = bucket == b
        counts[b] = int(inside.sum())
        if counts[b]:
            maes[b] = float(np.abs(pred[inside] - true[inside]).mean())
    return counts, maes


def _mae(pred: np.ndarray, true: np.ndarray) -> float:
    keep = ~np.isnan(true)
    return float(np.abs(pred[keep] - true[keep]).mean()) if keep.any() else math.nan


def _all_non_finite(n: int) -> str:
    return f"the predictions of all {n} windows with a target are NaN or infinite"


def _s(value: float) -> str:
    return "n/a" if value != value else f"{value:.2f} s"


def plot_bucket_mae(
    pred_s: Sequence[float],
    true_s: Sequence[float],
    png_path: str | Path,
    *,
    edges: Sequence[float] = (0, 1, 2, 3, 4, 5, 6),
    baseline_s: float | Sequence[float] | None = None,
    title: str | None = None,
) -> Path:
    """Bars of the model's MAE per horizon bucket beside the constant baseline's (Table III).

    Args:
        pred_s, true_s: (N,) predicted and true TTC, seconds (NaN true: no target, left out;
            so are windows with a non-finite prediction, from both bar sets, and counted).
        png_path: where to write the PNG.
        edges: bucket edges, seconds.
        baseline_s: the constant baseline's prediction (a float, e.g. the clamped training
            mean, or (N,) seconds); None: model bars only.
        title: first title line (default "MAE by horizon bucket").

    Returns:
        ``png_path`` as a Path.
    """
    pred, true = _arrays(pred_s, true_s)
    title = title or "MAE by horizon bucket"
    target = ~np.isnan(true)
    if not target.any():
        return _message(png_path, title, "no window has a near collision within the horizon")
    # Windows whose prediction is not finite are left out of both, so both score the same set.
    bad = target & ~np.isfinite(pred)
    if not (target & ~bad).any():
        return _message(png_path, title, _all_non_finite(int(bad.sum())))
    true = np.where(bad, np.nan, true)
    counts, model = bucket_mae(pred, true, edges)
    series = [(f"model (all: {_s(_mae(pred, true))})", model, MODEL_COLOUR)]
    if baseline_s is not None:
        base = np.broadcast_to(np.asarray(baseline_s, dtype=np.float64), pred.shape)
        series.append(
            (
                f"constant baseline (all: {_s(_mae(base, true))})",
                bucket_mae(base, true, edges)[1],
                BASELINE_COLOUR,
            )
        )
    k = len(counts)
    fig, (ax,) = _figure(max(6.4, 0.9 * k + 2.0), 4.2)
    x, width = np.arange(k), 0.8 / len(series)
    top = np.nanmax([np.nanmax(m) if np.isfinite(m).any() else 0.0 for _, m, _ in series])
    for i, (label, maes, colour) in enumerate(series):
        bars = ax.bar(
            x + (i - (len(series) - 1) / 2) * width,
            np.nan_to_num(maes),
            width,
            label=label,
            color=colour,
        )
        ax.bar_label(
            bars, labels=["" if m != m else f"{m:.2f}" for m in maes], fontsize=8, padding=2
        )
    for b in np.flatnonzero(counts == 0):
        ax.text(
            x[b],
            0.02 * max(top, 1e-9),
            "no\nsamples",
            ha="center",
            va="bottom",
            fontsize=8,
            color="dimgray",
        )
    lo_hi = zip(list(edges)[:-1], list(edges)[1:])
    ax.set_xticks(x, [f"{lo:g}-{hi:g}\nn={n}" for (lo, hi), n in zip(lo_hi, counts)])
    ax.set_xlabel("true TTC bucket (s)")
    ax.set_ylabel("MAE (s)")
    ax.set_ylim(0, max(top, 1e-3) * 1.12)  # room for the bar labels
    # Below the axes: inside, it would cover the tallest bars' labels.
    fig.legend(loc="outside lower center", ncols=len(series), fontsize=9, frameon=False)
    ax.grid(axis="y", alpha=0.3)
    note = f"{int(counts.sum())} windows with a target"
    if bad.any():
        note += f" ({int(bad.sum())} with a non-finite prediction left out)"
    ax.set_title(f"{title}\n{note}")
    return _save(fig, png_path)


def choose_recordings(recording: Sequence[int], true_s: Sequence[float], k: int = 4) -> list[int]:
    """The ``k`` recordings with the most windows with a target (ties: the lower number), in
    recording order; recordings without any target only when fewer have one."""
    rec = np.asarray(recording, dtype=np.int64).reshape(-1)
    (true,) = _arrays(true_s)
    ids = np.unique(rec)
    events = np.array([int((~np.isnan(true[rec == r])).sum()) for r in ids])
    windows = np.array([int((rec == r).sum()) for r in ids])
    order = np.lexsort((ids, -windows, -events))  # last key first: most events, most windows
    return sorted(int(r) for r in ids[order[:k]])


def _broken(t: np.ndarray, *ys: np.ndarray) -> list[np.ndarray]:
    """``t`` and ``ys`` with a NaN between windows further apart than the usual step, so a line
    plot shows a gap where windows are missing (event-free stretches, other splits)."""
    if len(t) < 2:
        return [t, *ys]
    steps = np.diff(t)
    gap = np.flatnonzero(steps > 1.5 * np.median(steps[steps > 0] if (steps > 0).any() else 1))
    return [np.insert(a.astype(np.float64), gap + 1, np.nan) for a in (t, *ys)]


def plot_ttc_over_time(
    time_s: Sequence[float],
    pred_s: Sequence[float],
    true_s: Sequence[float],
    recording: Sequence[int],
    png_path: str | Path,
    *,
    names: Sequence[str] | None = None,
    num_recordings: int = 4,
    horizon_s: float = HORIZON_S,
    title: str | None = None,
) -> Path:
    """Predicted and true TTC against time for a few recordings, one subplot each.

    Args:
        time_s, pred_s, true_s, recording: (N,) per window: its end time (end frame / fps),
            predicted and true TTC (NaN: no near collision in the horizon) and recording number.
        png_path: where to write the PNG.
        names: recording names by number (default ``recording N``).
        num_recordings: how many recordings (see :func:`choose_recordings`).
        horizon_s: the task's horizon: the y range and a dashed line.
        title: the figure's title.
    """
    t_all, pred, true = _arrays(time_s, pred_s, true_s)
    rec = np.asarray(recording, dtype=np.int64).reshape(-1)
    title = title or "Predicted vs true time to near-collision"
    if len(rec) == 0:
        return _message(png_path, title, "no test windows")
    chosen = choose_recordings(rec, true, num_recordings)
    fig, axes = _figure(10.0, 0.6 + 2.0 * len(chosen), len(chosen))
    for ax, r in zip(axes, chosen):
        inside = rec == r
        order = np.argsort(t_all[inside], kind="stable")
        t, p, y = (a[inside][order] for a in (t_all, pred, true))
        bt, bp, by = _broken(t, p, y)
        ax.plot(bt, bp, color=MODEL_COLOUR, lw=1.2, label="predicted")
        ax.plot(bt, by, color=TRUE_COLOUR, lw=1.6, label="true", zorder=3)  # on top: the truth
        if len(t) < 40:  # sparse windows: dots, or a lone window would not show at all
            ax.plot(t, p, ".", color=MODEL_COLOUR, ms=4)
            ax.plot(t, y, ".", color=TRUE_COLOUR, ms=4)
        ax.axhline(horizon_s, color="dimgray", ls="--", lw=0.8)
        ax.set_ylim(0, horizon_s * 1.08)
        ax.set_ylabel("TTC (s)")
        ax.grid(alpha=0.3)
        name = names[r] if names is not None and 0 <= r < len(names) else f"recording {r}"
        events = int((~np.isnan(y)).sum())
        ax.set_title(
            f"{name}: {events} windows with a target, MAE {_s(_mae(p, y))}",
            fontsize=9,
            loc="left",
        )
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"{title} (dashed: {horizon_s:g} s horizon)", fontsize=11)
    # Above the plots, not in one: TTC fills the whole y range somewhere in every recording.
    fig.legend(
        *axes[0].get_legend_handles_labels(),
        loc="outside upper right",
        ncols=2,
        fontsize=8,
        frameon=False,
    )
    return _save(fig, png_path)


def plot_error_hist(
    pred_s: Sequence[float],
    true_s: Sequence[float],
    png_path: str | Path,
    *,
    horizon_s: float = HORIZON_S,
    bin_s: float = 0.2,
    title: str | None = None,
) -> Path:
    """Histogram of predicted − true TTC over windows with a target; mean, MAE and n noted.

    Args:
        pred_s, true_s: (N,) seconds; windows with a NaN target are left out, and so are
            non-finite predictions (counted in the note).
        png_path: where to write the PNG.
        horizon_s: errors lie in [-horizon, horizon]: the x range.
        bin_s: bin width, seconds (a multiple of the 0.1 s label step: targets lie on that grid,
            so other widths alias into a comb).
        title: the figure's title.
    """
    from matplotlib.ticker import MaxNLocator

    pred, true = _arrays(pred_s, true_s)
    title = title or "Error of the predicted TTC"
    target = ~np.isnan(true)
    err = pred[target] - true[target]
    finite = np.isfinite(err)
    if not target.any():
        return _message(png_path, title, "no window has a near collision within the horizon")
    if not finite.any():
        return _message(png_path, title, _all_non_finite(len(err)))
    dropped, err = int((~finite).sum()), err[finite]
    fig, (ax,) = _figure(6.4, 4.0)
    reach = max(horizon_s, float(np.abs(err).max()))
    bins = np.arange(-math.ceil(reach / bin_s), math.ceil(reach / bin_s) + 1) * bin_s
    ax.hist(err, bins=bins, color=MODEL_COLOUR, alpha=0.85)
    ax.axvline(0.0, color="black", lw=0.8)
    ax.axvline(float(err.mean()), color="tab:red", ls="--", lw=1.2, label="mean")
    note = (
        f"n = {len(err)}\nmean {err.mean():+.2f} s\nMAE {np.abs(err).mean():.2f} s\n"
        f"median {np.median(err):+.2f} s"
    )
    if dropped:
        note += f"\n{dropped} non-finite left out"
    ax.text(
        0.02,
        0.97,
        note,
        transform=ax.transAxes,
        va="top",
        ha="left",
        fontsize=9,
        bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.85},
    )
    ax.set_xlim(bins[0], bins[-1])
    ax.set_xlabel("predicted − true TTC (s)   (< 0: predicted sooner)")
    ax.set_ylabel("windows")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # counts: no 0.5 windows
    ax.legend(loc="upper right", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    ax.set_title(title)
    return _save(fig, png_path)


def read_stream_csv(csv_path: str | Path) -> dict[str, np.ndarray]:
    """A ``stream`` CSV's columns as float arrays (empty cells and absent columns: NaN)."""
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    columns = ("frame", "time_s", "ttc_s", "ttc_lo", "ttc_hi", "p_event", "latency_ms")

    def value(text: str | None) -> float:
        return float(text) if text not in (None, "") else math.nan

    return {c: np.array([value(r.get(c)) for r in rows], dtype=np.float64) for c in columns}


def plot_stream_csv(
    csv_path: str | Path,
    png_path: str | Path,
    *,
    title: str | None = None,
    horizon_s: float = HORIZON_S,
) -> Path:
    """Predicted TTC against time of a ``stream`` CSV (columns ``frame, time_s, ttc_s, ttc_lo,
    ttc_hi, p_event, latency_ms``; the interval and P(event) may be empty): the interval as a
    band and P(event) on a right axis where present, amber (3 s) and red (1 s) guide lines.

    Args:
        csv_path: the CSV ``stream`` wrote.
        png_path: where to write the PNG.
        title: the figure's title (default: the CSV's file name).
        horizon_s: the y range.
    """
    cols = read_stream_csv(csv_path)
    title = title or Path(csv_path).name
    t, ttc = cols["time_s"], cols["ttc_s"]
    if not np.isfinite(t).any():  # no time column: frames at the task's rate
        t = cols["frame"] / FPS
    if not np.isfinite(ttc).any():
        return _message(png_path, title, "no forecast in this stream")
    fig, (ax,) = _figure(10.0, 3.8)
    lo, hi = cols["ttc_lo"], cols["ttc_hi"]
    band = np.isfinite(lo) & np.isfinite(hi)
    if band.any():
        ax.fill_between(
            t, lo, hi, where=band, color=MODEL_COLOUR, alpha=0.2, lw=0, label="interval"
        )
    ax.plot(t, ttc, color=MODEL_COLOUR, lw=1.3, label="predicted TTC")
    ax.axhline(AMBER_S, color="orange", ls="--", lw=1.0, label=f"amber {AMBER_S:g} s")
    ax.axhline(RED_S, color="red", ls="--", lw=1.0, label=f"red {RED_S:g} s")
    ax.set_ylim(0, horizon_s * 1.08)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("TTC (s)")
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    p_event = cols["p_event"]
    if np.isfinite(p_event).any():
        right = ax.twinx()
        (line,) = right.plot(
            t, p_event, color="tab:purple", lw=1.0, alpha=0.8, label="P(near collision)"
        )
        right.set_ylim(0, 1.08)
        right.set_ylabel("P(near collision)", color="tab:purple")
        right.tick_params(axis="y", colors="tab:purple")
        handles, labels = handles + [line], labels + [line.get_label()]
    ax.legend(
        handles,
        labels,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.2),
        ncols=len(labels),
        fontsize=8,
        frameon=False,
    )
    ax.set_title(title)
    return _save(fig, png_path)


def write_test_plots(
    folder: str | Path,
    pred_s: Sequence[float],
    true_s: Sequence[float],
    recording: Sequence[int],
    end_frame: Sequence[int],
    *,
    fps: float = FPS,
    edges: Sequence[float] = (0, 1, 2, 3, 4, 5, 6),
    baseline_s: float | None = None,
    horizon_s: float = HORIZON_S,
    names: Sequence[str] | None = None,
    num_recordings: int = 4,
) -> list[Path]:
    """The three test plots of per-window results into ``folder``: ``bucket_mae.png``,
    ``ttc_over_time.png``, ``error_hist.png`` (arguments as the plot functions'; a window's time
    is ``end_frame / fps``)."""
    folder = Path(folder)
    time_s = np.asarray(end_frame, dtype=np.float64).reshape(-1) / fps
    return [
        plot_bucket_mae(
            pred_s, true_s, folder / "bucket_mae.png", edges=edges, baseline_s=baseline_s
        ),
        plot_ttc_over_time(
            time_s,
            pred_s,
            true_s,
            recording,
            folder / "ttc_over_time.png",
            names=names,
            num_recordings=num_recordings,
            horizon_s=horizon_s,
        ),
        plot_error_hist(pred_s, true_s, folder / "error_hist.png", horizon_s=horizon_s),
    ]
