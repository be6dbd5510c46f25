"""The paired bootstrap over test recordings (ttczoo/report/bootstrap.py)."""

from __future__ import annotations

import numpy as np
import pytest

from ttczoo.report.bootstrap import bootstrap_errors, format_bootstrap


def _errors(seed: int, recordings: int = 8) -> dict[tuple[str, int], float]:
    rng = np.random.default_rng(seed)
    return {
        (f"rec{r}", e): float(abs(rng.normal(1.0, 0.7)))
        for r in range(recordings)
        for e in range(5 + 3 * r)  # recordings of different lengths: weights matter
    }


def test_a_constant_shift_is_the_difference_with_no_spread():
    a = _errors(0)
    b = {k: v + 0.1 for k, v in a.items()}
    result = bootstrap_errors({"a": a, "b": b}, draws=500)
    (d,) = result.differences
    assert (d.a, d.b) == ("a", "b")
    assert d.diff_s == pytest.approx(-0.1, abs=1e-12)
    assert d.se_s == pytest.approx(0.0, abs=1e-12)
    assert (d.lo_s, d.hi_s) == (pytest.approx(-0.1, abs=1e-12), pytest.approx(-0.1, abs=1e-12))
    assert result.mae_s["b"] - result.mae_s["a"] == pytest.approx(0.1)
    assert result.se_s["a"] > 0.01  # the MAE itself does vary over recordings


def test_matches_resampling_the_windows_of_the_drawn_recordings():
    """The weighted sums equal scoring the windows of each draw's recordings, repeated."""
    a, b = _errors(1), _errors(2)
    draws = 300
    result = bootstrap_errors({"a": a, "b": b}, draws=draws, seed=7)
    keys = sorted(a)
    recs = sorted({k[0] for k in keys})
    # The draws: how often each recording is picked (the same generator calls as the module).
    rng = np.random.default_rng(7)
    picks = rng.multinomial(len(recs), np.full(len(recs), 1 / len(recs)), size=draws)
    diffs, maes_a = [], []
    for draw in picks:
        chosen = [k for i, r in enumerate(recs) for _ in range(draw[i]) for k in keys if k[0] == r]
        ea = np.array([a[k] for k in chosen])
        eb = np.array([b[k] for k in chosen])
        maes_a.append(ea.mean())
        diffs.append(ea.mean() - eb.mean())
    (d,) = result.differences
    assert d.diff_s == pytest.approx(np.mean([a[k] for k in keys]) - np.mean([b[k] for k in keys]))
    assert d.se_s == pytest.approx(np.std(diffs), rel=1e-9)
    assert [d.lo_s, d.hi_s] == pytest.approx(np.percentile(diffs, [2.5, 97.5]), rel=1e-9)
    assert result.se_s["a"] == pytest.approx(np.std(maes_a), rel=1e-9)
    assert (result.windows, result.recordings, result.draws) == (len(keys), len(recs), draws)


def test_only_the_shared_windows_count_and_the_seed_is_fixed():
    a, b = _errors(3), _errors(4, recordings=6)
    b.pop(("rec0", 0))
    result = bootstrap_errors({"a": a, "b": b}, draws=200)
    shared = set(a) & set(b)
    assert result.windows == len(shared) and result.recordings == 6
    assert result.mae_s["a"] == pytest.approx(np.mean([a[k] for k in shared]))
    assert bootstrap_errors({"a": a, "b": b}, draws=200) == result
    assert bootstrap_errors({"a": a, "b": b}, draws=200, seed=1) != result
    with pytest.raises(ValueError, match="no window is shared by a, c"):
        bootstrap_errors({"a": a, "c": {("other", 0): 1.0}})


def test_format_lists_each_method_then_each_pair_in_the_order_given():
    errors = {"zeta": _errors(5), "alpha": _errors(6), "mid": _errors(7)}
    lines = format_bootstrap(bootstrap_errors(errors, draws=100)).splitlines()
    assert lines[0].startswith("bootstrap over the 8 test recordings (100 draws, ")
    assert [line.split()[0] for line in lines[1:4]] == ["zeta", "alpha", "mid"]
    assert [line.split(":")[0].strip() for line in lines[4:]] == [
        "zeta - alpha",
        "zeta - mid",
        "alpha - mid",
    ]
    assert "standard error" in lines[4] and "95% interval [" in lines[4]
