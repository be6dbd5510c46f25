"""The simulated 16-beam LIDAR: rings, ranges, noise, bodies, the pose through the extrinsic."""

from __future__ import annotations

import time

import numpy as np

from ttczoo.world.lidar import (
    BodyShape,
    Lidar,
    body_shapes,
    lidar_pose,
    scan_frames,
    surface_distance,
)
from ttczoo.world.people import Pedestrian
from ttczoo.world.scene import Camera, Hallway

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
