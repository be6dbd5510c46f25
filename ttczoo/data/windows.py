"""The window index: which frames form a clip and what time to near-collision it forecasts.

The rule (DESIGN.md §1): a window of ``num_frames`` frames ends at frame ``n``. Its target comes
from the next ``horizon_s * fps`` labels ``label[n+1] … label[n+H]``: if the first positive among
them is the T-th (1-based), ``ttc_s = T / fps``. A window with no positive in its horizon has no
target (NaN) and is left out of the regression set unless asked for.

    frames:  n-(N-1)·s … n-s, n      labels: n+1 … n+H
             └──── window ────┘              └─ first positive at n+T → ttc_s = T/fps

Every window also records how far its labels reach, ``observed_s = min(H, F-1-n) / fps`` for a
recording of ``F`` frames. A window without a positive is *event-free* ("no near collision within
the horizon") when it sees all ``H`` labels, and *censored* at ``observed_s`` when the recording
ends first: nobody came near in the labels it has, and nothing is known after them. Time-to-event
heads train on all three kinds; the paper's task uses the event windows only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ttczoo.task import FPS, HORIZON_S

__all__ = ["WindowIndex", "build_windows", "observed_seconds", "ttc_targets"]


def ttc_targets(
    labels: np.ndarray, *, horizon_s: float = HORIZON_S, fps: float = FPS
) -> np.ndarray:
    """Time to the next near collision seen from every frame.

    Args:
        labels: (F,) 0/1 near-collision label per frame.
        horizon_s: how far ahead to look, seconds.
        fps: label rate.

    Returns:
        (F,) float32: ``T / fps`` where ``label[n+T]`` is the first positive after ``n`` within
        the horizon, NaN where there is none.
    """
    labels = np.asarray(labels).astype(bool)
    horizon = int(round(horizon_s * fps))
    if horizon < 1:
        raise ValueError(f"horizon_s * fps must be at least one frame, got {horizon_s} * {fps}")
    num = len(labels)
    # next_pos[i] = index of the first positive at or after i (num when none)
    next_pos = np.full(num + 1, num, dtype=np.int64)
    for i in range(num - 1, -1, -1):
        next_pos[i] = i if labels[i] else next_pos[i + 1]
    steps = next_pos[1:] - np.arange(num)  # first positive strictly after n, in frames
    ttc = steps.astype(np.float32) / np.float32(fps)
    ttc[(next_pos[1:] >= num) | (steps > horizon)] = np.nan
    return ttc


def observed_seconds(
    num_labels: int, *, horizon_s: float = HORIZON_S, fps: float = FPS
) -> np.ndarray:
    """Seconds of future labels each frame of a recording of ``num_labels`` frames sees.

    Returns:
        (F,) float32: ``min(H, F - 1 - n) / fps`` with ``H = round(horizon_s * fps)``, so the
        last frame sees nothing (0) and a frame ``H`` or more before the end sees the horizon.
    """
    horizon = int(round(horizon_s * fps))
    remaining = np.arange(num_labels - 1, -1, -1, dtype=np.int64)
    return np.minimum(remaining, horizon).astype(np.float32) / np.float32(fps)


@dataclass(frozen=True)
class WindowIndex:
    """Windows as frame numbers only: recording number, end frame, target seconds.

    ``observed_s`` is how many seconds of labels each window's horizon covers (None: all of
    ``horizon_s``, as for the paper's window files); see the module docstring.
    """

    recording: np.ndarray  # (W,) int64, position in the recording list
    end_frame: np.ndarray  # (W,) int64
    ttc_s: np.ndarray  # (W,) float32, NaN where no target
    num_frames: int
    frame_stride: int
    observed_s: np.ndarray | None = None  # (W,) float32
    horizon_s: float = HORIZON_S

    def __post_init__(self) -> None:
        if self.observed_s is None:
            full = np.full(len(self.end_frame), self.horizon_s, dtype=np.float32)
            object.__setattr__(self, "observed_s", full)

    @property
    def event(self) -> np.ndarray:
        """(W,) bool: a near collision within the horizon."""
        return ~np.isnan(self.ttc_s)

    @property
    def event_free(self) -> np.ndarray:
        """(W,) bool: no near collision in a fully seen horizon."""
        return ~self.event & (self.observed_s >= np.float32(self.horizon_s) - 1e-6)

    @property
    def censored(self) -> np.ndarray:
        """(W,) bool: no near collision in the labels seen, and the recording ended first."""
        return ~self.event & ~self.event_free

    def __len__(self) -> int:
        return len(self.end_frame)

    def frame_numbers(self, i: int) -> np.ndarray:
        """Frame numbers of window `i`, oldest first."""
        offsets = np.arange(-(self.num_frames - 1), 1) * self.frame_stride
        return self.end_frame[i] + offsets

    def subset(self, mask: np.ndarray) -> WindowIndex:
        return WindowIndex(
            self.recording[mask],
            self.end_frame[mask],
            self.ttc_s[mask],
            self.num_frames,
            self.frame_stride,
            self.observed_s[mask],
            self.horizon_s,
        )

    def histogram(
        self, edges: Sequence[float] = (0, 1, 2, 3, 4, 5, 6)
    ) -> list[tuple[float, float, int]]:
        """Count of targets per bucket ``[lo, hi)`` (the last closed), as (lo, hi, count)."""
        counts, _ = np.histogram(self.ttc_s[~np.isnan(self.ttc_s)], bins=np.asarray(edges))
        return [(float(lo), float(hi), int(n)) for lo, hi, n in zip(edges[:-1], edges[1:], counts)]


def build_windows(
    labels: Sequence[np.ndarray],
    *,
    num_frames: int = 6,
    frame_stride: int = 1,
    horizon_s: float = HORIZON_S,
    fps: float = FPS,
    window_step: int = 1,
    with_targets_only: bool = True,
) -> WindowIndex:
    """Index every window of every recording.

    Args:
        labels: per recording, its (F,) labels.
        num_frames: frames per window (N).
        frame_stride: gap between consecutive window frames, in recorded frames.
        horizon_s: look-ahead horizon in seconds.
        fps: label rate of the recordings.
        window_step: take the end frames that are multiples of k (1 = every frame): one grid
            for every ``num_frames``, so runs with different windows score shared end frames.
        with_targets_only: drop windows without a near collision in their horizon.
    """
    if num_frames < 1 or frame_stride < 1 or window_step < 1:
        raise ValueError(
            f"num_frames, frame_stride and window_step must be >= 1, got "
            f"{num_frames}, {frame_stride}, {window_step}"
        )
    history = (num_frames - 1) * frame_stride
    first = -(-history // window_step) * window_step  # the first multiple of k with a history
    recs, ends, targets, observed = [], [], [], []
    for r, rec_labels in enumerate(labels):
        ttc = ttc_targets(rec_labels, horizon_s=horizon_s, fps=fps)
        seen = observed_seconds(len(ttc), horizon_s=horizon_s, fps=fps)
        end = np.arange(first, len(ttc), window_step, dtype=np.int64)
        if with_targets_only:
            end = end[~np.isnan(ttc[end])]
        recs.append(np.full(len(end), r, dtype=np.int64))
        ends.append(end)
        targets.append(ttc[end])
        observed.append(seen[end])
    return WindowIndex(
        _concat(recs, np.int64),
        _concat(ends, np.int64),
        _concat(targets, np.float32),
        num_frames,
        frame_stride,
        _concat(observed, np.float32),
        int(round(horizon_s * fps)) / float(fps),  # the horizon on the label grid
    )


def _concat(parts: list[np.ndarray], dtype) -> np.ndarray:
    return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype=dtype)
