"""Tracking + constant velocity: the paper's non-learned baseline, and its variants.

For a window ending at frame ``n``, each person track seen in frame ``n`` gets a straight line
fitted (least squares) to its distance over the window's frames; the line is extrapolated, and
the first future frame at which it falls below the near-collision threshold is the forecast:

    d(τ) = a + b τ   (τ = 0 at frame n)      TTC = first k/fps, k = 1 … H, with d(k/fps) < 1 m

The forecast of a window is the earliest over its tracks; a window none of whose tracks crosses
within the horizon is forecast at the horizon (the furthest a forecast reaches). Methods differ
in where the distances come from (:mod:`ttczoo.baselines.tracks`):

    cv-oracle   the synthetic world's exact distances, people known by identity
    cv-lidar    boxes tracked by overlap, each box's LIDAR distance (or the world's exact one)
    cv-box      boxes tracked by overlap, distance from the box height and a height prior
"""

from __future__ import annotations

import numpy as np

from ttczoo.task import NEAR_COLLISION_M

__all__ = ["cv_forecast"]


def cv_forecast(
    series: np.ndarray,
    end_frames: np.ndarray,
    *,
    num_frames: int,
    frame_stride: int,
    fps: float,
    horizon_s: float,
    threshold_m: float = NEAR_COLLISION_M,
) -> np.ndarray:
    """Constant-velocity forecasts ``(W,)`` in seconds for windows ending at ``end_frames``.

    Args:
        series: ``(T, F)`` distance of each track per frame, NaN where it was not seen.
        end_frames: ``(W,)`` the windows' last frames.
        num_frames: Frames a window holds (the fit uses the ones a track was seen in).
        frame_stride: Gap between a window's frames.
        fps: Frame rate.
        horizon_s: Forecasts reach this far; a window with no crossing is forecast here.
        threshold_m: The near-collision distance.
    """
    horizon = int(round(horizon_s * fps))
    end_frames = np.asarray(end_frames, dtype=np.int64)
    forecast = np.full(len(end_frames), np.inf)
    offsets = np.arange(-(num_frames - 1), 1) * frame_stride
    times = offsets / fps
    index = np.clip(end_frames[:, None] + offsets[None, :], 0, None)
    for track in np.asarray(series, dtype=np.float64):
        d = track[index]  # (W, N)
        seen = np.isfinite(d)
        current = seen[:, -1]  # a track forecasts only while it is seen
        n = seen.sum(axis=1)
        t = np.where(seen, times[None, :], 0.0)
        dv = np.where(seen, d, 0.0)
        st, sd = t.sum(axis=1), dv.sum(axis=1)
        stt, std = (t * t).sum(axis=1), (t * dv).sum(axis=1)
        denominator = n * stt - st * st
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = np.where(denominator > 1e-12, (n * std - st * sd) / denominator, 0.0)
            intercept = np.where(n > 0, (sd - slope * st) / np.maximum(n, 1), np.nan)
            # The first k >= 1 with a + b k / fps < threshold (by more than rounding: a line that
            # reaches 1.0 m exactly at a frame is not under it there).
            below = threshold_m - 1e-9 - intercept
            steps = np.where(
                intercept < threshold_m,
                1.0,
                np.where(slope < 0, np.floor(below * fps / slope) + 1, np.inf),
            )
        steps = np.where(current & (steps <= horizon), steps, np.inf)
        forecast = np.minimum(forecast, steps / fps)
    return np.where(np.isfinite(forecast), forecast, horizon_s).astype(np.float32)
