"""Pedestrians of world version 3: people who walk as people do, and react (or not) to the robot.

Every person is an agent stepped at 20 Hz. Each step they steer towards a desired velocity with
a relaxation time of 0.5 s (the social-force model's value, Helbing & Molnar 1995); the desired
velocity comes from their intent:

    walk along the hallway in a lane ── speed drawn from N(1.34, 0.26) m/s (Weidmann 1993),
        drifting slowly (Ornstein-Uhlenbeck, ~10 %), with stops and lane changes (turns)
    cross the hallway (out of a door or side corridor, or turning off their lane)
    stand (talk, wait), maybe set off later
    walk in a group: companions abreast 0.6-0.9 m apart at the leader's pace (Moussaid et al. 2010)
    react to the robot: when the predicted closest approach is nearer than their comfort
        distance and less than 1.5-4 s ahead (Olivier et al. 2012), step aside or wait;
        a share of people (looking at a phone, distracted) do not react

Encounters are planned so that near collisions happen often enough to learn from: a person is
placed so that, walking at their nominal pace, they would pass the robot at a planned time with
a lateral offset drawn uniformly from 0-2 m; everything above then bends the path, and the
labels come from where they actually walk (``truth.simulate_people``), never from the plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ttczoo.world.people import Pedestrian

__all__ = [
    "CrowdParams",
    "WALK_SPEED_MPS",
    "RELAXATION_S",
    "simulate_crowd",
]

#: Free walking speed, mean and standard deviation (Weidmann 1993).
WALK_SPEED_MPS = (1.34, 0.26)
#: Velocity relaxation time (Helbing & Molnar 1995).
RELAXATION_S = 0.5
#: Time ahead of the closest approach at which walkers start to avoid (Olivier et al. 2012).
AVOID_ONSET_S = (1.5, 4.0)
#: Distance avoiders keep from the robot when passing.
COMFORT_M = (0.8, 1.4)
#: Spacing of companions walking abreast (Moussaid et al. 2010).
GROUP_SPACING_M = (0.6, 0.9)
_DT = 0.05
_WALL_M = 0.25


class CrowdParams(Protocol):
    """What the crowd model reads of a world (a ``SyntheticWorld`` of version 3)."""

    duration_s: float
    walking_speed_mps: tuple[float, float]
    encounter_rate_hz: float
    lateral_offset_m: tuple[float, float]
    react_p: float
    stop_p: float
    turn_p: float
    group_p: float
    late_entry_p: float
    max_people: int


@dataclass
class _Walker:
    kind: str  # oncoming | same_direction | standing | crossing
    near: bool
    spawn_s: float
    x: float
    z: float
    speed: float  # nominal pace
    z_dir: float  # walking along the hallway: +1 (as the robot drives) or -1 (towards it)
    lane_x: float
    look: dict
    reacts: bool = False
    onset_s: float = 3.0
    comfort_m: float = 1.0
    stops: list = field(default_factory=list)  # (start, end)
    turn_s: float = math.inf  # lane change
    turn_lane_x: float = 0.0
    cross_at_s: float = math.inf  # crossers leave their lane and cross at this time
    cross_dir: float = 0.0  # crossing towards +x (+1) or -x (-1)
    start_s: float = 0.0  # standing people set off at this time (inf: never)
    leader: int = -1
    dx: float = 0.0  # a companion's place beside (x) or behind (z) the leader
    dz: float = 0.0
    facing: float = 0.0
    vx: float = 0.0
    vz: float = 0.0
    ou: float = 0.0
    until_s: float = math.inf
    knots: list = field(default_factory=list)


def _lane(rng: np.random.Generator, robot_x: float, offset: float, wall: float) -> float:
    """A lane ``offset`` beside the robot's path (either side), inside the walls."""
    sides = [s for s in (-1.0, 1.0) if abs(robot_x + s * offset) <= wall]
    if not sides:
        return float(np.clip(robot_x + offset * (1 if robot_x < 0 else -1), -wall, wall))
    return robot_x + float(rng.choice(sides)) * offset


def _pace(rng: np.random.Generator, params: CrowdParams) -> float:
    lo, hi = params.walking_speed_mps
    return float(np.clip(rng.normal(*WALK_SPEED_MPS), lo, hi))


def _instances(openings: list[tuple[float, float]], z: float) -> list[tuple[float, float]]:
    """The openings' mouths in the two hallway periods around ``z`` (they repeat)."""
    from ttczoo.world.scene import PERIOD_M

    out = []
    for ox, oz in openings:
        k = math.floor((z - oz) / PERIOD_M)
        out += [(ox, oz + PERIOD_M * (k + d)) for d in (0, 1)]
    return out


def plan_walkers(
    rng: np.random.Generator,
    params: CrowdParams,
    *,
    half_width_m: float,
    robot_x_m: float,
    robot_z,
    robot_speed,
    openings: list[tuple[float, float]],
    hideouts: list[tuple[float, float]],
    appearance,
) -> list[_Walker]:
    """Intents of everyone in one recording: encounters with the robot, then bystanders.

    ``robot_z(t)``, ``robot_speed(t)``: the platform's motion; ``openings``: (x, z) mouths of
    doors and side corridors (repeating every ``PERIOD_M``); ``hideouts``: (x, z) floor spots
    hidden behind obstacles; ``appearance(rng)``: a person's body and colours.
    """
    wall = half_width_m - _WALL_M
    duration = params.duration_s
    grid = np.linspace(0.0, duration + 2.0, 221)
    grid_z = robot_z(grid)

    def time_at(z: float) -> float | None:
        """When the robot is at ``z`` (None if never in the recording)."""
        if not grid_z[0] <= z <= grid_z[-1]:
            return None
        return float(np.interp(z, grid_z, grid))

    walkers: list[_Walker] = []
    num = int(rng.poisson(params.encounter_rate_hz * duration))
    for _ in range(num):
        if len(walkers) >= params.max_people:
            break
        t_e = float(rng.uniform(0.5, duration + 2.0))
        offset = float(rng.uniform(*params.lateral_offset_m))
        lane = _lane(rng, robot_x_m, offset, wall)
        v_r, z_r = float(robot_speed(t_e)), float(robot_z(t_e))
        kind = str(
            rng.choice(
                ["oncoming", "same_direction", "standing", "crossing"], p=[0.45, 0.15, 0.15, 0.25]
            )
        )
        pace = _pace(rng, params)
        if kind == "same_direction" and not (rng.random() < 0.3 and pace > v_r + 0.3):
            # mostly slower walkers the robot catches up with; some overtake it from behind
            pace = float(rng.uniform(0.3, 0.9)) * pace
            if pace > v_r - 0.2:
                kind, pace = "oncoming", _pace(rng, params)
        w = _Walker(
            kind=kind,
            near=offset < 1.0,
            spawn_s=0.0,
            x=lane,
            z=0.0,
            speed=pace,
            z_dir=1.0 if kind == "same_direction" else -1.0,
            lane_x=lane,
            look=appearance(rng),
        )
        w.reacts = bool(rng.random() < params.react_p)
        w.onset_s = float(rng.uniform(*AVOID_ONSET_S))
        w.comfort_m = float(rng.uniform(*COMFORT_M))
        entry = "far"
        if rng.random() < params.late_entry_p:
            if openings and (not hideouts or rng.random() < 0.65):
                entry = "opening"
            elif hideouts:
                entry = "hideout"
        if kind == "oncoming":
            w.z = z_r + 0.3 + pace * t_e  # walking at their pace, they meet the robot at t_e
        elif kind == "same_direction":
            w.z = z_r + 0.3 - pace * t_e
        elif kind == "standing":
            w.z = z_r + 0.6
            w.facing = float(rng.uniform(-math.pi, math.pi))
            w.start_s = float(rng.uniform(0, duration * 2))  # half of them never set off
            w.reacts = False
        else:  # crossing: along the wall towards the robot, then across its path
            z_cross = z_r + float(rng.uniform(0.2, 2.5))
            side = 1.0 if rng.random() < 0.5 else -1.0
            w.lane_x, w.cross_dir = side * wall, -side
            w.cross_at_s = t_e - abs(side * wall - robot_x_m) / pace
            if w.cross_at_s >= 0:
                w.x, w.z = side * wall, z_cross + pace * w.cross_at_s
            else:  # already crossing at the start
                w.x, w.z = side * wall - side * pace * (-w.cross_at_s), z_cross
        if entry == "opening" and kind != "same_direction":
            if kind == "crossing":
                # A side corridor or door near the crossing point: step out and cross.
                ox, oz = min(_instances(openings, z_cross), key=lambda c: abs(c[1] - z_cross))
                t_meet = time_at(oz - (z_cross - z_r))
                if t_meet is not None:
                    w.x, w.z, w.lane_x = ox, oz, ox
                    w.cross_dir = -math.copysign(1.0, ox)
                    w.cross_at_s = t_meet - abs(ox - robot_x_m) / pace
                    w.spawn_s = max(0.0, w.cross_at_s - 0.3)
            elif kind == "standing":
                ox, oz = min(_instances(openings, w.z), key=lambda c: abs(c[1] - w.z))
                w.x, w.z, w.spawn_s = ox, oz, float(rng.uniform(0, duration))
                w.start_s = w.spawn_s  # out of the door and on their way
            else:
                w.spawn_s = max(0.0, t_e - float(rng.uniform(0.5, 6.0)))
                at_spawn = w.z - pace * w.spawn_s  # where they would be when they step out
                w.x, w.z = min(_instances(openings, at_spawn), key=lambda c: abs(c[1] - at_spawn))
        elif entry == "hideout" and kind in ("oncoming", "crossing"):
            hx, hz = hideouts[int(rng.integers(len(hideouts)))]
            w.x, w.z, w.z_dir, w.cross_at_s = hx, hz, -1.0, math.inf
            w.kind, w.start_s = "standing", max(0.0, t_e - float(rng.uniform(1, 5)))
            w.lane_x = lane
            w.facing = -math.pi / 2 if hx > 0 else math.pi / 2
        elif kind == "oncoming":
            # Far away at the start: appear when within 30 m of the robot.
            gap = w.z - float(robot_z(0.0))
            if gap > 30.0:
                w.spawn_s = (gap - 30.0) / (pace + max(v_r, 0.1))
                w.z -= pace * w.spawn_s
        since = min(w.spawn_s, duration)
        if rng.random() < params.stop_p:
            t0 = float(rng.uniform(since, duration))
            w.stops.append((t0, t0 + float(rng.uniform(1.0, 5.0))))
        if rng.random() < params.turn_p and w.kind in ("oncoming", "same_direction"):
            w.turn_s = float(rng.uniform(since, duration))
            w.turn_lane_x = float(rng.uniform(-wall, wall))
        walkers.append(w)
        if rng.random() < params.group_p and len(walkers) < params.max_people:
            walkers.append(_companion(rng, w, len(walkers) - 1, wall, appearance))
    # Bystanders: people walking ahead and away, or standing off to the side.
    for _ in range(int(rng.integers(0, 3))):
        if len(walkers) >= params.max_people:
            break
        v0 = float(robot_speed(0.0))
        pace = _pace(rng, params)
        x = float(rng.uniform(-wall, wall))
        if pace > v0 + 0.2 and rng.random() < 0.6:
            z0 = float(robot_z(0.0)) + float(rng.uniform(3.0, 20.0))
            w = _Walker("same_direction", False, 0.0, x, z0, pace, 1.0, x, appearance(rng))
        else:
            x = _lane(rng, robot_x_m, float(rng.uniform(1.2, 2.5)), wall)
            z0 = float(rng.uniform(float(robot_z(0.0)) + 2.0, float(robot_z(duration)) + 10.0))
            w = _Walker("standing", False, 0.0, x, z0, pace, -1.0, x, appearance(rng))
            w.start_s, w.facing = math.inf, float(rng.uniform(-math.pi, math.pi))
        walkers.append(w)
    return walkers


def _companion(
    rng: np.random.Generator, lead: _Walker, index: int, wall: float, appearance
) -> _Walker:
    """Someone walking with ``lead``: abreast along the hallway, one behind when crossing."""
    mate = _Walker(
        kind=lead.kind,
        near=False,
        spawn_s=lead.spawn_s,
        x=lead.x,
        z=lead.z,
        speed=lead.speed,
        z_dir=lead.z_dir,
        lane_x=lead.lane_x,
        look=appearance(rng),
        reacts=lead.reacts,
        onset_s=lead.onset_s,
        comfort_m=lead.comfort_m,
        stops=list(lead.stops),
        turn_s=lead.turn_s,
        turn_lane_x=lead.turn_lane_x,
        cross_at_s=lead.cross_at_s,
        cross_dir=lead.cross_dir,
        start_s=lead.start_s,
        facing=lead.facing + math.pi,
        leader=index,
    )
    spacing = float(rng.uniform(*GROUP_SPACING_M))
    if lead.kind == "crossing":
        mate.dz = -lead.z_dir * spacing  # one behind the other along the wall and across
        mate.z += mate.dz
    else:
        side = 1.0 if lead.lane_x + spacing <= wall else -1.0
        mate.dx = side * spacing
    return mate


def _step(
    w: _Walker,
    t: float,
    walkers: list[_Walker],
    robot_x: float,
    z_r: float,
    v_r: float,
    wall: float,
    obstacles: list,
    rng: np.random.Generator,
) -> None:
    lead = walkers[w.leader] if w.leader >= 0 else None
    desired_speed = (lead.speed * (1 + lead.ou)) if lead else w.speed * (1 + w.ou)
    moving = not (w.kind == "standing" and t < w.start_s)
    if any(a <= t < b for a, b in w.stops) or not moving:
        desired_speed = 0.0
    lane = w.lane_x if t < w.turn_s else w.turn_lane_x
    if lead is not None:
        lane = float(np.clip(lead.x + w.dx, -wall, wall))
    crossing = w.kind == "crossing" and t >= w.cross_at_s
    if not crossing:  # go round furniture in the lane ahead, on the side with room
        for ox, oz, hw, hd in obstacles:
            ahead = (oz - w.z) * w.z_dir
            if -hd < ahead < 2.5 + hd and abs(lane - ox) < hw + 0.05:
                sides = [e for e in (ox - hw - 0.1, ox + hw + 0.1) if abs(e) <= wall]
                if sides:
                    lane = min(sides, key=lambda e: abs(e - w.x))
    rx, rz = w.x - robot_x, w.z - z_r
    ux, uz = w.vx, w.vz - v_r
    limit_scale = 0.5
    # React to the robot: step aside (or, when crossing, wait) if it would come too close.
    if w.reacts and desired_speed > 0:
        rel = ux * ux + uz * uz
        if rel > 0.01:
            t_star = -(rx * ux + rz * uz) / rel
            if 0 < t_star < w.onset_s:
                mx, mz = rx + ux * t_star, rz + uz * t_star
                if math.hypot(mx, mz) < w.comfort_m:
                    if crossing:
                        desired_speed = 0.0
                    else:
                        side = math.copysign(1.0, mx if abs(mx) > 0.05 else rx or 1.0)
                        lane = float(np.clip(robot_x + side * w.comfort_m, -wall, wall))
    # Nobody walks into the rig itself: at arm's length everyone side-steps, distracted or not.
    if not crossing and math.hypot(rx, rz) < 0.6 and rx * ux + rz * uz < 0:
        side = math.copysign(1.0, rx) if abs(rx) > 0.02 else 1.0
        lane = float(np.clip(robot_x + side * 0.5, -wall, wall))
        limit_scale = 0.9
    if crossing:
        dvx, dvz = w.cross_dir * desired_speed, 0.0
        if w.cross_dir * w.x >= wall:  # across: on along the far wall
            w.kind, w.lane_x, w.turn_s = "oncoming", w.x, math.inf
    else:
        dvz = w.z_dir * desired_speed
        gap = lane - w.x
        if w.kind == "standing" and moving and abs(gap) > 0.6:
            # Setting off from a door, a wall or from behind an obstacle: first into the lane.
            norm = math.hypot(gap, 0.5)
            dvx, dvz = desired_speed * gap / norm, w.z_dir * desired_speed * 0.5 / norm
        else:
            limit = limit_scale * max(desired_speed, 0.4)
            dvx = max(-limit, min(limit, gap / 1.2))
    if lead is not None:
        dvz += 0.5 * (lead.z + w.dz - w.z)
    k = _DT / RELAXATION_S
    w.vx += (dvx - w.vx) * k
    w.vz += (dvz - w.vz) * k
    inner = wall + _WALL_M - 0.05
    w.x = max(-inner, min(inner, w.x + w.vx * _DT))
    w.z += w.vz * _DT
    for ox, oz, hw, hd in obstacles:  # nobody walks through furniture: out the shortest way
        px, pz = hw - abs(w.x - ox), hd - abs(w.z - oz)
        if px > 0 and pz > 0:
            x_out = ox + math.copysign(hw, w.x - ox)
            if px < pz and abs(x_out) <= inner:
                w.x = x_out
            else:
                w.z = oz + math.copysign(hd, w.z - oz)
    w.ou += -w.ou * _DT / 3.0 + 0.1 * math.sqrt(2 * _DT / 3.0) * float(rng.standard_normal())


def simulate_crowd(
    rng: np.random.Generator,
    walkers: list[_Walker],
    *,
    half_width_m: float,
    robot_x_m: float,
    robot_z,
    robot_speed,
    duration_s: float,
    obstacles: list[tuple[float, float, float, float]] = (),
) -> tuple[Pedestrian, ...]:
    """Step the walkers through the recording and return their paths as ``Pedestrian``\\ s.

    ``obstacles``: (x, z, half width + clearance, half depth + clearance) footprints.
    """
    if not walkers:
        return ()
    wall = half_width_m - _WALL_M
    steps = int(math.ceil(duration_s / _DT)) + 2
    times = np.arange(steps) * _DT
    zs, vs = robot_z(times), robot_speed(times)
    for w in walkers:
        w.ou = float(rng.normal(0, 0.1))
    for n, t in enumerate(times):
        for w in walkers:
            if t + 1e-9 < w.spawn_s or t > w.until_s:
                continue
            w.knots.append((float(t), w.x, w.z))
            _step(
                w,
                float(t),
                walkers,
                robot_x_m,
                float(zs[n]),
                float(vs[n]),
                wall,
                list(obstacles),
                rng,
            )
    people = []
    for w in walkers:
        if len(w.knots) < 2:
            continue
        ts, xs, zz = (tuple(v) for v in zip(*w.knots))
        people.append(
            Pedestrian(
                kind=w.kind,
                near=w.near,
                knots_s=ts,
                knots_x_m=xs,
                knots_z_m=zz,
                since_s=w.spawn_s if w.spawn_s > 0 else -math.inf,
                until_s=w.until_s,
                facing_rad=w.facing,
                **w.look,
            )
        )
    return tuple(people)
