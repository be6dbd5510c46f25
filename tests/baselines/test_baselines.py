"""The baselines scored on real windows (ttczoo/baselines/__init__.py): a tiny world and a
recording with a detector's boxes."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import periodic_labels, write_tiny_recording
from tests.world.helpers import TINY_WORLD
from ttczoo.baselines import BaselineOptions, evaluate, forecasts
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.recordings import RecordingError
from ttczoo.data.sources import Recordings


@pytest.fixture
def world_data(world_home):
    return ClipDataModule(TINY_WORLD, num_frames=3)


def test_every_method_scores_the_windows_with_a_target(world_data):
    results = evaluate(world_data)
    assert list(results) == ["constant", "cv-oracle", "cv-lidar", "cv-box"]
    count = len(world_data.windows("test"))
    assert count > 0 and all(r["count"] == count for r in results.values())
    # The world's people walk straight at one speed: the oracle's line is nearly exact.
    assert results["cv-oracle"]["mae"] < 0.5 * results["constant"]["mae"]


def test_the_constant_baseline_is_the_training_mean(world_data):
    predicted, target = forecasts(world_data, "constant")
    assert np.all(predicted == np.float32(world_data.target_mean))
    assert len(target) == len(world_data.windows("test"))


def test_forecasts_stay_within_the_horizon(world_data):
    for method in ("cv-oracle", "cv-lidar", "cv-box"):
        predicted, _ = forecasts(world_data, method)
        assert np.all((predicted > 0) & (predicted <= world_data.horizon_s))


def test_lidar_noise_is_seeded_and_changes_the_forecasts(world_data):
    a, _ = forecasts(world_data, "cv-lidar", options=BaselineOptions(seed=1))
    b, _ = forecasts(world_data, "cv-lidar", options=BaselineOptions(seed=1))
    exact, _ = forecasts(world_data, "cv-lidar", options=BaselineOptions(distance_noise_m=0.0))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, exact)


def _annotated_like(path, labels):
    """A recording whose ground truth holds a detector's boxes and their LIDAR distances."""
    import json

    write_tiny_recording(path, labels)
    frames = len(labels)
    boxes = np.full((frames, 1, 4), np.nan, np.float32)
    distance = np.full((frames, 1), np.nan, np.float32)
    for f in range(frames):  # one person walking in from 4 m at 0.5 m/s, growing box
        d = max(4.0 - 0.05 * (f % 40), 0.5)
        h = 100.0 / d
        boxes[f, 0] = [10, 8 - h / 2, 14, 8 + h / 2]
        distance[f, 0] = d
    np.savez(path / "ground_truth.npz", boxes=boxes, box_distance_m=distance,
             num_boxes=np.ones(frames, np.int32))  # fmt: skip
    meta = json.loads((path / "meta.json").read_text())
    meta["extra"] = {"annotation": {"calibration": {"K": [[60, 0, 8], [0, 60, 8], [0, 0, 1]]}}}
    (path / "meta.json").write_text(json.dumps(meta))
    return path


def test_a_detectors_boxes_serve_cv_lidar_and_cv_box_not_the_oracle(tmp_path):
    for r in range(4):
        _annotated_like(tmp_path / f"rec_{r}", periodic_labels(80, offset=r))
    data = ClipDataModule(Recordings(str(tmp_path), val_fraction=0.25, test_fraction=0.25))
    results = evaluate(data, ["constant", "cv-lidar", "cv-box"])
    assert results["cv-lidar"]["count"] == results["constant"]["count"] > 0
    with pytest.raises(RecordingError, match="cv-oracle needs the synthetic world's people"):
        forecasts(data, "cv-oracle")


def test_recordings_without_boxes_are_refused(tiny_recordings):
    data = ClipDataModule(Recordings(str(tiny_recordings)))
    with pytest.raises(RecordingError, match="no person boxes in its ground truth"):
        forecasts(data, "cv-box")
    with pytest.raises(ValueError, match="unknown baseline 'cv-magic'"):
        forecasts(data, "cv-magic")
