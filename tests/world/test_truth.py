"""Ground truth of the synthetic world: distances, in-view flags, visibility and the label rule."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ttczoo.world import SyntheticWorld
from ttczoo.world.people import Pedestrian
from ttczoo.world.scene import Camera, Hallway, Platform
from ttczoo.world.truth import (
    NEAR_COLLISION_M,
    STEREO_BASELINE_M,
    near_collision_labels,
    simulate_people,
)


def _in_view(sim) -> np.ndarray:
    """The in-view rule, recomputed: the axis at camera height ahead and inside the image."""
    x, z = sim.positions[..., 0], sim.positions[..., 2]
    axis = np.stack([x, np.zeros_like(x), z], -1).astype(np.float64) @ sim.camera.rotation
    size, f = sim.image_size, sim.camera.focal_px
    if sim.rotations is None:
        with np.errstate(divide="ignore", invalid="ignore"):
            u = size / 2 + f * axis[..., 0] / axis[..., 2]
        return (z > 0) & (axis[..., 2] > 0) & (u >= 0) & (u < size)
    # Version 3: into the swayed camera, then OpenCV's own projection with the lens's k1.
    swayed = np.einsum("fpi,fij->fpj", axis, sim.rotations)
    K = np.array([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1.0]])
    dist = np.array([sim.lens_k1, 0, 0, 0, 0])
    pts = (swayed * [1, -1, 1]).reshape(-1, 3)  # OpenCV axes: y down
    ahead = np.nan_to_num(pts[:, 2], nan=-1) > 0
    u = np.full(len(pts), np.nan)
    uv, _ = cv2.projectPoints(np.nan_to_num(pts[ahead]), np.zeros(3), np.zeros(3), K, dist)
    u[ahead] = uv[:, 0, 0]
    u = u.reshape(z.shape)
    # Beyond r^2 = -1/(3 k1) OpenCV's one-term barrel folds points back into the image; the
    # world's lens keeps them outside (they are more than 60 degrees off the axis).
    with np.errstate(divide="ignore", invalid="ignore"):
        r2 = (swayed[..., 0] ** 2 + swayed[..., 1] ** 2) / swayed[..., 2] ** 2
    folded = (r2 > -1 / (3 * sim.lens_k1)) if sim.lens_k1 < 0 else np.zeros_like(r2, bool)
    return (z > 0) & (swayed[..., 2] > 0) & (u >= 0) & (u < size) & ~folded


@pytest.mark.parametrize("version", [2, 3])
def test_labels_follow_the_rule(version):
    world = SyntheticWorld(
        seed=1,
        image_size=32,
        duration_s=20.0,
        version=version,
        max_people=5 if version == 2 else 20,
    )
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
        in_view = _in_view(sim) & seen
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
    labels, _ = near_collision_labels(dist, view, threshold_m=2.5)
    np.testing.assert_array_equal(labels, [1, 1, 0])
    empty, none = near_collision_labels(np.zeros((3, 0)), np.zeros((3, 0), bool))
    assert empty.tolist() == [0, 0, 0] and np.isnan(none).all()


def _one_person(offset_m: float, kind: str = "head_on"):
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


def test_ground_truth_arrays_and_summary_describe_the_recording():
    sim = SyntheticWorld(seed=4, image_size=16, duration_s=3.0).simulate(2)
    gt = sim.ground_truth()
    for key in ("positions", "distances", "boxes", "visibility", "in_view", "near_collision"):
        np.testing.assert_array_equal(gt[key], getattr(sim, key))
        assert len(gt[key]) == sim.num_frames == 30
    assert gt["person_height_m"].shape == (len(sim.people),)
    summary = sim.summary()
    assert summary["num_people"] == len(sim.people) and "hallway_width_m" in summary
    assert summary["near_collision_frames"] == int(sim.near_collision.sum())
    assert sim.times_s[1] == pytest.approx(0.1) and sim.camera_for("left") == sim.camera
    assert sim.camera_for("right").baseline_m == pytest.approx(STEREO_BASELINE_M)
    with pytest.raises(ValueError, match="camera must be 'left' or 'right'"):
        sim.camera_for("middle")
