"""Simulated spinning LIDAR for the synthetic world (16 beams, like the near-collision rig's).

The sensor is rigidly mounted on the camera through a LIDAR->camera extrinsic ``E`` (3x4, the
camera in OpenCV axes: x right, y down, z forward), so its pose follows the world camera's yaw,
pitch and height. Every ray is traced against the hallway (floor, ceiling, two walls) and the
people's bodies (vertical elliptic cylinders: legs and torso, then the head), nearest hit wins:

    rings (16 elevations) x azimuths (360 deg) ──rotate──► world rays from the LIDAR origin
    per frame: t = min(planes, bodies) ──+ noise, <= max range──► (M, 4) x y z ring, LIDAR frame

The hallway is invariant along z and the platform only translates, so the plane hits are traced
once per recording; a frame only adds the ray-ellipse tests of the people present.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ttczoo.world.people import Pedestrian
from ttczoo.world.scene import Camera, Hallway

__all__ = ["Lidar", "BodyShape", "body_shapes", "lidar_pose", "scan_frames", "surface_distance"]

#: Camera frame of the world (x right, y up, z forward) -> OpenCV camera frame (y down).
_FLIP_Y = np.diag([1.0, -1.0, 1.0])


@dataclass(frozen=True)
class Lidar:
    """A spinning multi-beam LIDAR.

    Args:
        elevations_deg: Elevation of each ring (default 16 rings, -15 ... 15 deg, 2 deg apart).
        azimuth_step_deg: Horizontal angle between two firings of a ring.
        range_noise_m: Standard deviation of the Gaussian range noise.
        max_range_m: Returns beyond this are dropped.
        min_range_m: Returns nearer than this are dropped (the sensor's blind zone).
    """

    elevations_deg: tuple[float, ...] = tuple(float(e) for e in range(-15, 16, 2))
    azimuth_step_deg: float = 0.3
    range_noise_m: float = 0.015
    max_range_m: float = 100.0
    min_range_m: float = 0.1

    @property
    def num_rings(self) -> int:
        return len(self.elevations_deg)

    @cached_property
    def directions(self) -> np.ndarray:
        """(R, A, 3) unit ray directions in the LIDAR frame (x forward, y left, z up)."""
        elev = np.radians(np.asarray(self.elevations_deg, np.float64))[:, None]
        azim = np.radians(np.arange(0.0, 360.0, self.azimuth_step_deg))[None, :]
        return np.stack(
            np.broadcast_arrays(
                np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)
            ),
            -1,
        )

    def params(self) -> dict:
        """The fields as JSON-ready values."""
        return {
            "elevations_deg": list(self.elevations_deg),
            "azimuth_step_deg": self.azimuth_step_deg,
            "range_noise_m": self.range_noise_m,
            "max_range_m": self.max_range_m,
            "min_range_m": self.min_range_m,
        }


def lidar_pose(
    camera: Camera, extrinsic: np.ndarray, sway: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Pose of a LIDAR mounted on ``camera`` through the LIDAR->camera ``extrinsic`` (3, 4).

    ``sway`` (3, 3): the camera's rotation away from its mean pose at this frame (world
    version 3; the rig is rigid, so the LIDAR sways with it).

    Returns:
        ``origin (3,)`` in world coordinates with the platform at z = 0, and ``rotation (3, 3)``
        taking LIDAR-frame vectors to world vectors.
    """
    e = np.asarray(extrinsic, np.float64)
    r_e, t_e = e[:, :3], e[:, 3]
    rotation = camera.rotation if sway is None else camera.rotation @ sway
    to_world = rotation @ _FLIP_Y  # OpenCV camera axes -> world axes
    # p_cv = R_E p_L + t_E; the LIDAR origin (p_L = 0) sits at p_cv = t_E.
    return camera.offset + to_world @ t_e, to_world @ r_e


@dataclass(frozen=True)
class BodyShape:
    """A person's body as two stacked vertical elliptic cylinders, per frame.

    Attributes:
        centre: (F, 2) world (x, z) of the vertical axis; NaN once the person has left.
        heading: (F,) walking direction (0 = +z); the ellipses' depth axis.
        semi_axes: (2, 2) (across, front-to-back) half sizes of the body and of the head.
        spans: (2, 2) (bottom, top) heights of the body and of the head.
    """

    centre: np.ndarray
    heading: np.ndarray
    semi_axes: np.ndarray
    spans: np.ndarray


def body_shapes(person: Pedestrian, t_s: np.ndarray) -> BodyShape:
    """The LIDAR's view of ``person``: sizes match the rendered silhouette (``body_track``).

    Legs and torso are one cylinder as wide as the shoulders and as deep as the chest, from the
    floor to the neck; the head is the rendered head ellipse, from the neck to the top.
    """
    ps = person.poses(t_s)
    hs, h = person.height_m / 1.75, person.height_m
    centre = np.stack([ps["x"], ps["z"]], -1)
    centre[~ps["present"]] = np.nan
    semi = np.array([[person.shoulder_m / 2, person.depth_m / 2], [0.155 * hs / 2, 0.19 * hs / 2]])
    spans = np.array([[0.0, 0.86 * h], [0.86 * h, h]])
    return BodyShape(centre, ps["heading"], semi, spans)


def surface_distance(body: BodyShape, sensor_xz: np.ndarray, samples: int = 256) -> np.ndarray:
    """(F,) horizontal distance from ``sensor_xz`` (F, 2) to ``body``'s visible trunk surface.

    The paper's measure made exact: the median horizontal range of the surface points a spinning
    sensor there would hit (rays spread evenly in azimuth across the silhouette, no noise, no
    occlusion). NaN while the person is absent; 0 with the sensor inside the body.
    """
    a, b = body.semi_axes[0]
    rel = np.asarray(sensor_xz, np.float64) - body.centre  # sensor in the body's frame (x, z)
    h = body.heading
    side, fwd = np.stack([np.cos(h), -np.sin(h)], -1), np.stack([np.sin(h), np.cos(h)], -1)
    u0, w0 = (rel * side).sum(-1) / a, (rel * fwd).sum(-1) / b
    dist = np.hypot(rel[:, 0], rel[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        half = np.arcsin(np.clip(max(a, b) / dist, 0.0, 1.0))
    towards = np.arctan2(-rel[:, 0], -rel[:, 1])  # azimuth of the axis (0 = +z, towards +x)
    phi = towards[:, None] + half[:, None] * np.linspace(-1.0, 1.0, samples)[None]
    dx, dz = np.sin(phi), np.cos(phi)
    du = (dx * side[:, :1] + dz * side[:, 1:]) / a
    dw = (dx * fwd[:, :1] + dz * fwd[:, 1:]) / b
    qa, qb = du * du + dw * dw, u0[:, None] * du + w0[:, None] * dw
    qc = (u0 * u0 + w0 * w0 - 1.0)[:, None]
    disc = qb * qb - qa * qc
    with np.errstate(invalid="ignore"):
        t = (-qb - np.sqrt(disc)) / qa  # unit horizontal directions: t is the horizontal range
    t = np.where((disc >= 0) & (t > 0), t, np.nan)
    out = np.full(len(rel), np.nan)
    seen = np.isfinite(t).any(1)
    out[seen] = np.nanmedian(t[seen], axis=1)
    out[np.isfinite(qc[:, 0]) & (qc[:, 0] <= 0)] = 0.0  # inside the ellipse
    return out


class _Tracer:
    """Ray tracing of one recording: fixed rays, static planes, moving bodies."""

    def __init__(
        self,
        lidar: Lidar,
        hall: Hallway,
        camera: Camera,
        extrinsic: np.ndarray,
        sway: np.ndarray | None = None,
    ):
        self.lidar = lidar
        self.origin, self.rotation = lidar_pose(camera, extrinsic, sway)
        dirs_l = lidar.directions.reshape(-1, 3)
        self.dirs_l = dirs_l
        self.ring = np.repeat(np.arange(lidar.num_rings), lidar.directions.shape[1])
        d = dirs_l @ self.rotation.T  # world directions
        self.d = d
        o, w2 = self.origin, hall.width_m / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            ts = np.stack(
                [
                    np.where(d[:, 1] < 0, -o[1] / d[:, 1], np.inf),
                    np.where(d[:, 1] > 0, (hall.ceiling_m - o[1]) / d[:, 1], np.inf),
                    np.where(d[:, 0] < 0, (-w2 - o[0]) / d[:, 0], np.inf),
                    np.where(d[:, 0] > 0, (w2 - o[0]) / d[:, 0], np.inf),
                ],
                1,
            )
        self.t_planes = ts.min(1)  # the hallway does not change along z

    def trace(
        self, platform_z: float, bodies: list[BodyShape], k: int, obstacles: tuple = ()
    ) -> np.ndarray:
        """(N,) distance along each ray to the nearest hit at frame ``k`` (inf: none)."""
        t = self.t_planes.copy()
        o = self.origin + np.array([0.0, 0.0, platform_z])
        for box in obstacles:  # slab test against the box's three pairs of faces
            lo = np.array([box.x_m - box.width_m / 2, 0.0, box.z_m - box.depth_m / 2])
            hi = np.array([box.x_m + box.width_m / 2, box.height_m, box.z_m + box.depth_m / 2])
            with np.errstate(divide="ignore", invalid="ignore"):
                t0, t1 = (lo - o) / self.d, (hi - o) / self.d
            t_in = np.nanmax(np.minimum(t0, t1), 1)
            t_out = np.nanmin(np.maximum(t0, t1), 1)
            hit = (t_in <= t_out) & (t_in > 0) & (t_in < t)
            t = np.where(hit, t_in, t)
        dx, dy, dz = self.d[:, 0], self.d[:, 1], self.d[:, 2]
        for body in bodies:
            cx, cz = body.centre[k]
            if not np.isfinite(cx):
                continue
            side = np.array([np.cos(body.heading[k]), -np.sin(body.heading[k])])  # (x, z)
            fwd = np.array([np.sin(body.heading[k]), np.cos(body.heading[k])])
            ox, oz = o[0] - cx, o[2] - cz
            for (a, b), (y0, y1) in zip(body.semi_axes, body.spans):
                u0, w0 = (ox * side[0] + oz * side[1]) / a, (ox * fwd[0] + oz * fwd[1]) / b
                du, dw = (dx * side[0] + dz * side[1]) / a, (dx * fwd[0] + dz * fwd[1]) / b
                qa = du * du + dw * dw
                qb = u0 * du + w0 * dw
                qc = u0 * u0 + w0 * w0 - 1.0
                disc = qb * qb - qa * qc
                hit = (disc >= 0) & (qa > 1e-12)
                with np.errstate(divide="ignore", invalid="ignore"):
                    root = np.sqrt(np.where(hit, disc, 0.0))
                    near = (-qb - root) / qa
                    t_hit = np.where(near > 0, near, (-qb + root) / qa)
                y = o[1] + t_hit * dy
                hit &= (t_hit > 0) & (y >= y0) & (y <= y1) & (t_hit < t)
                t = np.where(hit, t_hit, t)
        return t


def scan_frames(
    lidar: Lidar,
    hall: Hallway,
    camera: Camera,
    extrinsic: np.ndarray,
    people: tuple[Pedestrian, ...],
    times_s: np.ndarray,
    ego_z_m: np.ndarray,
    rng: np.random.Generator,
    rotations: np.ndarray | None = None,
    obstacles: tuple = (),
) -> Iterator[np.ndarray]:
    """Yield one cloud per frame: ``(M, 4) float32`` columns x, y, z (LIDAR frame), ring.

    ``rotations`` (F, 3, 3): the camera's sway per frame (world version 3), which the LIDAR
    shares; the hallway's planes are then traced per frame. ``obstacles``: boxes
    (``obstacles.Obstacle``) the beams hit as well.
    """
    tracer = _Tracer(lidar, hall, camera, extrinsic)
    bodies = [body_shapes(p, times_s) for p in people]
    for k in range(len(times_s)):
        if rotations is not None:
            tracer = _Tracer(lidar, hall, camera, extrinsic, rotations[k])
        t = tracer.trace(float(ego_z_m[k]), bodies, k, obstacles)
        r = t + rng.normal(0.0, lidar.range_noise_m, t.shape)
        keep = np.isfinite(t) & (r >= lidar.min_range_m) & (r <= lidar.max_range_m)
        pts = tracer.dirs_l[keep] * r[keep, None]
        yield np.concatenate([pts, tracer.ring[keep, None]], 1).astype(np.float32)
