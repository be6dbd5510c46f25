"""Detections, box tracking and box-height distances (ttczoo/baselines/tracks.py)."""

from __future__ import annotations

import numpy as np
import pytest

from ttczoo.baselines.tracks import distance_from_height, iou, series, track_boxes


def test_iou():
    a = np.array([[0, 0, 10, 10]], float)
    b = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]], float)
    np.testing.assert_allclose(iou(a, b), [[1.0, 50 / 150, 0.0]])


def test_two_people_keep_their_tracks_across_slots_and_a_short_gap():
    frames = 6
    boxes = np.full((frames, 2, 4), np.nan)
    for f in range(frames):
        left = [10 + f, 10, 20 + f, 40]
        right = [60 - f, 10, 70 - f, 40]
        boxes[f] = [left, right] if f % 2 == 0 else [right, left]  # slots swap every frame
    boxes[3, 1] = np.nan  # one missed frame of one person
    ids = track_boxes(boxes)
    left_ids = {ids[f, 0] if f % 2 == 0 else ids[f, 1] for f in range(frames)} - {-1}
    right_ids = {ids[f, 1] if f % 2 == 0 else ids[f, 0] for f in range(frames)} - {-1}
    assert len(left_ids) == 1 and len(right_ids) == 1 and left_ids != right_ids
    assert ids[3, 1] == -1


def test_a_long_gap_ends_a_track():
    boxes = np.full((8, 1, 4), np.nan)
    boxes[0, 0] = boxes[7, 0] = [0, 0, 10, 10]
    ids = track_boxes(boxes, max_gap=2)
    assert ids[0, 0] != ids[7, 0]


def test_series_by_track():
    values = np.array([[1.0, 2.0], [1.5, np.nan]])
    ids = np.array([[0, 1], [0, -1]])
    np.testing.assert_array_equal(series(values, ids), [[1.0, 1.5], [2.0, np.nan]])


def test_distance_from_box_height():
    boxes = np.array([[0, 10, 5, 110], [0, 0, 5, 0]], float)  # 100 px tall; no height
    d = distance_from_height(boxes, focal_px=500.0, person_height_m=1.7)
    assert d[0] == pytest.approx(8.5) and np.isnan(d[1])
