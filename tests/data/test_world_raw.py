"""Tests of the simulated LIDAR and of the synthetic world written in the raw .mat layout."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from ttczoo.data.world import SyntheticWorld
from ttczoo.data.world_lidar import (
    BodyShape,
    Lidar,
    body_shapes,
    lidar_pose,
    scan_frames,
    surface_distance,
)
from ttczoo.data.world_people import Pedestrian
from ttczoo.data.world_raw import DISAGREEMENT_CAUSES, explain_disagreement
from ttczoo.data.world_scene import Camera, Hallway
from ttczoo.data.world_truth import near_collision_labels

#: LIDAR at the camera, level: LIDAR x forward, y left, z up -> OpenCV x right, y down, z forward.
LEVEL = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
HALL = Hallway(width_m=3.0, ceiling_m=2.8)
CAM = Camera(image_size=48, height_m=0.8, x_m=0.3)


def _scan(people=(), *, lidar=None, camera=CAM, extrinsic=LEVEL, frames=1, seed=0):
    lidar = lidar or Lidar()
    t = np.arange(frames) / 10.0
    rng = np.random.default_rng(seed)
    return list(
        scan_frames(lidar, HALL, camera, extrinsic, tuple(people), t, np.zeros(frames), rng)
    )


def _standing(z: float, x: float = 0.3) -> Pedestrian:
    return Pedestrian("standing", True, (0.0, 100.0), (x, x), (z, z), facing_rad=np.pi)


def _elevation(cloud):
    return np.degrees(np.arctan2(cloud[:, 2], np.hypot(cloud[:, 0], cloud[:, 1])))


def test_rings_and_elevations():
    cloud = _scan(lidar=Lidar(range_noise_m=0.0))[0]
    assert cloud.shape[1] == 4 and cloud.dtype == np.float32
    rings = np.unique(cloud[:, 3]).astype(int)
    np.testing.assert_array_equal(rings, np.arange(16))
    elev = _elevation(cloud)
    np.testing.assert_allclose(np.unique(np.round(elev, 3)), np.arange(-15, 16, 2), atol=1e-3)
    # A closed hallway section around the sensor: nearly every ray returns something.
    assert len(cloud) > 0.95 * 16 * 1200


def test_wall_and_floor_at_known_distances():
    cloud = _scan(lidar=Lidar(range_noise_m=0.0))[0]
    x, y, z = cloud[:, 0], cloud[:, 1], cloud[:, 2]
    azim = np.degrees(np.arctan2(y, x))
    # Left wall (LIDAR +y) at width/2 + camera x = 1.8 m, for rings that reach it.
    left = (np.abs(azim - 90) < 0.2) & (np.abs(_elevation(cloud)) < 20)
    wall = left & (z > -0.8 + 1e-3) & (z < 2.0 - 1e-3)
    assert wall.sum() >= 10
    np.testing.assert_allclose(y[wall], 1.8, atol=1e-6)
    # The lowest ring straight ahead meets the floor 0.8 m below, at 0.8 / tan 15 deg.
    ahead = (np.abs(azim) < 0.2) & (cloud[:, 3] == 0)
    np.testing.assert_allclose(z[ahead], -0.8, atol=1e-6)
    np.testing.assert_allclose(x[ahead], 0.8 / np.tan(np.radians(15)), rtol=1e-3)


def test_range_noise_magnitude_and_max_range():
    clean = _scan(lidar=Lidar(range_noise_m=0.0))[0]
    noisy = _scan(lidar=Lidar(range_noise_m=0.015))[0]
    assert len(clean) == len(noisy)
    diff = np.linalg.norm(noisy[:, :3], axis=1) - np.linalg.norm(clean[:, :3], axis=1)
    assert 0.012 < diff.std() < 0.018 and abs(diff.mean()) < 0.002
    short = _scan(lidar=Lidar(max_range_m=3.0))[0]
    assert np.linalg.norm(short[:, :3], axis=1).max() <= 3.0
    assert len(short) < len(clean)


def test_person_hits_when_close_and_in_range():
    person = _standing(1.5)
    cloud = _scan([person], lidar=Lidar(range_noise_m=0.0))[0]
    shape = body_shapes(person, np.zeros(1))
    depth = shape.semi_axes[0, 1]  # facing the sensor: the chest is this far in front of the axis
    ahead = np.abs(np.degrees(np.arctan2(cloud[:, 1], cloud[:, 0]))) < 3
    dist = np.hypot(cloud[ahead, 0], cloud[ahead, 1])
    on_body = np.abs(dist - (1.5 - depth)) < 0.03
    assert on_body.sum() >= 100  # every ring, some 20 firings each
    assert len(np.unique(cloud[ahead][on_body, 3])) == 16
    # Behind the person there is no wall return in that direction any more.
    empty = _scan(lidar=Lidar(range_noise_m=0.0))[0]
    ahead_empty = np.abs(np.degrees(np.arctan2(empty[:, 1], empty[:, 0]))) < 3
    assert np.hypot(empty[ahead_empty, 0], empty[ahead_empty, 1]).min() > 2.5
    # Out of range (the person is 1.38 m away, the nearest wall 1.2 m): no returns at all.
    assert len(_scan([person], lidar=Lidar(range_noise_m=0.0, max_range_m=1.0))[0]) == 0


def test_pose_follows_the_extrinsic():
    cam = Camera(image_size=48, height_m=0.8, x_m=0.1, yaw_deg=2.0, pitch_deg=-3.0)
    rot = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    rot *= np.sign(np.linalg.det(rot))
    ext = np.concatenate([rot, [[0.05], [-0.1], [0.02]]], 1)
    origin, r_lw = lidar_pose(cam, ext)
    pts_l = np.random.default_rng(1).normal(size=(20, 3)) + [3.0, 0.0, 0.0]
    world = origin + pts_l @ r_lw.T
    # The LIDAR->camera map E followed by the pinhole is the world camera's projection.
    cv = pts_l @ ext[:, :3].T + ext[:, 3]
    uv_e = cam.image_size / 2 + cam.focal_px * cv[:, :2] / cv[:, 2:]
    pc = cam.to_camera(world, 0.0)
    np.testing.assert_allclose(uv_e, cam.project(pc), atol=1e-9)


def test_a_frame_takes_milliseconds():
    people = [_standing(2.0 + i, x=-0.5 + 0.4 * i) for i in range(5)]
    _scan(people, frames=2)
    start = time.perf_counter()
    clouds = _scan(people, frames=10)
    per_frame = (time.perf_counter() - start) / 10
    assert len(clouds) == 10
    assert per_frame < 0.1, f"{per_frame * 1000:.0f} ms per frame"


# ---------------------------------------------------------------- raw layout (needs annotate)

TINY = SyntheticWorld(seed=5, num_recordings=1, duration_s=2.0, image_size=32)


@pytest.mark.parametrize("version", ["5", "7.3"])
def test_raw_files_readable_and_consistent(tmp_path, version):
    pytest.importorskip("ttczoo.annotate.boxes")
    from ttczoo.annotate.boxes import read_box_dir
    from ttczoo.annotate.calibration import load_calibration
    from ttczoo.data.mat import RawRecording
    from ttczoo.data.world_raw import CALIBRATION, MANIFEST, exact_boxes, write_world_raw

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


def test_lidar_points_on_people_project_into_their_boxes(tmp_path):
    pytest.importorskip("ttczoo.annotate.calibration")
    from ttczoo.data.world_raw import world_calibration

    world = SyntheticWorld(seed=0, num_recordings=4, duration_s=8.0, image_size=48)
    calib = world_calibration(48, "rig1")
    checked = 0
    for index in range(world.num_recordings):
        sim = world.simulate(index)
        close = sim.in_view & (sim.distances < 2.0) & (sim.visibility > 0.9)
        frames = np.flatnonzero(close.any(1))[:3]
        clouds = list(
            scan_frames(
                Lidar(range_noise_m=0.0),
                sim.hallway,
                sim.camera,
                calib.extrinsic,
                sim.people,
                sim.times_s,
                sim.ego_z_m,
                np.random.default_rng(0),
            )
        )
        for k in frames:
            p = int(np.flatnonzero(close[k])[0])
            uv, mask = calib.project(clouds[k][:, :3])
            x1, y1, x2, y2 = sim.boxes[k, p]
            inside = mask & (uv[:, 0] >= x1) & (uv[:, 0] <= x2) & (uv[:, 1] >= y1)
            inside &= uv[:, 1] <= y2
            med = np.median(np.hypot(clouds[k][inside, 0], clouds[k][inside, 1]))
            assert abs(med - sim.distances[k, p]) < 0.25, (index, k, med, sim.distances[k, p])
            checked += 1
    assert checked >= 3


def _circle(centres, radius: float) -> BodyShape:
    centres = np.asarray(centres, np.float64)
    semi = np.array([[radius, radius], [0.05, 0.05]])
    return BodyShape(centres, np.zeros(len(centres)), semi, np.array([[0.0, 1.5], [1.5, 1.7]]))


def test_surface_distance_of_a_circle_is_the_median_ray_range():
    # Rays spread evenly in azimuth over the silhouette: the median one is at half the
    # half-angle, and its range to a circle is D cos(phi) - sqrt(r^2 - D^2 sin^2(phi)).
    r, d = 0.2, 1.5
    got = surface_distance(_circle([[0.0, d], [d, 0.0]], r), np.zeros((2, 2)), samples=4001)
    phi = np.arcsin(r / d) / 2
    expected = d * np.cos(phi) - np.sqrt(r**2 - (d * np.sin(phi)) ** 2)
    np.testing.assert_allclose(got, expected, atol=2e-4)
    assert d - r < got[0] < d - r + 0.03  # just beyond the nearest point


def test_surface_distance_ellipse_orientation_inside_and_absent():
    # A body 0.5 m wide and 0.2 m deep, 2 m ahead: facing the sensor its chest is near (0.1 m
    # in front of the axis), side-on its shoulder (0.25 m).
    shape = BodyShape(
        np.array([[0.0, 2.0], [0.0, 2.0], [0.0, 0.05], [np.nan, np.nan]]),
        np.array([np.pi, np.pi / 2, 0.0, 0.0]),
        np.array([[0.25, 0.1], [0.05, 0.05]]),
        np.array([[0.0, 1.5], [1.5, 1.7]]),
    )
    got = surface_distance(shape, np.zeros((4, 2)))
    assert 1.9 < got[0] < 1.92 and 1.75 < got[1] < 1.8
    assert got[2] == 0.0 and np.isnan(got[3])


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


def test_a_rerun_removes_what_a_killed_write_left(tmp_path):
    from ttczoo.data.world_raw import write_world_raw

    out = tmp_path / "raw"
    out.mkdir()
    stale = out / ".rec_0000.mat.0badf00d.tmp"  # write_raw_mat's temporary file, never renamed
    stale.write_bytes(b"\0" * 1024)
    (out / ".other.mat.0badf00d.tmp").write_bytes(b"")  # not ours to remove
    write_world_raw(TINY, out, version="7.3", progress=False)
    assert (out / "rec_0000.mat").is_file() and not stale.exists()
    assert (out / ".other.mat.0badf00d.tmp").exists()
