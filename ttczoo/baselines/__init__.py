"""The paper's baselines as methods scored like the models: same windows, same metric.

    constant    the training targets' mean (Manglik et al.'s constant baseline)
    cv-oracle   constant velocity on the synthetic world's exact distances, people by identity
    cv-lidar    tracking + constant velocity on each box's LIDAR distance (the paper's)
    cv-box      the same on distances read from box heights (a monocular camera's version)

    results = evaluate(datamodule, ["constant", "cv-box"], split="test")
    results["cv-box"]["mae"], results["cv-box"]["mae_0-1"], ...   (HorizonMAE.compute())
    evaluate_detection(datamodule, ["cv-oracle"])["cv-oracle"]["auroc"]   (every window)

``python -m ttczoo baseline`` runs them over any recordings source.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ttczoo.baselines.cv import cv_forecast
from ttczoo.baselines.tracks import detections, distance_from_height, series, track_boxes
from ttczoo.data.recordings import Recording, RecordingError
from ttczoo.metrics import HorizonMAE, whole_second_edges

__all__ = ["METHODS", "BaselineOptions", "evaluate", "evaluate_detection", "forecasts", "score"]


@dataclass(frozen=True)
class BaselineOptions:
    """Settings of the tracking baselines.

    Attributes:
        person_height_m: cv-box's height prior.
        distance_noise_m: Gaussian noise added to cv-lidar's distances on sources whose
            distances are exact (the synthetic world), as a LIDAR's range noise; 0 keeps them.
        min_iou: Overlap a box needs to continue a track.
        seed: Seed of the noise.
    """

    person_height_m: float = 1.7
    distance_noise_m: float = 0.015
    min_iou: float = 0.3
    seed: int = 0


def _oracle(recording: Recording, options: BaselineOptions) -> np.ndarray:
    found = detections(recording)
    if (found.identity[np.isfinite(found.distance_m)] < 0).any():
        raise RecordingError(
            f"recording {recording.name}: cv-oracle needs the synthetic world's people by "
            "identity; these boxes come from a detector"
        )
    return series(found.distance_m, found.identity)


def _lidar(recording: Recording, options: BaselineOptions) -> np.ndarray:
    found = detections(recording)
    distance = found.distance_m
    exact = (found.identity >= 0).any()  # the world's surfaces, not a LIDAR's points
    if exact and options.distance_noise_m > 0:
        rng = np.random.default_rng([options.seed, zlib.crc32(recording.name.encode())])
        distance = distance + rng.normal(0.0, options.distance_noise_m, distance.shape)
    return series(distance, track_boxes(found.boxes, min_iou=options.min_iou))


def _box(recording: Recording, options: BaselineOptions) -> np.ndarray:
    found = detections(recording)
    distance = distance_from_height(found.boxes, found.focal_px, options.person_height_m)
    return series(distance, track_boxes(found.boxes, min_iou=options.min_iou))


#: Tracking methods: recording -> per-track distance series ``(T, F)``.
METHODS: dict[str, Callable[[Recording, BaselineOptions], np.ndarray]] = {
    "cv-oracle": _oracle,
    "cv-lidar": _lidar,
    "cv-box": _box,
}


def forecasts(
    datamodule,
    method: str,
    split: str = "test",
    options: BaselineOptions | None = None,
    *,
    every_window: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Forecasts and targets ``(W,)`` of ``method`` over the windows with a target of ``split``
    (``every_window``: over all its windows, in the order of
    ``datamodule.windows(split, with_targets_only=False)``).

    ``constant`` forecasts the training targets' mean; the tracking methods read the
    recordings' ground truth (a source of recordings: the synthetic world, annotated data).
    """
    options = options or BaselineOptions()
    windows = datamodule.windows(split, with_targets_only=not every_window)
    if method == "constant":
        return np.full(len(windows), datamodule.target_mean, np.float32), windows.ttc_s
    if method not in METHODS:
        raise ValueError(f"unknown baseline {method!r}; choose from constant, {', '.join(METHODS)}")
    recordings = getattr(datamodule.source, "recordings", None)
    if recordings is None:
        raise ValueError(
            f"{method} needs recordings with person boxes; {datamodule.source.describe()} holds "
            "windows only"
        )
    recordings = recordings()
    out = np.full(len(windows), np.nan, np.float32)
    for r in np.unique(windows.recording):
        rows = np.flatnonzero(windows.recording == r)
        out[rows] = cv_forecast(
            METHODS[method](recordings[r], options),
            windows.end_frame[rows],
            num_frames=windows.num_frames,
            frame_stride=windows.frame_stride,
            fps=datamodule.fps,
            horizon_s=datamodule.horizon_s,
        )
    return out, windows.ttc_s


def evaluate_detection(
    datamodule,
    methods: Sequence[str] = tuple(METHODS),
    split: str = "test",
    options: BaselineOptions | None = None,
) -> dict[str, dict[str, float]]:
    """The tracking methods as near-collision detectors on every window of ``split``.

    A method's score is how soon it forecasts a crossing, ``1 − forecast / horizon`` (0 when it
    forecasts none: its forecast is then the horizon); it raises an alarm when it forecasts any
    crossing within the horizon. Returns :class:`~ttczoo.event_metrics.EventDetection` results
    (AUROC, AP, and recall and false alarms per minute at that alarm rule).
    """
    from ttczoo.event_metrics import EventDetection

    windows = datamodule.windows(split, with_targets_only=False)
    results = {}
    for method in methods:
        if method == "constant":
            raise ValueError("the constant baseline forecasts no event; it is not a detector")
        predicted, _ = forecasts(datamodule, method, split, options, every_window=True)
        score = 1.0 - predicted.astype(np.float64) / datamodule.horizon_s
        metric = EventDetection(
            horizon_s=datamodule.horizon_s,
            fps=datamodule.fps,
            threshold=0.5 / round(datamodule.horizon_s * datamodule.fps),  # half a step: any
        )
        metric.update(
            torch.from_numpy(score),
            torch.from_numpy(windows.ttc_s),
            torch.from_numpy(windows.observed_s),
            torch.from_numpy(windows.recording),
            torch.from_numpy(windows.end_frame),
        )
        results[method] = metric.compute()
    return results


def evaluate(
    datamodule,
    methods: Sequence[str] = ("constant", *METHODS),
    split: str = "test",
    options: BaselineOptions | None = None,
    edges: Sequence[float] | None = None,
) -> dict[str, dict[str, float]]:
    """:class:`~ttczoo.metrics.HorizonMAE` results of each method on ``split``'s windows."""
    edges = edges or whole_second_edges(datamodule.horizon_s)
    return {
        method: score(*forecasts(datamodule, method, split, options), edges) for method in methods
    }


def score(predicted: np.ndarray, target: np.ndarray, edges: Sequence[float]) -> dict[str, float]:
    """:class:`~ttczoo.metrics.HorizonMAE` results of forecasts ``(W,)`` against targets."""
    metric = HorizonMAE(edges)
    metric.update(torch.from_numpy(np.asarray(predicted)), torch.from_numpy(np.asarray(target)))
    return metric.compute()
