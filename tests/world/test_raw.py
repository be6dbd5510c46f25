"""The synthetic world in the released data's raw layout (.mat, boxes, calibration, truth)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ttczoo.annotate.boxes import read_box_dir
from ttczoo.data.calibration import load_calibration
from ttczoo.data.mat import RawRecording
from ttczoo.world.lidar import Lidar, scan_frames
from ttczoo.world.raw import (
    CALIBRATION,
    DISAGREEMENT_CAUSES,
    MANIFEST,
    compare_annotation,
    exact_boxes,
    explain_disagreement,
    load_truth,
    world_calibration,
    write_world_raw,
)
from ttczoo.world.synthetic import SyntheticWorld
from ttczoo.world.truth import near_collision_labels

TINY = SyntheticWorld(seed=5, num_recordings=1, duration_s=2.0, image_size=32)


@pytest.mark.parametrize("version", ["5", "7.3"])
def test_raw_files_readable_and_consistent(tmp_path, version):
    out = write_world_raw(TINY, tmp_path / "raw", version=version, progress=False)
    meta = json.loads((out / MANIFEST).read_text())
    assert meta["recordings"] == ["rec_0000"] and meta["mat_version"] == version
    assert meta["complete"] and meta["rig"] == "rig1"
    with pytest.raises(ValueError, match="another setup"):
        write_world_raw(TINY, out, version=version, rig="rig2", progress=False)
    sim = TINY.simulate(0)
    left = list(TINY.render(sim, "left"))
    with RawRecording(out / "rec_0000.mat") as raw:
        assert raw.num_frames == sim.num_frames == 20
        assert raw.version == version
        np.testing.assert_array_equal(raw.left(3), left[3])
        assert raw.right(3).shape == (32, 32, 3)
        cloud = raw.cloud(3)
        assert cloud.ndim == 2 and cloud.shape[1] == 4 and len(cloud) > 10000
    calib = load_calibration(out / CALIBRATION)
    assert tuple(calib.image_size) == (32, 32)
    np.testing.assert_allclose(calib.K[0, 0], sim.camera.focal_px)
    boxes = read_box_dir(out / "boxes" / "rec_0000", sim.num_frames)
    want = exact_boxes(sim)
    for k in range(sim.num_frames):
        np.testing.assert_allclose(np.asarray(boxes[k]).reshape(-1, 5), want[k], atol=1e-3)
        visible = sim.in_view[k] & (sim.visibility[k] > 0)
        assert len(want[k]) == visible.sum()
    truth = load_truth(out)
    assert len(truth) == 1 and truth[0]["near_collision"].shape == (20,)
    np.testing.assert_array_equal(truth[0]["camera_near_collision"], sim.near_collision)
    np.testing.assert_array_equal(truth[0]["in_view"], sim.in_view)


def test_raw_options_and_their_checks(tmp_path):
    two = SyntheticWorld(seed=5, num_recordings=2, duration_s=1.0, image_size=16, stereo=False)
    out = write_world_raw(two, tmp_path / "raw", num_recordings=1, image_width=24, progress=False)
    assert sorted(p.name for p in out.glob("*.mat")) == ["rec_0000.mat"]
    with RawRecording(out / "rec_0000.mat") as raw:
        assert raw.left(0).shape == (24, 24, 3) and not raw.has_right
    assert tuple(load_calibration(out / CALIBRATION).image_size) == (24, 24)
    with pytest.raises(ValueError, match="version must be '7.3' or '5', got '6'"):
        write_world_raw(two, tmp_path / "other", version="6", progress=False)


def test_lidar_points_on_people_project_into_their_boxes():
    # The LIDAR sways with the camera (one rigid rig); the calibration has no lens distortion.
    world = SyntheticWorld(
        seed=0, num_recordings=4, duration_s=8.0, image_size=48, lens_distortion=0.0
    )
    calib = world_calibration(48, "rig1")
    checked = 0
    for index in range(world.num_recordings):
        sim = world.simulate(index)
        close = sim.in_view & (sim.distances < 2.0) & (sim.visibility > 0.9)
        # A box that overlaps another person's holds their points too (crowds, groups).
        for k, p in zip(*np.nonzero(close)):
            b, others = sim.boxes[k, p], np.delete(sim.boxes[k], p, 0)
            overlap = (others[:, 0] < b[2]) & (others[:, 2] > b[0]) & (others[:, 1] < b[3])
            close[k, p] = not (overlap & (others[:, 3] > b[1])).any()
        frames = np.flatnonzero(close.any(1))[:3]
        clouds = scan_frames(  # only the frames checked: a scan depends on its time alone
            Lidar(range_noise_m=0.0),
            sim.hallway,
            sim.camera,
            calib.extrinsic,
            sim.people,
            sim.times_s[frames],
            sim.ego_z_m[frames],
            np.random.default_rng(0),
            rotations=None if sim.rotations is None else sim.rotations[frames],
            obstacles=sim.obstacles,
        )
        for k, cloud in zip(frames, clouds):
            p = int(np.flatnonzero(close[k])[0])
            uv, mask = calib.project(cloud[:, :3])
            x1, y1, x2, y2 = sim.boxes[k, p]
            inside = mask & (uv[:, 0] >= x1) & (uv[:, 0] <= x2) & (uv[:, 1] >= y1)
            inside &= uv[:, 1] <= y2
            if inside.sum() < 5:  # a thin person far off to the side, between the beams
                continue
            # The nearest points in the box are on the person (a person seen from the side, arms
            # and legs apart, leaves most of their box to the floor and walls behind).
            near = np.percentile(np.hypot(cloud[inside, 0], cloud[inside, 1]), 10)
            assert abs(near - sim.distances[k, p]) < 0.25, (index, k, near, sim.distances[k, p])
            checked += 1
    assert checked >= 3


def _one_frame(distances, in_view, visibility):
    """A stand-in recording of one frame: per-person truth, in-view flags and visibility."""
    from types import SimpleNamespace

    d = np.array([distances], np.float64)
    view = np.array([in_view], bool)
    labels, closest = near_collision_labels(np.nan_to_num(d, nan=np.inf), view)
    sim = SimpleNamespace(in_view=view, visibility=np.array([visibility], np.float64))
    return sim, {"near_collision": labels, "min_distance_m": closest, "distances": d}


@pytest.mark.parametrize(
    ("distances", "in_view", "visibility", "annotated_m", "cause"),
    [
        ([0.97, 3.0], [True, True], [1.0, 1.0], 1.02, "threshold"),  # both near 1 m
        ([0.6, 3.0], [True, True], [0.0, 1.0], 3.0, "hidden"),  # the near one has no pixels
        ([0.6, 3.0], [False, True], [0.4, 1.0], 0.6, "unboxed"),  # out of the view test
        ([0.2, 3.0], [False, True], [0.0, 1.0], 0.4, "unboxed"),
        ([0.3, 3.0], [True, True], [1.0, 1.0], 3.4, "fills box"),  # box reads the hallway
        ([0.3, 3.0], [True, True], [1.0, 1.0], float("nan"), "missed"),  # no box, or no point
        ([1.02, 0.99], [True, True], [1.0, 1.0], float("nan"), "missed"),
        ([0.7, 3.0], [True, True], [1.0, 1.0], 1.6, "other"),
        ([2.0, 3.0], [True, True], [1.0, 1.0], 0.5, "other"),
    ],
)
def test_explain_disagreement(distances, in_view, visibility, annotated_m, cause):
    sim, truth = _one_frame(distances, in_view, visibility)
    assert cause in DISAGREEMENT_CAUSES
    assert explain_disagreement(sim, 0, annotated_m, truth) == cause


def test_compare_annotation_counts_frames_windows_and_disagreements():
    truth = [np.r_[np.zeros(30), np.ones(5), np.zeros(5)].astype(np.uint8)]
    same = compare_annotation(truth, truth)
    assert same["frames"] == 40 and same["positive_frames"] == 5
    assert same["frame_agreement"] == same["target_agreement"] == same["ttc_agreement"] == 1.0
    assert same["ttc_mae_s"] == 0.0 and same["false_pos"] == same["false_neg"] == 0
    late = [np.roll(truth[0], 1)]  # the onset a frame later, the run a frame longer at its end
    dist = [np.linspace(3, 0.5, 40)]
    result = compare_annotation(truth, late, truth_distance=dist, annotated_distance=dist)
    assert result["false_neg"] == 1 and result["false_pos"] == 1
    assert result["frame_agreement"] == pytest.approx(38 / 40)
    assert [row[:2] for row in result["disagreements"]] == [(0, 30), (0, 35)]
    # Windows ending at 5 … 34 have a target in either: 5 … 29 are a frame late, 30 … 33 agree
    # (the next positive is the next frame in both), 34 has one in the annotation only.
    assert result["windows"] == 30 and result["target_agreement"] == pytest.approx(29 / 30)
    assert result["ttc_agreement"] == pytest.approx(4 / 30)
    assert result["ttc_within"][0.1] == pytest.approx(29 / 30)
    assert result["ttc_mae_s"] == pytest.approx(25 * 0.1 / 29)
    with pytest.raises(ValueError, match="40 true labels but 39 annotated ones"):
        compare_annotation(truth, [truth[0][:39]])


def test_a_rerun_removes_what_a_killed_write_left(tmp_path):
    out = tmp_path / "raw"
    out.mkdir()
    stale = out / ".rec_0000.mat.0badf00d.tmp"  # write_raw_mat's temporary file, never renamed
    stale.write_bytes(b"\0" * 1024)
    (out / ".other.mat.0badf00d.tmp").write_bytes(b"")  # not ours to remove
    write_world_raw(TINY, out, version="7.3", progress=False)
    assert (out / "rec_0000.mat").is_file() and not stale.exists()
    assert (out / ".other.mat.0badf00d.tmp").exists()


def test_a_version_3_export_carries_each_recordings_lens(tmp_path):
    from ttczoo.data.calibration import Calibration
    from ttczoo.world.raw import CALIBRATIONS

    world = SyntheticWorld(seed=2, num_recordings=3, duration_s=1.0, image_size=16)
    out = write_world_raw(world, tmp_path / "raw", num_recordings=3, progress=False)
    for i in range(3):
        sim = world.simulate(i)
        path = out / CALIBRATIONS / f"rec_{i:04d}.json"
        if sim.lens_k1 == 0:
            assert not path.exists()
            continue
        calib = Calibration.from_file(path)
        assert calib.distortion == (sim.lens_k1, 0.0, 0.0, 0.0, 0.0)
        np.testing.assert_allclose(calib.K, world_calibration(16).K)
    assert any((out / CALIBRATIONS).glob("*.json"))
