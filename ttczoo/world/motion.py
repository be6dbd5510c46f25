"""How the robot moves in world version 3: speed changes, stops, and a camera that sways.

The platform drives along the hallway (+z) with a piecewise-linear speed profile (cruise
speeds that change, stops, accelerations limited like a mobile base's); its camera rotates
about its optical centre with a slow heading weave (steering) and fast pitch/roll jitter from
the floor, stronger the faster it drives. Rotations about the optical centre are exact image
homographies, so the renderer draws the scene with the camera's mean pose and warps each frame
(``lens.FrameWarp``); the path stays along the hallway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["RobotMotion", "sample_robot_motion", "rotation_from_angles"]


def rotation_from_angles(
    yaw_deg: np.ndarray, pitch_deg: np.ndarray, roll_deg: np.ndarray
) -> np.ndarray:
    """(..., 3, 3) rotations of the camera frame: yaw about y, then pitch about x, then roll
    about z (camera axes x right, y up, z forward); maps jittered-camera to mean-camera axes."""
    y, p, r = (np.radians(np.asarray(a, np.float64)) for a in (yaw_deg, pitch_deg, roll_deg))
    cy, sy, cp, sp, cr, sr = np.cos(y), np.sin(y), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    one, zero = np.ones_like(y), np.zeros_like(y)
    r_yaw = np.stack(
        [
            np.stack([cy, zero, sy], -1),
            np.stack([zero, one, zero], -1),
            np.stack([-sy, zero, cy], -1),
        ],
        -2,
    )
    r_pitch = np.stack(
        [
            np.stack([one, zero, zero], -1),
            np.stack([zero, cp, sp], -1),
            np.stack([zero, -sp, cp], -1),
        ],
        -2,
    )
    r_roll = np.stack(
        [
            np.stack([cr, -sr, zero], -1),
            np.stack([sr, cr, zero], -1),
            np.stack([zero, zero, one], -1),
        ],
        -2,
    )
    return r_yaw @ r_pitch @ r_roll


@dataclass(frozen=True)
class RobotMotion:
    """The platform's speed profile and its camera's sway over one recording.

    Args:
        knots_s, speeds_mps: Speed profile, linear between knots and held outside them.
        weave_deg, weave_period_s, weave_phase: Heading weave, a sum of slow sinusoids.
        jitter_deg: Pitch and roll jitter amplitude at 1 m/s (scales with speed).
        jitter_hz, jitter_phase: Frequencies (per sinusoid) and phases of pitch (row 0) and
            roll (row 1) jitter.
    """

    knots_s: tuple[float, ...] = (0.0,)
    speeds_mps: tuple[float, ...] = (0.8,)
    weave_deg: tuple[float, ...] = ()
    weave_period_s: tuple[float, ...] = ()
    weave_phase: tuple[float, ...] = ()
    jitter_deg: tuple[float, float] = (0.0, 0.0)
    jitter_hz: tuple[float, ...] = ()
    jitter_phase: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())

    def __post_init__(self) -> None:
        if len(self.knots_s) != len(self.speeds_mps) or not self.knots_s:
            raise ValueError("knots_s and speeds_mps must be non-empty and of equal length")
        if np.any(np.diff(self.knots_s) <= 0) or min(self.speeds_mps) < 0:
            raise ValueError("knots_s must increase and speeds_mps be >= 0")

    @property
    def speed_mps(self) -> float:
        """Mean speed over the knots' span (for summaries)."""
        if len(self.knots_s) == 1:
            return float(self.speeds_mps[0])
        span = self.knots_s[-1] - self.knots_s[0]
        return float(np.trapezoid(self.speeds_mps, self.knots_s) / span)

    def speed(self, t_s: np.ndarray | float) -> np.ndarray:
        return np.interp(np.asarray(t_s, np.float64), self.knots_s, self.speeds_mps)

    def z(self, t_s: np.ndarray | float) -> np.ndarray:
        """Distance travelled since t = 0: the exact integral of the piecewise-linear speed."""
        t = np.asarray(t_s, np.float64)
        return self._from_first_knot(t) - self._from_first_knot(np.zeros(()))

    def _from_first_knot(self, t: np.ndarray) -> np.ndarray:
        ks, vs = np.asarray(self.knots_s), np.asarray(self.speeds_mps, np.float64)
        slope = np.r_[np.diff(vs) / np.diff(ks), 0.0]  # the speed is held after the last knot
        area = np.r_[0.0, np.cumsum(np.diff(ks) * (vs[1:] + vs[:-1]) / 2)]
        seg = np.clip(np.searchsorted(ks, t, side="right") - 1, 0, len(ks) - 1)
        dt = np.maximum(t - ks[seg], 0.0)
        before = np.minimum(t - ks[0], 0.0) * vs[0]  # held at the first speed before it
        return area[seg] + vs[seg] * dt + 0.5 * slope[seg] * dt**2 + before

    def sway_deg(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(yaw, pitch, roll) in degrees at times ``t_s``, relative to the camera's mean pose."""
        t = np.asarray(t_s, np.float64)
        yaw = np.zeros_like(t)
        for a, period, phi in zip(self.weave_deg, self.weave_period_s, self.weave_phase):
            yaw += a * np.sin(2 * np.pi * t / period + phi)
        shake = np.minimum(self.speed(t), 1.5)
        pitch_roll = []
        for amp, phases in zip(self.jitter_deg, self.jitter_phase):
            wave = np.zeros_like(t)
            for hz, phi in zip(self.jitter_hz, phases):
                wave += np.sin(2 * np.pi * hz * t + phi)
            norm = math.sqrt(max(len(self.jitter_hz), 1) / 2)
            pitch_roll.append(amp * shake * wave / norm)
        return yaw, pitch_roll[0], pitch_roll[1]

    def camera_rotations(self, t_s: np.ndarray) -> np.ndarray:
        """(F, 3, 3) jittered-camera to mean-camera rotations."""
        return rotation_from_angles(*self.sway_deg(t_s))


def sample_robot_motion(
    rng: np.random.Generator,
    duration_s: float,
    speed_mps: tuple[float, float],
    *,
    stop_rate_hz: float,
    max_weave_deg: float,
    max_jitter_deg: float,
) -> RobotMotion:
    """A domain-randomised drive: cruise speeds redrawn every few seconds, stops, sway.

    Accelerations of 0.3-1.0 m/s^2 are what a mobile base or a pushed cart does gently.
    """
    lo, hi = speed_mps
    accel = rng.uniform(0.3, 1.0)
    t, v = 0.0, rng.uniform(lo, hi)
    knots, speeds = [0.0], [v]
    while t < duration_s:
        if rng.random() < 1 - math.exp(-stop_rate_hz * 6.0):  # a stop in the next stretch
            hold = rng.uniform(0.5, 4.0)
            t_stop = t + rng.uniform(1.0, 6.0)
            knots += [t_stop, t_stop + v / accel, t_stop + v / accel + hold]
            speeds += [v, 0.0, 0.0]
            t, v = knots[-1], 0.0
        new = rng.uniform(lo, hi) if rng.random() < 0.8 else v
        ramp = abs(new - v) / accel
        cruise = rng.uniform(2.0, 8.0)
        knots += [t + ramp, t + ramp + cruise]
        speeds += [new, new]
        t, v = knots[-1], new
    # Knots must strictly increase (a zero-length ramp repeats a time).
    ks, vs = [knots[0]], [speeds[0]]
    for k, s in zip(knots[1:], speeds[1:]):
        if k > ks[-1] + 1e-6:
            ks.append(k)
            vs.append(s)
    num_weave = 2
    jitter_hz = tuple(float(v) for v in rng.uniform(0.8, 4.0, 3))
    return RobotMotion(
        knots_s=tuple(ks),
        speeds_mps=tuple(float(s) for s in vs),
        weave_deg=tuple(float(v) for v in rng.uniform(0, max_weave_deg / num_weave, num_weave)),
        weave_period_s=tuple(float(v) for v in rng.uniform(3.0, 12.0, num_weave)),
        weave_phase=tuple(float(v) for v in rng.uniform(0, 2 * math.pi, num_weave)),
        jitter_deg=tuple(float(v) for v in rng.uniform(0.0, max_jitter_deg, 2)),
        jitter_hz=jitter_hz,
        jitter_phase=tuple(
            tuple(float(v) for v in rng.uniform(0, 2 * math.pi, 3)) for _ in range(2)
        ),
    )
