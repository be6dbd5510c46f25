"""Person tracks of a recording, as the paper's tracking baseline sees them.

A recording's ground truth holds per frame the people it saw: their boxes and, where a LIDAR (or
the synthetic world) measured it, each box's distance. A track is one person's distance over
time, ``(F,)`` with NaN where they were not seen:

    synthetic world  ground_truth.npz: boxes (F, P, 4), distances (F, P), in_view (F, P),
                     person_height_m (P,): one track per person, identities known
    annotated        ground_truth.npz: boxes (F, B, 4), box_distance_m (F, B), num_boxes (F,):
                     boxes only, tracked by overlap (:func:`track_boxes`)

Distances come from the boxes' LIDAR points, the world's exact surfaces, or — the monocular
version a plain video allows — the box height and a person-height prior,
``d = f · H / h`` (:func:`distance_from_height`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ttczoo.data.recordings import Recording, RecordingError

__all__ = [
    "Detections",
    "detections",
    "distance_from_height",
    "focal_length_px",
    "iou",
    "track_boxes",
]


@dataclass(frozen=True)
class Detections:
    """The people seen in a recording's frames (left camera).

    Attributes:
        boxes: ``(F, K, 4)`` x1, y1, x2, y2 pixels, NaN rows where there are fewer than K.
        distance_m: ``(F, K)`` each box's measured distance (LIDAR or exact), NaN unmeasured.
        identity: ``(F, K)`` int, the person a box is (-1 unknown: boxes of a detector).
        focal_px: Vertical focal length in the boxes' pixels.
    """

    boxes: np.ndarray
    distance_m: np.ndarray
    identity: np.ndarray
    focal_px: float


def focal_length_px(recording: Recording) -> float:
    """The vertical focal length in the pixels of the recording's ground-truth boxes.

    Raises:
        RecordingError: The recording says nothing of its camera.
    """
    extra = recording.meta.get("extra") or {}
    camera = extra.get("camera") or {}
    if "focal_px" in camera:  # the synthetic world's camera
        return float(camera["focal_px"])
    calibration = (extra.get("annotation") or {}).get("calibration")
    if calibration and "K" in calibration:  # annotated: K of the frames the boxes are in
        return float(np.asarray(calibration["K"], dtype=np.float64)[1, 1])
    raise RecordingError(
        f"recording {recording.name}: its metadata gives no camera (extra.camera.focal_px or "
        "extra.annotation.calibration.K), so box heights cannot be read as distances"
    )


def detections(recording: Recording) -> Detections:
    """The boxes (and distances) a recording's ground truth holds.

    Raises:
        RecordingError: The recording has no ground truth with person boxes (a plain video).
    """
    truth = recording.ground_truth()
    if "boxes" in truth and "distances" in truth:  # the synthetic world: one column a person
        boxes = truth["boxes"].astype(np.float64)
        seen = truth["in_view"] & np.isfinite(boxes).all(axis=-1)
        distance = np.where(seen, truth["distances"], np.nan)
        boxes = np.where(seen[..., None], boxes, np.nan)
        identity = np.broadcast_to(np.arange(boxes.shape[1]), seen.shape).copy()
        identity[~seen] = -1
        return Detections(boxes, distance, identity, focal_length_px(recording))
    if "boxes" in truth and "box_distance_m" in truth:  # annotated: a detector's boxes
        boxes = truth["boxes"].astype(np.float64)
        count = truth["num_boxes"]
        present = np.arange(boxes.shape[1])[None, :] < count[:, None]
        boxes = np.where(present[..., None], boxes, np.nan)
        distance = np.where(present, truth["box_distance_m"], np.nan)
        identity = np.full(present.shape, -1)
        return Detections(boxes, distance, identity, focal_length_px(recording))
    raise RecordingError(
        f"recording {recording.name}: no person boxes in its ground truth (a synthetic-world or "
        "annotated recording has them); the tracking baselines cannot run on it"
    )


def iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over union of boxes ``a (n, 4)`` and ``b (m, 4)``: ``(n, m)``."""
    x1 = np.maximum(a[:, None, 0], b[None, :, 0])
    y1 = np.maximum(a[:, None, 1], b[None, :, 1])
    x2 = np.minimum(a[:, None, 2], b[None, :, 2])
    y2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-9)


def track_boxes(boxes: np.ndarray, *, min_iou: float = 0.3, max_gap: int = 2) -> np.ndarray:
    """Track ids ``(F, K)`` for the boxes of each frame (-1 where there is no box).

    A box joins the track whose last box it overlaps most (Hungarian assignment on IoU, at
    least ``min_iou``); a track not seen for more than ``max_gap`` frames ends.
    """
    num_frames, slots = boxes.shape[:2]
    ids = np.full((num_frames, slots), -1)
    active: list[tuple[int, np.ndarray, int]] = []  # (track id, last box, last frame)
    next_id = 0
    for f in range(num_frames):
        present = np.flatnonzero(np.isfinite(boxes[f]).all(axis=-1))
        active = [t for t in active if f - t[2] <= max_gap + 1]
        matched: set[int] = set()
        if active and len(present):
            overlap = iou(np.stack([t[1] for t in active]), boxes[f, present])
            rows, cols = linear_sum_assignment(-overlap)
            for r, c in zip(rows, cols):
                if overlap[r, c] >= min_iou:
                    track = active[r][0]
                    ids[f, present[c]] = track
                    active[r] = (track, boxes[f, present[c]], f)
                    matched.add(int(c))
        for c, slot in enumerate(present):
            if c not in matched:
                ids[f, slot] = next_id
                active.append((next_id, boxes[f, slot], f))
                next_id += 1
    return ids


def distance_from_height(
    boxes: np.ndarray, focal_px: float, person_height_m: float = 1.7
) -> np.ndarray:
    """Distance ``f · H / h`` of each box from its pixel height ``h`` and a height prior ``H``.

    A person cut by the image border has a short box and reads too far; that is the monocular
    baseline's own weakness, left in.
    """
    height_px = boxes[..., 3] - boxes[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(height_px > 0, focal_px * person_height_m / height_px, np.nan)


def series(values: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Per-track series ``(T, F)`` from per-slot values ``(F, K)`` and track ids ``(F, K)``."""
    tracks = np.unique(ids[ids >= 0])
    out = np.full((len(tracks), ids.shape[0]), np.nan)
    for row, track in enumerate(tracks):
        frames, slots = np.nonzero(ids == track)
        out[row, frames] = values[frames, slots]
    return out
