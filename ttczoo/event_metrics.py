"""Near-collision event metrics: detection, false alarms, concordance and interval calibration.

Each window is one of three kinds:

- an *event* window: a near collision happens at ``ttc_s`` within the horizon;
- an *event-free* window: its full horizon of labels holds no near collision
  (``observed_s >= horizon_s``);
- a *censored* window: near the end of a recording, no near collision in the
  ``observed_s < horizon_s`` seconds of labels it has; its truth beyond that is unknown.

The metrics keep every window (list states, ``dist_reduce_fx="cat"``) because AUROC, thresholds,
false-alarm episodes and the concordance index are not sums; under DDP the states are gathered
before ``compute()``. A test set of ~170k windows costs a few MB.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.functional.classification import binary_auroc, binary_average_precision
from torchmetrics.utilities import dim_zero_cat

__all__ = [
    "ConcordanceIndex",
    "EventDetection",
    "IntervalScores",
    "choose_threshold",
    "concordance_index",
    "conformal_level",
    "format_event_table",
]

_TIME_TOL = 1e-6  # seconds; times are compared on a grid of this size


def _flat(x: Tensor | np.ndarray | float, dtype: torch.dtype) -> Tensor:
    return torch.as_tensor(x).detach().reshape(-1).to(dtype)


def _cat(state: list[Tensor] | Tensor, dtype: torch.dtype) -> Tensor:
    """A list (or, after a DDP sync, already gathered) state as one CPU tensor."""
    if isinstance(state, list) and not state:
        return torch.zeros(0, dtype=dtype)
    return dim_zero_cat(state).detach().cpu().to(dtype)


def choose_threshold(p_event: Tensor, positive: Tensor, target_recall: float = 0.95) -> float:
    """The largest threshold at which the recall of positives is at least ``target_recall``.

    Args:
        p_event: scores, shape (N,); a window is flagged when ``p_event >= threshold``.
        positive: bool, shape (N,); which windows are positives (only they matter here).
        target_recall: the recall to reach, in (0, 1].

    With P positives, k is the smallest count with ``k / P >= target_recall`` and the threshold is
    the k-th largest positive score: ``p >= threshold`` then flags at least k positives (ties at
    the threshold only add more), and any larger threshold flags fewer than k. Deterministic.
    Returns NaN when there are no positives.
    """
    if not 0.0 < target_recall <= 1.0:
        raise ValueError(f"target_recall must be in (0, 1], got {target_recall}")
    p, pos = _flat(p_event, torch.float64), _flat(positive, torch.bool)
    if p.shape != pos.shape:
        raise ValueError(f"{p.numel()} scores for {pos.numel()} labels")
    scores = torch.sort(p[pos], descending=True).values
    n_pos = scores.numel()
    if n_pos == 0:
        return float("nan")
    k = max(1, math.ceil(target_recall * n_pos - 1e-9))
    while k < n_pos and k / n_pos < target_recall:  # guard against the rounding above
        k += 1
    return float(scores[k - 1])


class EventDetection(Metric):
    """Detection of a near collision within the horizon from P(event), and its false alarm rate.

    A robot must catch most near collisions, so the operating threshold is set for a recall of
    ``target_recall`` and the price of that is reported as false alarms per minute of event-free
    video (a false alarm is an *episode*, not a window: one run of alarmed event-free windows
    is one alarm to the robot).

    Args:
        horizon_s: the forecast horizon; windows with no event and ``observed_s >= horizon_s``
            are event-free (negatives), those with less are censored and left out.
        fps: frames per second of ``end_frame``, to turn windows into minutes.
        target_recall: recall of positives the threshold is chosen for, in (0, 1].
        threshold: a fixed threshold (e.g. chosen on validation); None chooses it on this data.

    ``update(p_event, ttc_s, observed_s, recording, end_frame)`` takes per window (all (B,)):
    P(event within the horizon), the true TTC (NaN when there is no event), the seconds of labels
    after the window, the recording id and the window's end frame. A finite ``ttc_s`` within the
    horizon makes a positive; a finite ``ttc_s`` beyond it counts as no event. Windows are
    identified by ``(recording, end_frame)``; repeats (e.g. DistributedSampler padding) count once.

    ``compute()`` returns floats: ``auroc``, ``average_precision`` (NaN when a class is missing),
    ``positives``, ``negatives``, ``censored``, ``threshold``, and at that threshold (rule
    ``p_event >= threshold``) ``recall``, ``precision``, ``false_alarms`` (episodes),
    ``false_alarms_per_min`` (episodes per minute of event-free video: negative windows × window
    step / fps), ``false_alarm_window_fraction`` (share of negative windows flagged),
    ``window_step`` (frames; the most common gap between consecutive end frames within
    recordings, 1 if none) and ``target_recall`` (NaN when the threshold was given).
    """

    full_state_update = False
    higher_is_better = None
    is_differentiable = False

    def __init__(
        self,
        *,
        horizon_s: float = 6.0,
        fps: float = 10.0,
        target_recall: float = 0.95,
        threshold: float | None = None,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        if horizon_s <= 0 or fps <= 0:
            raise ValueError(f"horizon_s and fps must be positive, got {horizon_s}, {fps}")
        if not 0.0 < target_recall <= 1.0:
            raise ValueError(f"target_recall must be in (0, 1], got {target_recall}")
        self.horizon_s = float(horizon_s)
        self.fps = float(fps)
        self.target_recall = float(target_recall)
        self.threshold = None if threshold is None else float(threshold)
        for name in ("p_event", "ttc_s", "observed_s", "recording", "end_frame"):
            self.add_state(name, default=[], dist_reduce_fx="cat")

    def update(
        self,
        p_event: Tensor,
        ttc_s: Tensor,
        observed_s: Tensor,
        recording: Tensor,
        end_frame: Tensor,
    ) -> None:
        """Add a batch of windows (all shape (B,); see the class docstring)."""
        p = _flat(p_event, torch.float64)
        cols = (
            _flat(ttc_s, torch.float64),
            _flat(observed_s, torch.float64),
            _flat(recording, torch.int64),
            _flat(end_frame, torch.int64),
        )
        if any(c.shape != p.shape for c in cols):
            raise ValueError(
                f"expected {p.numel()} values per input, got {[c.numel() for c in cols]}"
            )
        if not bool(torch.isfinite(p).all()):
            raise ValueError("p_event holds NaN or inf")
        self.p_event.append(p)
        self.ttc_s.append(cols[0])
        self.observed_s.append(cols[1])
        self.recording.append(cols[2])
        self.end_frame.append(cols[3])

    def _windows(self) -> tuple[np.ndarray, ...]:
        """Unique windows sorted by (recording, end_frame): p, positive, negative, rec, frame."""
        p = _cat(self.p_event, torch.float64).numpy()
        ttc = _cat(self.ttc_s, torch.float64).numpy()
        obs = _cat(self.observed_s, torch.float64).numpy()
        rec = _cat(self.recording, torch.int64).numpy()
        frame = _cat(self.end_frame, torch.int64).numpy()
        if p.size:
            _, first = np.unique(np.stack([rec, frame], axis=1), axis=0, return_index=True)
            p, ttc, obs, rec, frame = (a[first] for a in (p, ttc, obs, rec, frame))
        positive = np.isfinite(ttc) & (ttc <= self.horizon_s + _TIME_TOL)
        negative = ~positive & (obs >= self.horizon_s - _TIME_TOL)
        return p, positive, negative, rec, frame

    @staticmethod
    def _window_step(rec: np.ndarray, frame: np.ndarray) -> int:
        same = rec[1:] == rec[:-1]
        gaps = (frame[1:] - frame[:-1])[same]
        gaps = gaps[gaps > 0]
        if gaps.size == 0:
            return 1
        values, counts = np.unique(gaps, return_counts=True)
        return int(values[np.argmax(counts)])  # the smallest of equally common gaps

    @staticmethod
    def _episodes(alarm: np.ndarray, rec: np.ndarray, frame: np.ndarray, step: int) -> int:
        """Maximal runs of flagged windows adjacent (same recording, ≤ one step apart)."""
        if alarm.size == 0:
            return 0
        adjacent = (rec[1:] == rec[:-1]) & (frame[1:] - frame[:-1] <= step)
        continues = np.zeros_like(alarm)
        continues[1:] = alarm[1:] & alarm[:-1] & adjacent
        return int((alarm & ~continues).sum())

    def compute(self) -> dict[str, float]:
        p, positive, negative, rec, frame = self._windows()
        n_pos, n_neg = int(positive.sum()), int(negative.sum())
        nan = float("nan")
        out = {
            "auroc": nan,
            "average_precision": nan,
            "positives": float(n_pos),
            "negatives": float(n_neg),
            "censored": float(p.size - n_pos - n_neg),
        }
        scored = positive | negative
        if n_pos and n_neg:
            preds = torch.from_numpy(p[scored])
            target = torch.from_numpy(positive[scored]).long()
            out["auroc"] = float(binary_auroc(preds, target))
            out["average_precision"] = float(binary_average_precision(preds, target))
        if self.threshold is None:
            thr = choose_threshold(
                torch.from_numpy(p), torch.from_numpy(positive), self.target_recall
            )
            out["target_recall"] = self.target_recall
        else:
            thr = self.threshold
            out["target_recall"] = nan
        out["threshold"] = thr
        step = self._window_step(rec, frame)
        out["window_step"] = float(step)
        for key in ("recall", "precision", "false_alarms", "false_alarms_per_min"):
            out[key] = nan
        out["false_alarm_window_fraction"] = nan
        if math.isnan(thr):  # no positives to choose a threshold on
            return out
        flagged = p >= thr
        tp, fp = int((flagged & positive).sum()), int((flagged & negative).sum())
        out["recall"] = tp / n_pos if n_pos else nan
        out["precision"] = tp / (tp + fp) if tp + fp else nan
        if n_neg:
            episodes = self._episodes(flagged & negative, rec, frame, step)
            minutes = n_neg * step / self.fps / 60.0
            out["false_alarms"] = float(episodes)
            out["false_alarms_per_min"] = episodes / minutes
            out["false_alarm_window_fraction"] = fp / n_neg
        return out


def concordance_index(risk_time: Tensor, time_s: Tensor, event: Tensor) -> float:
    """Harrell's C of a time-like risk (smaller = sooner) against right-censored times.

    Args:
        risk_time: predicted time-like risk, shape (N,).
        time_s: event time for events, censoring time otherwise, shape (N,).
        event: bool, shape (N,); whether ``time_s`` is an event.

    A pair (i, j) is comparable when ``event_i`` and ``time_i < time_j``, or ``time_i == time_j``
    with ``event_i`` and not ``event_j`` (the censored one outlived the event); two events at the
    same time are not comparable (the convention of lifelines' ``concordance_index``). It is
    concordant when ``risk_i < risk_j``; ties in risk count 1/2. Times are compared on a 1e-6 s
    grid, risks exactly. Non-finite entries are dropped. NaN when no pair is comparable.
    O(n log² n), vectorised.
    """
    risk = _flat(risk_time, torch.float64).cpu().numpy()
    time = _flat(time_s, torch.float64).cpu().numpy()
    ev = _flat(event, torch.bool).cpu().numpy()
    if not risk.shape == time.shape == ev.shape:
        raise ValueError(f"sizes differ: {risk.size} risks, {time.size} times, {ev.size} events")
    keep = np.isfinite(risk) & np.isfinite(time)
    risk, time, ev = risk[keep], time[keep], ev[keep]
    if not ev.any():
        return float("nan")
    t = np.round(time / _TIME_TOL).astype(np.int64)
    _, rr = np.unique(risk, return_inverse=True)  # dense risk ranks: ties stay ties
    rr = rr.astype(np.int64).reshape(-1)
    n_r = int(rr.max()) + 2  # key base: block * n_r + rank never collides

    ev_t, ev_r = t[ev], rr[ev]
    greater = np.zeros(ev_t.size, dtype=np.float64)
    equal = np.zeros(ev_t.size, dtype=np.float64)

    def count(keys: np.ndarray, q_block: np.ndarray, q_rank: np.ndarray, mask: np.ndarray) -> None:
        """Add to greater/equal of masked queries the items of their block above/at their rank."""
        keys = np.sort(keys)
        base, key = q_block[mask] * n_r, q_block[mask] * n_r + q_rank[mask]
        at_or_below = np.searchsorted(keys, key, side="right")
        below = np.searchsorted(keys, key, side="left")
        end = np.searchsorted(keys, base + n_r - 1, side="right")
        greater[mask] += end - at_or_below
        equal[mask] += at_or_below - below

    # j later than i: with windows sorted by time descending, those are a prefix [0, q_i) that
    # splits into at most log2(n) aligned blocks, one per set bit of q_i; per bit level, count by
    # sorting (block, rank) keys once and searching every query in it.
    order = np.argsort(-t, kind="stable")
    t_desc, r_desc = t[order], rr[order]
    q = np.searchsorted(-t_desc, -ev_t, side="left")  # number of windows with t_j > t_i
    pos = np.arange(t.size, dtype=np.int64)
    for level in range(max(1, int(t.size).bit_length())):
        has = ((q >> level) & 1).astype(bool)
        if has.any():
            count((pos >> level) * n_r + r_desc, (q >> level) - 1, ev_r, has)
    # j censored at the same time as i
    _, t_dense = np.unique(t, return_inverse=True)
    t_dense = t_dense.astype(np.int64).reshape(-1)
    cens = ~ev
    count(t_dense[cens] * n_r + rr[cens], t_dense[ev], ev_r, np.ones(ev_t.size, dtype=bool))

    n_cens_same = np.bincount(t_dense[cens], minlength=int(t_dense.max()) + 1)[t_dense[ev]]
    comparable = float(q.sum() + n_cens_same.sum())
    if comparable == 0:
        return float("nan")
    return float((greater.sum() + 0.5 * equal.sum()) / comparable)


class ConcordanceIndex(Metric):
    """Harrell's concordance index of a time-like risk against right-censored event times.

    ``update(risk_time, time_s, event)`` takes per window (all (B,)): a time-like risk (smaller =
    sooner, e.g. the predicted TTC or E[min(T, horizon)]), the time (``ttc_s`` for events, else
    ``observed_s``: event-free windows are censored at the horizon, censored ones earlier) and
    whether it is an event. ``compute()`` is a float, NaN when no pair is comparable; see
    :func:`concordance_index` for the pair convention (lifelines' semantics).
    """

    full_state_update = False
    higher_is_better = True
    is_differentiable = False

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        for name in ("risk_time", "time_s", "event"):
            self.add_state(name, default=[], dist_reduce_fx="cat")

    def update(self, risk_time: Tensor, time_s: Tensor, event: Tensor) -> None:
        """Add a batch of windows (all shape (B,))."""
        risk, time = _flat(risk_time, torch.float64), _flat(time_s, torch.float64)
        ev = _flat(event, torch.bool)
        if not risk.shape == time.shape == ev.shape:
            raise ValueError(f"sizes differ: {risk.numel()}, {time.numel()}, {ev.numel()}")
        self.risk_time.append(risk)
        self.time_s.append(time)
        self.event.append(ev)

    def compute(self) -> float:
        return concordance_index(
            _cat(self.risk_time, torch.float64),
            _cat(self.time_s, torch.float64),
            _cat(self.event, torch.bool),
        )


def conformal_level(scores: Tensor, level: float = 0.9) -> float:
    """The split-conformal nominal level that gives intervals a coverage of at least ``level``.

    Args:
        scores: per calibration window, the smallest central interval level in [0, 1] that
            covers its target, shape (N,).
        level: the wanted coverage, in (0, 1).

    Returns the ⌈(N+1)·level⌉-th smallest score, or 1.0 when that rank exceeds N.
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    s = _flat(scores, torch.float64).cpu()
    if s.numel() == 0:
        raise ValueError("no scores to calibrate on")
    if bool(torch.isnan(s).any()):
        raise ValueError("scores hold NaN")
    n = s.numel()
    rank = math.ceil((n + 1) * level - 1e-9)
    if rank > n:
        return 1.0
    return float(torch.sort(s).values[max(rank, 1) - 1])


class IntervalScores(Metric):
    """Coverage of central prediction intervals, and their split-conformal calibrated level.

    Args:
        level: the nominal central level, in (0, 1).
        calibrated_level: optionally a level calibrated elsewhere (on validation) to report the
            coverage of here.

    ``update(scores)`` takes per window the smallest central interval level that covers the
    target. ``compute()`` returns ``level``, ``count``, ``coverage`` (share of scores <= level),
    ``calibrated_level`` (:func:`conformal_level` of these scores) and, when
    ``calibrated_level`` was given, ``coverage_calibrated`` (share of scores <= it). NaN when empty.
    """

    full_state_update = False
    higher_is_better = None
    is_differentiable = False

    def __init__(self, level: float = 0.9, calibrated_level: float | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        if not 0.0 < level < 1.0:
            raise ValueError(f"level must be in (0, 1), got {level}")
        self.level = float(level)
        self.calibrated_level = None if calibrated_level is None else float(calibrated_level)
        self.add_state("scores", default=[], dist_reduce_fx="cat")

    def update(self, scores: Tensor) -> None:
        """Add interval scores, shape (B,)."""
        s = _flat(scores, torch.float64)
        if bool(torch.isnan(s).any()):
            raise ValueError("scores hold NaN")
        self.scores.append(s)

    def compute(self) -> dict[str, float]:
        s = _cat(self.scores, torch.float64)
        n = s.numel()
        nan = float("nan")
        out = {
            "level": self.level,
            "count": float(n),
            "coverage": float((s <= self.level).double().mean()) if n else nan,
            "calibrated_level": conformal_level(s, self.level) if n else nan,
        }
        if self.calibrated_level is not None:
            out["coverage_calibrated"] = (
                float((s <= self.calibrated_level).double().mean()) if n else nan
            )
        return out


def _fmt(value: float, spec: str) -> str:
    return "n/a" if value is None or math.isnan(value) else format(value, spec)


def format_event_table(
    results: dict[str, float], *, horizon_s: float = 6.0, threshold_note: str | None = None
) -> str:
    """A few plain-text lines on event detection, concordance and intervals for the test summary.

    Args:
        results: any of :class:`EventDetection`'s keys (``auroc``, ``average_precision``,
            ``positives``, ``negatives``, ``threshold``, ``recall``, ``precision``,
            ``false_alarms_per_min``, ``target_recall``), ``c_index``, and
            :class:`IntervalScores`' keys prefixed ``interval_`` (``interval_level``,
            ``interval_coverage``, ``interval_calibrated_level``,
            ``interval_coverage_calibrated``). Lines whose keys are missing are not printed.
        horizon_s: the horizon named in the first line.
        threshold_note: how the threshold was chosen, e.g. "chosen on validation for 95%
            recall"; by default derived from ``target_recall`` when it is finite.
    """
    r = results
    lines = []
    if "auroc" in r:
        line = f"near-collision detection (P(event within {horizon_s:g} s)): AUROC "
        line += _fmt(r["auroc"], ".3f")
        if "average_precision" in r:
            line += f", AP {_fmt(r['average_precision'], '.3f')}"
        if "positives" in r and "negatives" in r:
            line += f" on {int(r['positives'])} event / {int(r['negatives'])} event-free windows"
        lines.append(line)
    if "threshold" in r:
        note = threshold_note
        target = r.get("target_recall", float("nan"))
        if note is None and target is not None and not math.isnan(target):
            note = f"chosen for {target:.0%} recall"
        line = f"at threshold {_fmt(r['threshold'], '.2f')}"
        if note:
            line += f" ({note})"
        parts = []
        if "recall" in r:
            parts.append(f"recall {_fmt(r['recall'], '.1%')}")
        if "precision" in r:
            parts.append(f"precision {_fmt(r['precision'], '.1%')}")
        if "false_alarms_per_min" in r:
            parts.append(
                f"{_fmt(r['false_alarms_per_min'], '.2f')} false alarms per minute"
                " of event-free video"
            )
        if parts:
            line += ": " + ", ".join(parts)
        lines.append(line)
    if "c_index" in r:
        lines.append(f"concordance index {_fmt(r['c_index'], '.3f')}")
    if "interval_coverage" in r or "interval_coverage_calibrated" in r:
        level = r.get("interval_level")
        name = f"central {level:.0%} intervals" if level is not None else "central intervals"
        parts = []
        if "interval_coverage" in r:
            parts.append(f"coverage {_fmt(r['interval_coverage'], '.1%')} before calibration")
        if "interval_coverage_calibrated" in r:
            after = f"coverage {_fmt(r['interval_coverage_calibrated'], '.1%')} after"
            if "interval_calibrated_level" in r:
                after += f" (calibrated level {_fmt(r['interval_calibrated_level'], '.3f')})"
            parts.append(after)
        lines.append(f"{name}: " + ", ".join(parts))
    elif "interval_calibrated_level" in r:
        lines.append(f"calibrated interval level {_fmt(r['interval_calibrated_level'], '.3f')}")
    return "\n".join(lines)
