"""Scenario planning for the synthetic world: the hallway, the rig, and who walks where.

Near collisions are planned, not left to chance: each recording picks a few event times at
least one horizon apart (and one horizon after the start), then places a person so that they
come within 1 m of the platform at that time, in view. Every other person passes at least
``FAR_OFFSET_M`` to the side or walks away, so they never trigger a label. This keeps the
time-to-collision targets evenly spread over the horizon, and the person who will come close is
in the hallway from the start (far away, waiting at a wall, or walking ahead).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from ttczoo.world.people import Pedestrian
from ttczoo.world.scene import Camera, Hallway, Platform

__all__ = ["FAR_OFFSET_M", "NEAR_OFFSET_M", "WorldParams", "sample_people", "sample_scene"]


class WorldParams(Protocol):
    """What planning reads of a world (a :class:`~ttczoo.world.SyntheticWorld`)."""

    image_size: int
    duration_s: float
    horizon_s: float
    max_people: int
    platform_speed_mps: tuple[float, float]
    walking_speed_mps: tuple[float, float]
    hallway_width_m: tuple[float, float]


#: People walk at least this far from the walls.
WALL_MARGIN_M = 0.3
#: Lateral offset of people who must not trigger a label: in view, a person is at most about
#: 0.75 m to the side when 1 m away (91 degree field of view, small yaw), so 0.9 m is safe.
FAR_OFFSET_M = 0.9
#: Lateral offsets of planned near collisions.
NEAR_OFFSET_M = (0.15, 0.55)
_NEAR_KINDS = ("head_on", "standing", "same_direction", "crossing")
_NEAR_P = (0.4, 0.2, 0.25, 0.15)
_OTHER_KINDS = ("walking_away", "head_on", "standing", "same_direction", "crossing")
_OTHER_P = (0.25, 0.25, 0.2, 0.15, 0.15)

_SKIN = [
    (0.95, 0.8, 0.7),
    (0.87, 0.68, 0.55),
    (0.75, 0.55, 0.4),
    (0.55, 0.38, 0.26),
    (0.4, 0.27, 0.18),
    (0.3, 0.2, 0.14),
]
_HAIR = [
    (0.08, 0.06, 0.05),
    (0.25, 0.16, 0.1),
    (0.5, 0.35, 0.2),
    (0.75, 0.62, 0.4),
    (0.6, 0.6, 0.6),
    (0.2, 0.2, 0.2),
]
_TROUSERS = [
    (0.15, 0.18, 0.3),
    (0.08, 0.08, 0.09),
    (0.4, 0.35, 0.28),
    (0.3, 0.3, 0.32),
    (0.6, 0.55, 0.45),
    (0.25, 0.15, 0.1),
]
_SHOES = [(0.05, 0.05, 0.05), (0.85, 0.85, 0.85), (0.3, 0.2, 0.12), (0.15, 0.15, 0.2)]


def sample_scene(rng: np.random.Generator, world: WorldParams) -> tuple[Hallway, Camera, Platform]:
    """Hallway, left camera and platform motion of one recording."""
    width = rng.uniform(*world.hallway_width_m)
    hall = Hallway(
        width_m=width,
        ceiling_m=rng.uniform(2.5, 3.2),
        floor_style=str(rng.choice(["tiles", "planks", "vinyl"])),
        wall_style=str(rng.choice(["plain", "two_tone", "panels", "stripe"])),
        num_lights=int(rng.integers(8, 14)),
        light_rows=2 if width > 3.5 and rng.random() < 0.5 else 1,
        ambient=rng.uniform(0.3, 0.65),
        exposure=rng.uniform(0.65, 1.25),
        tint=tuple(float(v) for v in 1 + rng.uniform(-0.08, 0.08, 3)),
        fog_m=rng.uniform(40.0, 90.0),
        vignette=rng.uniform(0.1, 0.35),
        noise_std=rng.uniform(1.0, 4.0),
        texture_seed=int(rng.integers(2**31)),
    )
    # Keep the rig far enough from the walls that people can pass on both sides.
    reach = max(0.0, width / 2 - FAR_OFFSET_M) * 0.7
    cam = Camera(
        image_size=world.image_size,
        height_m=rng.uniform(0.75, 0.85),
        x_m=rng.uniform(-reach, reach),
        yaw_deg=rng.uniform(-3.0, 3.0),
        pitch_deg=rng.uniform(-5.0, 1.0),
    )
    platform = Platform(
        speed_mps=rng.uniform(*world.platform_speed_mps),
        wobble=tuple(float(v) for v in rng.uniform(0.0, 0.08, 2)),
        wobble_period_s=tuple(float(v) for v in rng.uniform(4.0, 15.0, 2)),
        wobble_phase=tuple(float(v) for v in rng.uniform(0.0, 2 * math.pi, 2)),
    )
    return hall, cam, platform


def _appearance(rng: np.random.Generator) -> dict:
    height = rng.uniform(1.5, 1.95)
    hs = height / 1.75
    shirt = rng.uniform(0.05, 0.95, 3)
    shirt = shirt * rng.uniform(0.3, 1.0) + shirt.mean() * rng.uniform(0.0, 0.7)  # vivid..muted

    def pick(table: list) -> tuple[float, float, float]:
        c = np.asarray(table[rng.integers(len(table))]) * rng.uniform(0.9, 1.1, 3)
        return tuple(float(v) for v in np.clip(c, 0, 1))

    skin = pick(_SKIN)
    return {
        "height_m": height,
        "shoulder_m": rng.uniform(0.36, 0.5) * hs,
        "depth_m": rng.uniform(0.2, 0.3) * hs,
        "step_m": 0.38 * height * rng.uniform(0.9, 1.1),
        "gait_phase": rng.uniform(0, 2 * math.pi),
        "shirt": tuple(float(v) for v in np.clip(shirt, 0, 1)),
        "trousers": pick(_TROUSERS),
        "skin": skin,
        "hair": pick(_HAIR) if rng.random() < 0.9 else tuple(0.8 * v for v in skin),
        "shoes": pick(_SHOES),
    }


def _lane(
    rng: np.random.Generator, hall: Hallway, cam: Camera, lo: float, hi: float
) -> float | None:
    """A world x whose offset from the camera is in [lo, hi], inside the walls (None if none)."""
    wall = hall.width_m / 2 - WALL_MARGIN_M
    spans = []
    for sgn in (-1.0, 1.0):
        a, b = sorted((cam.x_m + sgn * lo, cam.x_m + sgn * hi))
        a, b = max(a, -wall), min(b, wall)
        if b >= a:
            spans.append((a, b))
    if not spans:
        return None
    lengths = np.array([b - a for a, b in spans]) + 1e-6
    a, b = spans[rng.choice(len(spans), p=lengths / lengths.sum())]
    return float(rng.uniform(a, b))


def _straight(
    kind: str, near: bool, x: float, z0: float, vz: float, duration: float, look: dict
) -> Pedestrian:
    return Pedestrian(
        kind=kind,
        near=near,
        knots_s=(0.0, duration),
        knots_x_m=(x, x),
        knots_z_m=(z0, z0 + vz * duration),
        **look,
    )


def _crossing(
    near: bool,
    hall: Hallway,
    cam: Camera,
    z_x: float,
    t_centre: float,
    speed: float,
    duration: float,
    look: dict,
) -> Pedestrian:
    """Waits at the wall farther from the camera, crosses at ``z_x`` (at the camera's x at
    ``t_centre``) and leaves through the opposite wall."""
    wall = hall.width_m / 2 - WALL_MARGIN_M
    direction = 1.0 if cam.x_m >= 0 else -1.0
    x_start, x_end = -direction * wall, direction * (wall + WALL_MARGIN_M)
    t_go = t_centre - abs(cam.x_m - x_start) / speed
    t_end = t_go + abs(x_end - x_start) / speed
    if t_go > 0:
        ts, xs = (0.0, t_go, t_end), (x_start, x_start, x_end)
    else:
        ts, xs = (0.0, t_end), (x_start - direction * speed * t_go, x_end)
    return Pedestrian(
        kind="crossing",
        near=near,
        knots_s=ts,
        knots_x_m=xs,
        knots_z_m=(z_x,) * len(ts),
        until_s=max(t_end, 1e-3),
        facing_rad=direction * math.pi / 2,
        **look,
    )


def _diagonal(
    hall: Hallway,
    cam: Camera,
    x_event: float,
    z_event: float,
    t_event: float,
    plan: dict,
    duration: float,
    look: dict,
) -> Pedestrian:
    """Walks along the wall towards the platform, then diagonally across its path: at
    ``t_event`` it is at ``(x_event, z_event)``; it leaves through the opposite wall."""
    wall = hall.width_m / 2 - WALL_MARGIN_M
    side = 1.0 if x_event >= cam.x_m else -1.0
    vx, vz = -side * plan["lateral"], -plan["forward"]
    t_go = t_event - abs(side * wall - x_event) / plan["lateral"]
    t_end = t_event + abs(-side * hall.width_m / 2 - x_event) / plan["lateral"]

    def z_at(t: float) -> float:
        return z_event + vz * (t - t_event)

    if t_go > 0:
        ts, xs = (0.0, t_go, t_end), (side * wall, side * wall, -side * hall.width_m / 2)
        zs = (z_at(t_go) + plan["speed"] * t_go, z_at(t_go), z_at(t_end))
    else:
        ts, xs = (0.0, t_end), (x_event - vx * t_event, -side * hall.width_m / 2)
        zs = (z_at(0.0), z_at(t_end))
    return Pedestrian(
        kind="crossing", near=True, knots_s=ts, knots_x_m=xs, knots_z_m=zs, until_s=t_end, **look
    )


def _near_plan(rng: np.random.Generator, world: WorldParams, v: float) -> dict:
    lo, hi = world.walking_speed_mps
    kind = str(rng.choice(_NEAR_KINDS, p=_NEAR_P))
    if kind == "same_direction" and v - 0.2 <= lo:
        kind = "head_on"  # too slow a platform to overtake anyone
    offset = rng.uniform(*NEAR_OFFSET_M)
    gap = math.sqrt(1 - offset**2)
    speed = {
        "same_direction": rng.uniform(lo, v - 0.2) if kind == "same_direction" else 0.0,
        "standing": 0.0,
    }.get(kind, rng.uniform(lo, hi))
    # A near crossing is diagonal: the person drifts across while walking towards the platform,
    # so they are moving (and their course is visible) through the whole horizon.
    lateral = rng.uniform(0.15, 0.45) if kind == "crossing" else 0.0
    forward = math.sqrt(max(speed**2 - lateral**2, 0.0))
    closing = {"head_on": v + speed, "standing": v, "same_direction": v - speed}.get(
        kind, v + forward
    )
    # Time the label stays on: from 1 m until the person leaves the field of view.
    run = (gap - offset) / closing + 0.3
    return {
        "kind": kind,
        "offset": offset,
        "gap": gap,
        "speed": speed,
        "run": run,
        "lateral": lateral,
        "forward": forward,
    }


def _schedule(rng: np.random.Generator, world: WorldParams, plans: list[dict]) -> list[float]:
    """Event times, the first after a horizon and each a horizon after the previous one ends."""
    lead = min(world.horizon_s + 0.8, 0.5 * world.duration_s)
    end = world.duration_s - 0.8
    gap = world.horizon_s + 0.3

    def needed() -> float:
        return sum(p["run"] for p in plans[:-1]) + gap * (len(plans) - 1)

    while plans and lead + needed() > end:
        plans.pop()
    if not plans:
        return []
    cuts = np.sort(rng.uniform(0, end - lead - needed(), len(plans)))
    times, t = [], lead
    for plan, cut in zip(plans, cuts):
        times.append(t + cut)
        t += plan["run"] + gap
    return times


def _distractor(
    rng: np.random.Generator,
    world: WorldParams,
    hall: Hallway,
    cam: Camera,
    platform: Platform,
    look: dict,
) -> Pedestrian:
    lo, hi = world.walking_speed_mps
    duration, v = world.duration_s, platform.speed_mps
    kind = str(rng.choice(_OTHER_KINDS, p=_OTHER_P))
    x = _lane(rng, hall, cam, FAR_OFFSET_M, hall.width_m)
    if x is None or (kind == "same_direction" and v - 0.15 <= lo):
        kind = "walking_away"
    if kind == "walking_away":
        fast = max(lo, v * 1.15 + 0.2)
        if fast > hi:
            kind = "standing"
            x = _lane(rng, hall, cam, FAR_OFFSET_M, hall.width_m)
        else:
            lane = _lane(rng, hall, cam, 0.0, hall.width_m)
            return _straight(
                kind, False, lane, rng.uniform(1.5, 12.0), rng.uniform(fast, hi), duration, look
            )
    if x is None:  # a hallway too narrow to pass: this person waits far ahead
        return _straight(
            "standing",
            False,
            cam.x_m,
            platform.z(duration) + rng.uniform(3, 15),
            0.0,
            duration,
            look | {"facing_rad": rng.uniform(-math.pi, math.pi)},
        )
    speed = rng.uniform(lo, hi)
    if kind == "head_on":
        t_pass = rng.uniform(1.0, duration + 15.0)
        return _straight(
            kind, False, x, float(platform.z(t_pass)) + speed * t_pass, -speed, duration, look
        )
    if kind == "same_direction":
        speed = rng.uniform(lo, v - 0.15)
        t_pass = rng.uniform(3.0, duration + 15.0)
        z0 = max(float(platform.z(t_pass)) - speed * t_pass, 2.0)
        return _straight(kind, False, x, z0, speed, duration, look)
    if kind == "standing":
        z0 = rng.uniform(2.0, float(platform.z(duration)) + 8.0)
        return _straight(
            kind, False, x, z0, 0.0, duration, look | {"facing_rad": rng.uniform(-math.pi, math.pi)}
        )
    speed = rng.uniform(lo, min(hi, 1.5))
    t_centre = rng.uniform(0.5, duration)
    leave_s = (hall.width_m / 2 + abs(cam.x_m)) / speed  # centre line to the far wall
    z_x = float(platform.z(t_centre)) + rng.uniform(2.5, 10.0) + 1.2 * v * leave_s
    return _crossing(False, hall, cam, z_x, t_centre, speed, duration, look)


def sample_people(
    rng: np.random.Generator, world: WorldParams, hall: Hallway, cam: Camera, platform: Platform
) -> tuple[Pedestrian, ...]:
    """The pedestrians of one recording: planned near collisions first, then the others."""
    if world.max_people == 0 or rng.random() < 0.08:
        return ()
    v = platform.speed_mps
    # Most recordings hold as many near collisions as fit (each one is a horizon of targets).
    num_near = min(world.max_people, int(rng.choice(4, p=[0.1, 0.15, 0.3, 0.45])))
    num = int(rng.integers(max(1, num_near), world.max_people + 1))
    plans = [_near_plan(rng, world, v) for _ in range(num_near)]
    times = _schedule(rng, world, plans)
    people = []
    for plan, t_event in zip(plans, times):
        look = _appearance(rng)
        x = _lane(rng, hall, cam, plan["offset"], plan["offset"])
        if x is None:
            continue
        z_event = float(platform.z(t_event)) + plan["gap"]  # world z of the person at the event
        kind, speed = plan["kind"], plan["speed"]
        if kind == "head_on":
            people.append(
                _straight(kind, True, x, z_event + speed * t_event, -speed, world.duration_s, look)
            )
        elif kind == "same_direction":
            people.append(
                _straight(kind, True, x, z_event - speed * t_event, speed, world.duration_s, look)
            )
        elif kind == "standing":
            people.append(
                _straight(
                    kind,
                    True,
                    x,
                    z_event,
                    0.0,
                    world.duration_s,
                    look | {"facing_rad": rng.uniform(-math.pi, math.pi)},
                )
            )
        else:
            people.append(_diagonal(hall, cam, x, z_event, t_event, plan, world.duration_s, look))
    while len(people) < num:
        people.append(_distractor(rng, world, hall, cam, platform, _appearance(rng)))
    return tuple(people)
