"""Paired bootstrap over test recordings: how well a test set resolves a difference of two MAEs.

Windows of one recording are correlated (they overlap and share the scene), so the recording is
the unit that is resampled: a draw picks as many recordings as there are, with replacement, and
scores every method on the windows of the recordings drawn, the same draw for every method.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["Bootstrap", "Difference", "bootstrap_errors", "format_bootstrap"]

#: A window: (recording, end frame); only its recording (the first item) matters here.
WindowKey = tuple[Hashable, ...]


@dataclass(frozen=True)
class Difference:
    """``a`` − ``b`` of two methods' MAE on the same windows, with its bootstrap spread (s)."""

    a: str
    b: str
    diff_s: float
    se_s: float
    lo_s: float
    hi_s: float


@dataclass(frozen=True)
class Bootstrap:
    """Each method's MAE on the windows all of them have, its standard error, and every pair's
    difference (pairs in the order given: first - second)."""

    names: tuple[str, ...]
    windows: int
    recordings: int
    draws: int
    mae_s: dict[str, float]
    se_s: dict[str, float]
    differences: tuple[Difference, ...]


def bootstrap_errors(
    errors: Mapping[str, Mapping[WindowKey, float]], draws: int = 2000, seed: int = 0
) -> Bootstrap:
    """Bootstrap the MAEs of ``errors`` on the windows every method has, resampling recordings.

    Args:
        errors: method -> {(recording, end frame, ...): absolute error, s}; the order of the
            methods is the order of the result's names and pairs.
        draws: bootstrap draws.
        seed: the generator's seed (fixed: the same inputs give the same intervals).
    """
    names = tuple(errors)
    if len(names) < 1 or draws < 1:
        raise ValueError(f"bootstrap needs a method and a draw, got {len(names)} and {draws}")
    keys = sorted(set.intersection(*(set(e) for e in errors.values())))
    if not keys:
        raise ValueError(f"no window is shared by {', '.join(names)}")
    recs = sorted({k[0] for k in keys})
    index = {r: i for i, r in enumerate(recs)}
    rec_of = np.array([index[k[0]] for k in keys])
    err = {n: np.array([errors[n][k] for k in keys], dtype=np.float64) for n in names}
    # Per recording: sum of errors and count, so a resample of recordings is a weighted sum.
    sums = {n: np.bincount(rec_of, err[n], len(recs)) for n in names}
    counts = np.bincount(rec_of, minlength=len(recs))
    rng = np.random.default_rng(seed)
    weights = rng.multinomial(len(recs), np.full(len(recs), 1 / len(recs)), size=draws)
    mae = {n: (weights @ sums[n]) / (weights @ counts) for n in names}
    differences = []
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            diff = mae[a] - mae[b]
            lo, hi = np.percentile(diff, [2.5, 97.5])
            differences.append(
                Difference(
                    a=a,
                    b=b,
                    diff_s=float(err[a].mean() - err[b].mean()),
                    se_s=float(diff.std()),
                    lo_s=float(lo),
                    hi_s=float(hi),
                )
            )
    return Bootstrap(
        names=names,
        windows=len(keys),
        recordings=len(recs),
        draws=draws,
        mae_s={n: float(err[n].mean()) for n in names},
        se_s={n: float(mae[n].std()) for n in names},
        differences=tuple(differences),
    )


def format_bootstrap(result: Bootstrap, width: int = 34) -> str:
    """The result as lines of text: each MAE with its standard error, then each difference."""
    lines = [
        f"bootstrap over the {result.recordings} test recordings ({result.draws} draws, "
        f"{result.windows} windows):"
    ]
    for n in result.names:
        lines.append(
            f"  {n:<{width}} MAE {result.mae_s[n]:.4f} s, standard error {result.se_s[n]:.4f} s"
        )
    for d in result.differences:
        lines.append(
            f"  {d.a} - {d.b}: {d.diff_s:+.4f} s, standard error {d.se_s:.4f} s, "
            f"95% interval [{d.lo_s:+.4f}, {d.hi_s:+.4f}]"
        )
    return "\n".join(lines)
