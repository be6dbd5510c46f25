"""Rendering of the hallway: the background moves with the platform, not on its own."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ttczoo.world import SyntheticWorld
from ttczoo.world.render import HallwayRenderer


def _frames(world: SyntheticWorld, sim, count: int) -> np.ndarray:
    frames = []
    for k, frame in enumerate(world.render(sim)):
        frames.append(frame)
        if k + 1 == count:
            break
    return np.stack(frames)


@pytest.mark.parametrize(
    "world",
    [
        SyntheticWorld(seed=7, max_people=0, image_size=48, duration_s=2.0, version=2),
        # version 3 with a steady camera and no imaging effects: only the platform moves
        SyntheticWorld(
            seed=7,
            max_people=0,
            image_size=48,
            duration_s=2.0,
            imaging=False,
            heading_weave_deg=0.0,
            floor_jitter_deg=0.0,
            obstacle_p=0.0,
        ),
    ],
    ids=["v2", "v3"],
)
def test_ego_motion_moves_the_background_without_people(world):
    sim = world.simulate(0)
    assert len(sim.people) == 0 and sim.near_collision.sum() == 0
    quiet = dataclasses.replace(sim, hallway=dataclasses.replace(sim.hallway, noise_std=0.0))
    frames = _frames(world, quiet, 4).astype(int)
    assert all(np.abs(frames[k + 1] - frames[k]).mean() > 0.5 for k in range(3))
    # Standing still, the same scene does not change at all: the motion is ego-motion.
    still = dataclasses.replace(quiet, ego_z_m=np.zeros_like(quiet.ego_z_m))
    frames = _frames(world, still, 4)
    assert all(np.array_equal(frames[0], f) for f in frames[1:])
    renderer = HallwayRenderer(sim.hallway, sim.camera)
    assert np.abs(renderer.background(0.0).astype(int) - renderer.background(0.3)).mean() > 1


def test_frames_are_rgb_uint8_at_the_image_size():
    world = SyntheticWorld(seed=3, image_size=16, duration_s=1.0)
    frames = _frames(world, world.simulate(0), 10)
    assert frames.shape == (10, 16, 16, 3) and frames.dtype == np.uint8
    assert frames.std() > 5  # a textured hallway, not a flat fill
