import math

import numpy as np
import pytest

from ttczoo.world import SyntheticWorld, crowd
from ttczoo.world.crowd import plan_walkers, simulate_crowd
from ttczoo.world.motion import RobotMotion
from ttczoo.world.plan import _appearance

ROBOT = RobotMotion(knots_s=(0.0,), speeds_mps=(1.0,))
LOOK = _appearance(np.random.default_rng(0))


def _walk(walkers, duration=12.0, obstacles=()):
    return simulate_crowd(
        np.random.default_rng(1),
        walkers,
        half_width_m=2.5,
        robot_x_m=0.0,
        robot_z=ROBOT.z,
        robot_speed=ROBOT.speed,
        duration_s=duration,
        obstacles=obstacles,
    )


def _closest(person, duration=12.0):
    t = np.arange(0, duration, 0.05)
    xz = person.floor_position(t)
    return np.nanmin(np.hypot(xz[:, 0], xz[:, 1] - ROBOT.z(t)))


def _oncoming(**kw):
    args = dict(
        kind="oncoming",
        near=True,
        spawn_s=0.0,
        x=0.3,
        z=16.0,
        speed=1.3,
        z_dir=-1.0,
        lane_x=0.3,
        look=LOOK,
    )
    return crowd._Walker(**(args | kw))


def test_a_distracted_walker_walks_into_the_robot_and_an_attentive_one_steps_aside():
    (blind,) = _walk([_oncoming(reacts=False)])
    (polite,) = _walk([_oncoming(reacts=True, onset_s=3.0, comfort_m=1.2)])
    assert 0.3 < _closest(blind) < 0.9  # a near collision, but nobody walks through the rig
    assert _closest(polite) > 0.9


def test_stops_hold_the_walker_still():
    (p,) = _walk([_oncoming(stops=[(2.0, 5.0)])])
    xz = p.floor_position(np.array([3.5, 4.9, 6.5]))
    # slowing down with the 0.5 s relaxation time, then standing until 5 s
    assert abs(xz[1, 1] - xz[0, 1]) < 0.05
    assert xz[2, 1] < xz[1, 1] - 0.3


def test_late_entries_are_absent_until_they_appear():
    w = _oncoming(spawn_s=4.0)
    w.x, w.z = 2.5, 8.0
    (p,) = _walk([w])
    assert p.since_s == pytest.approx(4.0)
    assert np.isnan(p.floor_position(3.9)).all()
    assert not np.isnan(p.floor_position(4.05)).any()


def test_companions_walk_abreast():
    lead = _oncoming(reacts=False)
    mate = _oncoming(reacts=False, leader=0)
    mate.dx = 0.75
    a, b = _walk([lead, mate])
    t = np.arange(2.0, 8.0, 0.5)
    pa, pb = a.floor_position(t), b.floor_position(t)
    ok = ~np.isnan(pa[:, 0]) & ~np.isnan(pb[:, 0])
    np.testing.assert_allclose(pb[ok, 0] - pa[ok, 0], 0.75, atol=0.15)
    np.testing.assert_allclose(pb[ok, 1] - pa[ok, 1], 0.0, atol=0.3)


def test_nobody_walks_through_an_obstacle():
    w = _oncoming(reacts=False)
    w.x = w.lane_x = 0.0
    (p,) = _walk([w], obstacles=[(0.0, 10.0, 0.5, 0.5)])
    xz = p.floor_position(np.arange(0, 12, 0.05))
    inside = (np.abs(xz[:, 0]) < 0.5 - 1e-6) & (np.abs(xz[:, 1] - 10.0) < 0.5 - 1e-6)
    assert not inside.any()


def test_planned_paces_follow_the_published_walking_speed():
    params = SyntheticWorld(
        duration_s=200.0,
        encounter_rate_hz=2.0,
        react_p=0.5,
        stop_p=0.0,
        turn_p=0.0,
        group_p=0.0,
        late_entry_p=0.0,
        max_people=1000,
    )
    walkers = plan_walkers(
        np.random.default_rng(3),
        params,
        half_width_m=3.0,
        robot_x_m=0.0,
        robot_z=ROBOT.z,
        robot_speed=ROBOT.speed,
        openings=[],
        hideouts=[],
        appearance=_appearance,
    )
    paces = np.array([w.speed for w in walkers if w.kind == "oncoming"])
    assert len(paces) > 100
    assert abs(paces.mean() - crowd.WALK_SPEED_MPS[0]) < 0.08
    assert abs(paces.std() - crowd.WALK_SPEED_MPS[1]) < 0.08
    offsets = np.array([abs(w.lane_x) for w in walkers if w.kind == "oncoming"])
    assert offsets.min() < 0.2 and offsets.max() > 1.8  # spread over the whole 0-2 m band
    assert all(math.isfinite(w.z) for w in walkers)
