"""Scenario planning: near collisions are planned a horizon apart, by the people meant to."""

from __future__ import annotations

import numpy as np
import pytest

from ttczoo.world import SyntheticWorld
from ttczoo.world.truth import NEAR_COLLISION_M


def _runs(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames where runs of positive labels start, and where they end (last positive)."""
    edges = np.diff(np.r_[0, labels.astype(int), 0])
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1


@pytest.mark.parametrize("horizon_s", [3.0, 6.0])
def test_near_collisions_come_a_horizon_apart_and_a_horizon_after_the_start(horizon_s):
    world = SyntheticWorld(seed=1, image_size=16, duration_s=15.0, horizon_s=horizon_s, version=2)
    onsets = 0
    for index in range(8):
        sim = world.simulate(index)
        starts, ends = _runs(sim.near_collision)
        onsets += len(starts)
        if len(starts):
            assert starts[0] / world.fps >= horizon_s, (index, starts)
        gaps = (starts[1:] - ends[:-1]) / world.fps
        assert (gaps >= horizon_s).all(), (index, gaps)
    assert onsets >= 6  # the planner does place near collisions


def test_only_people_planned_near_trigger_a_label():
    world = SyntheticWorld(seed=2, image_size=16, duration_s=15.0, version=2)
    for index in range(6):
        sim = world.simulate(index)
        near = np.array([p.near for p in sim.people], dtype=bool)
        close = sim.in_view & (sim.distances < NEAR_COLLISION_M)
        assert not close[:, ~near].any(), index
        assert (close[:, near].any(1) == sim.near_collision.astype(bool)).all()
