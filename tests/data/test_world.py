"""Tests of the synthetic near-collision world (tiny images, short recordings)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from ttczoo.data.recordings import Recording, is_complete_recording
from ttczoo.data.world import (
    NEAR_COLLISION_M,
    SyntheticWorld,
    near_collision_labels,
    simulate_people,
)
from ttczoo.data.world_people import Pedestrian
from ttczoo.data.world_render import HallwayRenderer
from ttczoo.data.world_scene import Camera, Hallway, Platform

SMALL = {"image_size": 32, "duration_s": 20.0}


def _frames(world: SyntheticWorld, sim, camera: str = "left", count: int = 12) -> np.ndarray:
    out = []
    for k, frame in enumerate(world.render(sim, camera)):
        out.append(frame)
        if k + 1 == count:
            break
    return np.stack(out)


def test_same_seed_same_recording_and_independent_of_num_recordings():
    a = SyntheticWorld(seed=3, num_recordings=2, **SMALL)
    b = SyntheticWorld(seed=3, num_recordings=7, **SMALL)
    sa, sb = a.simulate(1), b.simulate(1)
    np.testing.assert_array_equal(sa.near_collision, sb.near_collision)
    np.testing.assert_array_equal(sa.positions, sb.positions)
    np.testing.assert_array_equal(sa.boxes, sb.boxes)
    np.testing.assert_array_equal(_frames(a, sa), _frames(b, sb))
    other = SyntheticWorld(seed=4, num_recordings=2, **SMALL)
    assert not np.array_equal(_frames(a, sa), _frames(other, other.simulate(1)))
    assert not np.array_equal(_frames(a, sa), _frames(a, a.simulate(0)))


def test_labels_follow_the_rule():
    world = SyntheticWorld(seed=1, **SMALL)
    for index in range(4):
        sim = world.simulate(index)
        x, z = sim.positions[..., 0], sim.positions[..., 2]
        # Distances reach the body's surface: short of the axis by at most half its width.
        axis_m = np.hypot(x, z)
        half_width = max(p.shoulder_m for p in sim.people) / 2 if sim.people else 0.0
        seen = np.isfinite(axis_m)
        np.testing.assert_array_equal(np.isfinite(sim.distances), seen)
        gap = axis_m[seen] - sim.distances[seen]
        assert (gap > 0).all() and (gap <= half_width + 1e-4).all()
        # In view: the axis at camera height is ahead and projects inside the image.
        axis = np.stack([x, np.zeros_like(x), z], -1).astype(np.float64) @ sim.camera.rotation
        with np.errstate(divide="ignore", invalid="ignore"):
            u = sim.image_size / 2 + sim.camera.focal_px * axis[..., 0] / axis[..., 2]
            in_view = (z > 0) & (axis[..., 2] > 0) & (u >= 0) & (u < sim.image_size)
        np.testing.assert_array_equal(sim.in_view, in_view)
        close = in_view & (sim.distances < NEAR_COLLISION_M)
        np.testing.assert_array_equal(sim.near_collision, close.any(1).astype(np.uint8))
        dist = np.where(in_view, sim.distances, np.inf).min(1, initial=np.inf)
        np.testing.assert_allclose(sim.min_distance_m, np.where(np.isinf(dist), np.nan, dist))
        assert ((sim.visibility >= 0) & (sim.visibility <= 1)).all()
        boxed = np.isfinite(sim.boxes).all(-1)
        assert (boxed | (sim.visibility == 0)).all()  # visible implies a box
        assert (sim.boxes[boxed] >= 0).all() and (sim.boxes[boxed] <= sim.image_size).all()


def test_near_collision_labels_helper():
    dist = np.array([[0.5, 2.0], [0.5, 2.0], [np.inf, 3.0]])
    view = np.array([[True, True], [False, True], [True, False]])
    labels, closest = near_collision_labels(dist, view)
    np.testing.assert_array_equal(labels, [1, 0, 0])
    np.testing.assert_allclose(closest, [0.5, 2.0, np.nan])


def test_near_collisions_in_some_recordings_not_all():
    world = SyntheticWorld(seed=0, **SMALL)
    counts = [int(world.simulate(i).near_collision.sum()) for i in range(8)]
    assert any(c > 0 for c in counts) and any(c == 0 for c in counts)


def _one_person(offset_m: float, kind: str = "head_on") -> object:
    hall = Hallway(width_m=4.0)
    cam = Camera(image_size=32, x_m=0.0)
    speed = 0.0 if kind == "standing" else 1.2
    person = Pedestrian(
        kind=kind,
        near=False,
        knots_s=(0.0, 20.0),
        knots_x_m=(offset_m,) * 2,
        knots_z_m=(15.0, 15.0 - speed * 20.0),
    )
    return simulate_people(
        hall=hall, camera=cam, platform=Platform(speed_mps=0.8), people=(person,), num_frames=200
    )


@pytest.mark.parametrize("kind", ["head_on", "standing"])
def test_lateral_offset_over_one_metre_never_triggers(kind):
    # Offsets of the person's axis; their shoulders reach at most 0.25 m closer.
    for offset in (1.3, -1.4, 1.6):
        sim = _one_person(offset, kind)
        assert sim.near_collision.sum() == 0
        assert np.nanmin(sim.distances) > NEAR_COLLISION_M
    near = _one_person(0.4, kind)
    assert near.near_collision.sum() > 0
    assert near.in_view[near.near_collision == 1].all()


def test_right_camera_differs_and_labels_are_shared(tmp_path):
    world = SyntheticWorld(seed=2, num_recordings=1, image_size=32, duration_s=3.0)
    sim = world.simulate(0)
    left, right = _frames(world, sim, "left"), _frames(world, sim, "right")
    assert left.shape == right.shape and not np.array_equal(left, right)
    rec = Recording(world.generate(tmp_path / "w", progress=False) / "rec_0000")
    assert rec.cameras == ("left", "right")
    np.testing.assert_array_equal(rec.labels, sim.near_collision)
    mono = SyntheticWorld(seed=2, num_recordings=1, image_size=32, duration_s=3.0, stereo=False)
    rec = Recording(mono.generate(tmp_path / "m", progress=False) / "rec_0000")
    assert rec.cameras == ("left",) and not (rec.path / "right.npy").exists()
    np.testing.assert_array_equal(rec.frames("left", range(12)), left)


def test_generate_writes_complete_recordings_and_reuses_them(tmp_path, monkeypatch):
    monkeypatch.setenv("TTCZOO_HOME", str(tmp_path))
    world = SyntheticWorld(seed=5, num_recordings=2, image_size=32, duration_s=4.0)
    assert world.default_root() == tmp_path / "worlds" / f"synth-{world.cache_key()}"
    root = world.generate(progress=False)
    assert root == world.default_root()
    meta = json.loads((root / "dataset.json").read_text())
    assert meta["cache_key"] == world.cache_key()
    assert meta["recordings"] == ["rec_0000", "rec_0001"]
    for i, name in enumerate(meta["recordings"]):
        rec = Recording(root / name)
        sim = world.simulate(i)
        assert rec.num_frames == 40 and rec.height == rec.width == 32
        np.testing.assert_array_equal(rec.labels, sim.near_collision)
        gt = rec.ground_truth()
        for key in ("positions", "distances", "boxes", "visibility", "in_view"):
            np.testing.assert_array_equal(gt[key], getattr(sim, key))
        assert rec.meta["extra"]["num_people"] == len(sim.people)
        assert "hallway_width_m" in rec.meta["extra"]

    calls = []
    original = SyntheticWorld.render

    def counting(self, sim, camera="left"):
        calls.append((sim.index, camera))
        return original(self, sim, camera)

    monkeypatch.setattr(SyntheticWorld, "render", counting)
    assert world.generate(progress=False) == root
    assert calls == []  # complete: nothing re-rendered
    import shutil

    shutil.rmtree(root / "rec_0001")
    world.generate(progress=False)
    assert calls == [(1, "left"), (1, "right")]  # resumed: only the missing one
    with pytest.raises(ValueError, match="another world"):
        dataclasses.replace(world, seed=6).generate(root, progress=False)
    serial = world.generate(tmp_path / "serial", progress=False, workers=1)
    for name in ("rec_0000", "rec_0001"):
        a, b = Recording(root / name), Recording(serial / name)
        np.testing.assert_array_equal(a.frames("right", range(40)), b.frames("right", range(40)))


def test_failure_mid_generation_leaves_no_complete_folder(tmp_path, monkeypatch):
    world = SyntheticWorld(seed=0, num_recordings=2, image_size=32, duration_s=2.0, stereo=False)
    original = SyntheticWorld.render

    def failing(self, sim, camera="left"):
        for k, frame in enumerate(original(self, sim, camera)):
            if sim.index == 1 and k == 5:
                raise RuntimeError("disk full")
            yield frame

    monkeypatch.setattr(SyntheticWorld, "render", failing)
    with pytest.raises(RuntimeError, match="disk full"):
        world.generate(tmp_path, progress=False, workers=1)  # the patch lives in this process
    assert is_complete_recording(tmp_path / "rec_0000")
    assert not (tmp_path / "dataset.json").exists()
    leftovers = [p for p in tmp_path.iterdir() if p.name != "rec_0000"]
    assert not any(is_complete_recording(p) for p in leftovers)


def test_ego_motion_moves_the_background_without_people():
    world = SyntheticWorld(seed=7, max_people=0, image_size=48, duration_s=2.0)
    sim = world.simulate(0)
    assert len(sim.people) == 0 and sim.near_collision.sum() == 0
    quiet = dataclasses.replace(sim, hallway=dataclasses.replace(sim.hallway, noise_std=0.0))
    frames = _frames(world, quiet, count=4).astype(int)
    assert all(np.abs(frames[k + 1] - frames[k]).mean() > 0.5 for k in range(3))
    # Standing still, the same scene does not change at all: the motion is ego-motion.
    still = dataclasses.replace(quiet, ego_z_m=np.zeros_like(quiet.ego_z_m))
    frames = _frames(world, still, count=4)
    assert all(np.array_equal(frames[0], f) for f in frames[1:])
    renderer = HallwayRenderer(sim.hallway, sim.camera)
    assert np.abs(renderer.background(0.0).astype(int) - renderer.background(0.3)).mean() > 1


def test_cache_key_is_stable_and_covers_fields():
    a, b = SyntheticWorld(), SyntheticWorld()
    assert a.cache_key() == b.cache_key() and len(a.cache_key()) == 12
    keys = {
        a.cache_key(),
        SyntheticWorld(seed=1).cache_key(),
        SyntheticWorld(image_size=64).cache_key(),
        SyntheticWorld(stereo=False).cache_key(),
        SyntheticWorld(platform_speed_mps=(0.3, 1.0)).cache_key(),
    }
    assert len(keys) == 5
    with pytest.raises(ValueError, match="image_size"):
        SyntheticWorld(image_size=4)


def test_visibility_accounts_for_occlusion_and_the_image_border():
    def standing(x: float, z: float) -> Pedestrian:
        return Pedestrian(
            kind="standing",
            near=False,
            knots_s=(0.0, 10.0),
            knots_x_m=(x, x),
            knots_z_m=(z, z),
            facing_rad=3.1,
        )

    people = (standing(0.0, 6.0), standing(0.05, 9.0), standing(2.1, 2.0))
    sim = simulate_people(
        hall=Hallway(width_m=6.0),
        camera=Camera(image_size=48),
        platform=Platform(speed_mps=0.01),
        people=people,
        num_frames=3,
    )
    near, hidden, clipped = sim.visibility[0]
    assert near > 0.95 and hidden < 0.3 and 0 < clipped < 0.9
    assert np.isfinite(sim.boxes[0]).all()
    assert sim.boxes[0, 2, 2] == 48  # the clipped person reaches the right border
    assert not sim.in_view[0, 2]  # their axis is outside the field of view
