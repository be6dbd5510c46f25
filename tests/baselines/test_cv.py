"""Constant-velocity forecasts (ttczoo/baselines/cv.py) against hand-computed windows."""

from __future__ import annotations

import numpy as np
import pytest

from ttczoo.baselines.cv import cv_forecast

FPS = 10.0


def forecast(track, end, **kwargs):
    settings = {"num_frames": 3, "frame_stride": 1, "fps": FPS, "horizon_s": 6.0, **kwargs}
    return cv_forecast(np.atleast_2d(track), np.atleast_1d(end), **settings)


def test_a_steady_approach_crosses_when_the_line_says():
    # 3.0 m, closing 0.5 m/s (0.05 m a frame): at frame 10 it is at 2.5 m, under 1 m 31 frames
    # on (2.5 - 0.05 * 30 = 1.0 is not under; 31 frames: 0.95 m).
    track = 3.0 - 0.05 * np.arange(60)
    assert forecast(track, 10) == pytest.approx(3.1)
    assert forecast(track, 40) == pytest.approx(0.1)  # 1.0 m now: the next frame is under


def test_no_crossing_within_the_horizon_is_forecast_at_the_horizon():
    receding = 2.0 + 0.05 * np.arange(30)
    slow = 30.0 - 0.01 * np.arange(30)  # 10 cm/s from 30 m: 290 s away
    assert forecast(receding, 10) == 6.0
    assert forecast(slow, 10) == 6.0
    assert forecast(slow, 10, horizon_s=3.0) == 3.0


def test_the_earliest_track_wins_and_a_track_unseen_now_does_not_count():
    near = 1.5 - 0.05 * np.arange(30)  # under 1 m in 10 frames from frame 0... at frame 5: 6 on
    far = 5.0 - 0.1 * np.arange(30)
    assert forecast(np.stack([far, near]), 5) == pytest.approx(0.6)
    gone = near.copy()
    gone[5] = np.nan  # not seen in the window's last frame: the tracker lost it
    assert forecast(np.stack([far, gone]), 5) == pytest.approx(forecast(far, 5)[0])


def test_one_sighting_is_a_standing_person():
    track = np.full(20, np.nan)
    track[9] = 0.8
    assert forecast(track, 9) == pytest.approx(0.1)  # already under 1 m
    track[9] = 1.4
    assert forecast(track, 9) == 6.0  # standing, never nearer


def test_the_fit_uses_the_windows_frames_with_their_stride():
    track = 4.0 - 0.05 * np.arange(100)
    track[::2] += 0.5  # every other frame reads long: stride 2 sees only the odd frames
    odd = forecast(track, 21, num_frames=3, frame_stride=2)  # frames 17, 19, 21
    assert odd == pytest.approx(forecast(4.0 - 0.05 * np.arange(100), 21)[0])
    assert odd == pytest.approx(4.0)  # 2.95 m at 0.5 m/s: under 1 m 40 frames on
    assert forecast(track, 20, num_frames=3, frame_stride=2) > odd  # even frames read long


def test_least_squares_through_noise():
    rng = np.random.default_rng(0)
    track = 3.0 - 0.05 * np.arange(60) + rng.normal(0, 0.001, 60)
    assert forecast(track, 10, num_frames=6) == pytest.approx(3.1, abs=0.11)
