import numpy as np
import pytest

from ttczoo.world.motion import RobotMotion, rotation_from_angles, sample_robot_motion


def test_z_is_the_integral_of_the_speed_profile():
    motion = RobotMotion(knots_s=(1.0, 3.0, 5.0), speeds_mps=(1.0, 0.0, 2.0))
    t = np.linspace(-1.0, 8.0, 90001)
    z = motion.z(t)
    assert motion.z(0.0) == pytest.approx(0.0)
    numeric = np.concatenate(
        [[0.0], np.cumsum((motion.speed(t[1:]) + motion.speed(t[:-1])) / 2 * np.diff(t))]
    )
    np.testing.assert_allclose(
        z - z[np.searchsorted(t, 0.0)], numeric - numeric[np.searchsorted(t, 0.0)], atol=1e-6
    )
    # held at 1 m/s before the first knot, then 1 -> 0 over 2 s (1 m), 0 -> 2 over 2 s (2 m)
    assert motion.z(3.0) == pytest.approx(1.0 + 1.0)
    assert motion.z(6.0) == pytest.approx(1.0 + 1.0 + 2.0 + 2.0)


def test_bad_profiles_are_refused():
    with pytest.raises(ValueError, match="increase"):
        RobotMotion(knots_s=(0.0, 0.0), speeds_mps=(1.0, 1.0))
    with pytest.raises(ValueError, match="equal length"):
        RobotMotion(knots_s=(0.0, 1.0), speeds_mps=(1.0,))


def test_sampled_drives_stop_change_speed_and_sway_within_limits():
    stops = 0
    for seed in range(20):
        m = sample_robot_motion(
            np.random.default_rng(seed),
            30.0,
            (0.3, 1.4),
            stop_rate_hz=0.1,
            max_weave_deg=4.0,
            max_jitter_deg=1.0,
        )
        t = np.arange(300) / 10
        v = m.speed(t)
        assert v.min() >= 0 and v.max() <= 1.4 + 1e-9
        stops += bool((v < 1e-6).any())
        yaw, pitch, roll = m.sway_deg(t)
        assert np.abs(yaw).max() <= 4.0 + 1e-9
        assert np.abs(pitch).max() <= 1.0 * 1.4 * np.sqrt(6) + 1e-9
        assert np.abs(np.diff(m.z(t))).min() >= 0  # never backwards
    assert stops >= 5


def test_rotations_are_orthonormal_and_compose_in_order():
    r = rotation_from_angles(np.array([10.0]), np.array([-3.0]), np.array([2.0]))[0]
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    yaw_only = rotation_from_angles(np.array(90.0), np.array(0.0), np.array(0.0))
    # a camera yawed right by 90 degrees looks along the mean camera's +x
    np.testing.assert_allclose(yaw_only @ np.array([0.0, 0.0, 1.0]), [1.0, 0.0, 0.0], atol=1e-12)
