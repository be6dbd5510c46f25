"""Recording plans of world version 3: a place, a drive, a camera and a crowd.

    environment ── corridor | open_hall | walkway: size, surfaces, light, doors, side corridors
    obstacles   ── pillars, cabinets, benches, planters (people are hidden behind them)
    robot       ── speed changes and stops (motion.RobotMotion), heading weave, floor jitter
    camera      ── mean pose, lens distortion, imaging style (imaging.ImagingStyle)
    people      ── planned encounters and bystanders, stepped as agents (crowd)

Version 2 recordings are planned by ``plan`` and stay as they were.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ttczoo.world.crowd import CrowdParams, plan_walkers, simulate_crowd
from ttczoo.world.imaging import ImagingStyle, sample_imaging
from ttczoo.world.lens import canvas_margin
from ttczoo.world.motion import RobotMotion, sample_robot_motion
from ttczoo.world.obstacles import Obstacle
from ttczoo.world.people import Pedestrian
from ttczoo.world.plan import _appearance
from ttczoo.world.scene import PERIOD_M, Camera, Hallway

__all__ = ["Scenario", "WorldParams3", "appearance_v3", "plan_scenario"]


class WorldParams3(CrowdParams, Protocol):
    """What version-3 planning reads of a world (a :class:`~ttczoo.world.SyntheticWorld`):
    the crowd's knobs and these."""

    image_size: int
    fps: float
    platform_speed_mps: tuple[float, float]
    hallway_width_m: tuple[float, float]
    environments: tuple[str, ...]
    obstacle_p: float
    robot_stop_rate_hz: float
    heading_weave_deg: float
    floor_jitter_deg: float
    lens_distortion: float
    imaging: bool


@dataclass(frozen=True)
class Scenario:
    """Everything of one version-3 recording except the per-frame ground truth."""

    hallway: Hallway
    camera: Camera  # mean pose; its margin fits the sway and the lens
    robot: RobotMotion
    obstacles: tuple[Obstacle, ...]
    people: tuple[Pedestrian, ...]
    imaging: ImagingStyle
    lens_k1: float


def _hallway(rng: np.random.Generator, world: WorldParams3, environment: str) -> Hallway:
    if environment == "corridor":
        width, ceiling = rng.uniform(*world.hallway_width_m), rng.uniform(2.5, 3.2)
        floor = str(rng.choice(["tiles", "planks", "vinyl", "stone"]))
        wall = str(rng.choice(["plain", "two_tone", "panels", "stripe"]))
        lights = int(rng.integers(8, 14))
    elif environment == "open_hall":
        width, ceiling = rng.uniform(6.0, 12.0), rng.uniform(3.5, 6.0)
        floor = str(rng.choice(["stone", "tiles", "vinyl"]))
        wall = str(rng.choice(["glass", "panels", "plain"]))
        lights = int(rng.integers(12, 20))
    else:
        width, ceiling = rng.uniform(4.0, 9.0), rng.uniform(10.0, 18.0)
        floor = "paving"
        wall = str(rng.choice(["brick", "facade"]))
        lights = 8
    openings = []
    z = rng.uniform(0.5, 3.0)
    while z < PERIOD_M - 3.0:
        side = int(rng.choice([-1, 1]))
        if rng.random() < (0.3 if environment == "corridor" else 0.5):  # side corridor
            w, h = rng.uniform(1.6, 2.8), ceiling if environment != "walkway" else 3.5
        else:  # doorway
            w, h = rng.uniform(0.9, 1.3), rng.uniform(2.0, 2.3)
        if z + w >= PERIOD_M:
            break
        openings.append((side, float(z), float(w), float(min(h, ceiling))))
        z += w + rng.uniform(3.0, 10.0)
    outdoor = environment == "walkway"
    return Hallway(
        width_m=float(width),
        ceiling_m=float(ceiling),
        floor_style=floor,
        wall_style=wall,
        num_lights=lights,
        light_rows=2 if width > 3.5 and rng.random() < 0.6 else 1,
        ambient=float(rng.uniform(0.75, 0.95) if outdoor else rng.uniform(0.3, 0.65)),
        exposure=float(rng.uniform(0.7, 1.2)),
        tint=tuple(float(v) for v in 1 + rng.uniform(-0.06, 0.06, 3)),
        fog_m=float(rng.uniform(60.0, 150.0) if outdoor else rng.uniform(40.0, 90.0)),
        vignette=float(rng.uniform(0.05, 0.35)),
        noise_std=0.0,  # the imaging model adds the sensor noise
        texture_seed=int(rng.integers(2**31)),
        environment=environment,
        openings=tuple(openings),
    )


#: Clearance between an obstacle and the rig's path (the platform is about 0.6 m wide).
RIG_CLEARANCE_M = 0.45


def _obstacles(
    rng: np.random.Generator, hall: Hallway, z_end: float, environment: str, robot_x: float
) -> tuple[Obstacle, ...]:
    """Obstacles along the drive, never in the robot's own path."""
    w2 = hall.width_m / 2
    out = []
    z = rng.uniform(3.0, 10.0)
    while z < z_end + 20.0:
        if environment == "open_hall" and rng.random() < 0.6:  # a row of pillars
            x = float(rng.choice([-1, 1])) * w2 * rng.uniform(0.35, 0.6)
            size = rng.uniform(0.35, 0.8)
            out.append(Obstacle(x, z, size, size, hall.ceiling_m, _grey(rng), "pillar"))
        else:
            side = float(rng.choice([-1, 1]))
            kind = str(rng.choice(["pillar", "cabinet", "bench", "planter"]))
            if kind == "pillar":
                wd, dp, ht = rng.uniform(0.3, 0.6), rng.uniform(0.3, 0.6), hall.ceiling_m
            elif kind == "cabinet":
                wd, dp, ht = rng.uniform(0.4, 0.6), rng.uniform(0.8, 2.0), rng.uniform(0.9, 1.9)
            elif kind == "bench":
                wd, dp, ht = rng.uniform(0.4, 0.6), rng.uniform(1.2, 2.2), rng.uniform(0.42, 0.5)
            else:
                wd = dp = rng.uniform(0.5, 1.0)
                ht = rng.uniform(0.5, 1.2)
            if environment == "walkway":
                ht = min(ht, 3.5)
            x = side * (w2 - wd / 2 - rng.uniform(0.0, 0.15))
            out.append(
                Obstacle(float(x), float(z), float(wd), float(dp), float(ht), _grey(rng), kind)
            )
        z += rng.uniform(4.0, 14.0)
    return tuple(o for o in out if abs(o.x_m - robot_x) >= o.width_m / 2 + RIG_CLEARANCE_M)


def appearance_v3(rng: np.random.Generator) -> dict:
    """A person of version 3: version 2's body and colours, a varied build, striped shirts
    and bags."""
    look = _appearance(rng)
    look["shoulder_m"] *= float(rng.uniform(0.85, 1.2))
    look["depth_m"] *= float(rng.uniform(0.85, 1.3))
    if rng.random() < 0.3:
        look["stripes"] = int(rng.integers(1, 4))
        look["stripe"] = tuple(float(v) for v in rng.uniform(0.05, 0.95, 3))
    if rng.random() < 0.35:
        look["bag"] = "backpack" if rng.random() < 0.6 else "shoulder_bag"
        look["bag_colour"] = tuple(float(v) for v in rng.uniform(0.05, 0.6, 3))
    return look


def _grey(rng: np.random.Generator) -> tuple[float, float, float]:
    base = rng.uniform(0.25, 0.85)
    return tuple(float(v) for v in np.clip(base * (1 + rng.uniform(-0.15, 0.15, 3)), 0, 1))


def plan_scenario(rng: np.random.Generator, world: WorldParams3) -> Scenario:
    """Plan one recording of world version 3."""
    environment = str(rng.choice(list(world.environments)))
    hall = _hallway(rng, world, environment)
    robot = sample_robot_motion(
        rng,
        world.duration_s,
        world.platform_speed_mps,
        stop_rate_hz=world.robot_stop_rate_hz,
        max_weave_deg=world.heading_weave_deg,
        max_jitter_deg=world.floor_jitter_deg,
    )
    reach = max(0.0, hall.width_m / 2 - 1.0) * 0.7
    k1 = -float(rng.uniform(0.0, world.lens_distortion)) if rng.random() < 0.7 else 0.0
    base = Camera(
        image_size=world.image_size,
        height_m=float(rng.uniform(0.7, 1.0)),
        x_m=float(rng.uniform(-reach, reach)),
        yaw_deg=float(rng.uniform(-3.0, 3.0)),
        pitch_deg=float(rng.uniform(-6.0, 2.0)),
    )
    t = np.arange(int(round(world.duration_s * world.fps))) / world.fps  # every frame's sway
    margin = canvas_margin(world.image_size, base.focal_px, k1, robot.camera_rotations(t))
    cam = dataclasses.replace(base, margin_px=margin)
    z_end = float(robot.z(world.duration_s))
    obstacles = (
        _obstacles(rng, hall, z_end, environment, cam.x_m)
        if rng.random() < world.obstacle_p
        else ()
    )
    imaging = sample_imaging(rng) if world.imaging else ImagingStyle()
    openings = hall.opening_centres()
    hideouts = [
        (o.x_m, o.z_m + o.depth_m / 2 + 0.35)
        for o in obstacles
        if o.height_m > 1.2 and abs(o.x_m) < hall.width_m / 2 - 0.3
    ]
    walkers = plan_walkers(
        rng,
        world,
        half_width_m=hall.width_m / 2,
        robot_x_m=cam.x_m,
        robot_z=robot.z,
        robot_speed=robot.speed,
        openings=openings,
        hideouts=hideouts,
        appearance=appearance_v3,
    )
    footprints = [(o.x_m, o.z_m, o.width_m / 2 + 0.25, o.depth_m / 2 + 0.25) for o in obstacles]
    people = simulate_crowd(
        rng,
        walkers,
        half_width_m=hall.width_m / 2,
        robot_x_m=cam.x_m,
        robot_z=robot.z,
        robot_speed=robot.speed,
        duration_s=world.duration_s,
        obstacles=footprints,
    )
    return Scenario(hall, cam, robot, obstacles, people, imaging, k1)
