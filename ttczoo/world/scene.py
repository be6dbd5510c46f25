"""Scene description of the synthetic world: camera, hallway, lights, platform motion.

Coordinates (metres): world ``x`` across the hallway (0 on its centre line, right positive),
``y`` up from the floor, ``z`` along the hallway in the direction of travel. The platform moves
along ``+z``; a camera's pose is its lateral position and height plus a fixed yaw and pitch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["Camera", "Hallway", "Platform", "PERIOD_M", "FOCAL_FRACTION"]

#: The hallway's appearance repeats along z with this period (textures and lights).
PERIOD_M = 32.0
#: Focal length as a fraction of the image width: the real rig has fx = 657 px at 1344 px,
#: i.e. a horizontal field of view of about 91 degrees.
FOCAL_FRACTION = 657.0 / 1344.0


@dataclass(frozen=True)
class Camera:
    """A pinhole camera on the platform, square image, principal point at the centre.

    Args:
        image_size: Image width and height in pixels.
        height_m: Height of the optical centre above the floor.
        x_m: Lateral position in the hallway (world x) of the rig's left camera.
        yaw_deg: Rotation about the vertical axis, positive turns right.
        pitch_deg: Rotation about the camera's x axis, negative looks down.
        baseline_m: Offset along the camera's own x axis (0.12 for the right stereo camera).
        margin_px: The camera renders a canvas this much larger on each side than its image
            (same focal length), for warps that need pixels around it (world version 3).
    """

    image_size: int
    height_m: float = 0.8
    x_m: float = 0.0
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    baseline_m: float = 0.0
    margin_px: int = 0

    @property
    def focal_px(self) -> float:
        return self.image_size * FOCAL_FRACTION

    @property
    def canvas_size(self) -> int:
        """Side of the rendered canvas (the image plus its margins)."""
        return self.image_size + 2 * self.margin_px

    @cached_property
    def rotation(self) -> np.ndarray:
        """(3, 3) camera-to-world rotation; camera axes are x right, y up, z forward."""
        yaw, pitch = math.radians(self.yaw_deg), math.radians(self.pitch_deg)
        cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
        r_yaw = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
        r_pitch = np.array([[1.0, 0.0, 0.0], [0.0, cp, sp], [0.0, -sp, cp]])
        return r_yaw @ r_pitch

    @cached_property
    def offset(self) -> np.ndarray:
        """(3,) optical centre in world coordinates when the platform is at z = 0."""
        return np.array([self.x_m, self.height_m, 0.0]) + self.rotation[:, 0] * self.baseline_m

    def to_camera(self, points: np.ndarray, platform_z_m: float) -> np.ndarray:
        """World points ``(..., 3)`` into this camera's frame, platform at ``platform_z_m``."""
        centre = self.offset + np.array([0.0, 0.0, platform_z_m])
        return (np.asarray(points, dtype=np.float64) - centre) @ self.rotation

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Camera-frame points ``(..., 3)`` to pixel coordinates ``(..., 2)`` (u right, v down)."""
        f, c = self.focal_px, self.canvas_size / 2.0
        z = points_cam[..., 2]
        return np.stack([c + f * points_cam[..., 0] / z, c - f * points_cam[..., 1] / z], -1)


#: Kinds of place a ``Hallway`` can be (see its docstring).
ENVIRONMENTS = ("corridor", "open_hall", "walkway")
FLOOR_STYLES = ("tiles", "planks", "vinyl", "stone", "paving")
WALL_STYLES = ("plain", "two_tone", "panels", "stripe", "glass", "brick", "facade")
#: Openings at most this wide (along z) are doorways with a frame; wider ones are junctions.
DOORWAY_MAX_M = 1.3

Opening = tuple[float, float, float, float]


@dataclass(frozen=True)
class Hallway:
    """Geometry, surfaces and lighting of one hallway.

    Args:
        width_m: Wall-to-wall width.
        ceiling_m: Ceiling height (for a ``walkway``: the height of the tallest facades, where
            the sky plane is).
        floor_style: ``tiles``, ``planks``, ``vinyl``, ``stone`` (large stone slabs) or
            ``paving`` (outdoor pavers, concrete slabs or asphalt).
        wall_style: ``plain``, ``two_tone``, ``panels``, ``stripe``, ``glass`` (shop fronts:
            glazing between piers under sign boards), ``brick`` or ``facade`` (building fronts
            with a grid of windows, of brick or of painted render).
        num_lights: Ceiling lights per ``PERIOD_M`` (spacing ``PERIOD_M / num_lights``).
        light_rows: Rows of ceiling lights across the width: 1 (centre line), 2 (at a quarter
            of the width from each wall) or more (evenly spaced, for wide halls).
        ambient: Share of light that does not come from the ceiling lights (less = deeper pools).
        exposure: Global brightness.
        tint: Per-channel (R, G, B) gain of the light colour and camera white balance.
        fog_m: Distance at which the view has faded to ``1 - 1/e`` of the far colour.
        vignette: Relative darkening in the image corners.
        noise_std: Sensor noise in grey levels.
        texture_seed: Seed of the procedural surface patterns.
        environment: ``corridor`` (an indoor hallway under ceiling lights), ``open_hall`` (a
            wide, high atrium or concourse: larger light panels) or ``walkway`` (outdoors: the
            ceiling plane is the sky, the walls are facades, daylight instead of lamps, a bright
            hazy distance).
        openings: ``None`` (random closed doors and notice boards on the walls) or exactly these
            open doorways and side passages, each ``(side, z_m, width_m, height_m)``: ``side``
            -1 for the left wall (x = -width / 2) or +1 for the right one, ``z_m`` where it
            starts along the hallway in ``[0, PERIOD_M)`` (it repeats every period),
            ``width_m`` its extent along z (up to ``DOORWAY_MAX_M``: a doorway with a frame;
            wider: a junction), ``height_m`` up to ``ceiling_m``. Walls then get notice boards
            besides, no doors.
    """

    width_m: float = 3.0
    ceiling_m: float = 2.8
    floor_style: str = "tiles"
    wall_style: str = "plain"
    num_lights: int = 10
    light_rows: int = 1
    ambient: float = 0.45
    exposure: float = 1.0
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    fog_m: float = 40.0
    vignette: float = 0.2
    noise_std: float = 2.0
    texture_seed: int = 0
    environment: str = "corridor"
    openings: tuple[Opening, ...] | None = None

    def __post_init__(self) -> None:
        for name, allowed in (
            ("environment", ENVIRONMENTS),
            ("floor_style", FLOOR_STYLES),
            ("wall_style", WALL_STYLES),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"Hallway {name} must be one of {', '.join(allowed)}; "
                    f"got {getattr(self, name)!r}"
                )
        if not (self.width_m > 0 and self.ceiling_m > 0):
            raise ValueError("Hallway width_m and ceiling_m must be positive")
        if int(self.light_rows) != self.light_rows or self.light_rows < 1:
            raise ValueError(f"Hallway light_rows must be an integer >= 1, got {self.light_rows}")
        if self.openings is None:
            return
        openings = []
        for i, opening in enumerate(self.openings):
            if len(opening) != 4:
                raise ValueError(
                    f"Hallway openings[{i}] must be (side, z_m, width_m, height_m), got {opening}"
                )
            side, z0, width, height = (float(v) for v in opening)
            if side not in (-1.0, 1.0):
                raise ValueError(f"Hallway openings[{i}] side must be -1 or +1, got {side}")
            if not 0.0 <= z0 < PERIOD_M:
                raise ValueError(f"Hallway openings[{i}] z_m must be in [0, {PERIOD_M}), got {z0}")
            if not 0.0 < width <= PERIOD_M / 2:
                raise ValueError(
                    f"Hallway openings[{i}] width_m must be in (0, {PERIOD_M / 2}], got {width}"
                )
            if not 0.0 < height <= self.ceiling_m + 1e-9:
                raise ValueError(
                    f"Hallway openings[{i}] height_m must be in (0, ceiling_m = "
                    f"{self.ceiling_m:g}], got {height}"
                )
            openings.append((int(side), z0, width, min(height, self.ceiling_m)))
        # Plain tuples of floats: the hallway stays hashable (textures are cached by hallway).
        object.__setattr__(self, "openings", tuple(openings))

    def opening_centres(self) -> list[tuple[float, float]]:
        """World floor points ``(x_m, z_m)`` in the middle of each opening's mouth (within the
        first period; add multiples of ``PERIOD_M`` for the repeats)."""
        return [
            (side * self.width_m / 2, z0 + width / 2) for side, z0, width, _ in self.openings or ()
        ]

    @property
    def outdoor(self) -> bool:
        """Daylight and sky instead of ceiling lights."""
        return self.environment == "walkway"

    @cached_property
    def lights(self) -> np.ndarray:
        """(L, 2) light positions (x, z) on the ceiling within one period."""
        spacing = PERIOD_M / self.num_lights
        zs = (np.arange(self.num_lights) + 0.5) * spacing
        if self.light_rows == 1:
            xs = [0.0]
        elif self.light_rows == 2:
            xs = [-self.width_m / 4, self.width_m / 4]
        else:
            xs = list(
                (np.arange(self.light_rows) + 0.5) / self.light_rows * self.width_m
                - self.width_m / 2
            )
        return np.array([(x, z) for z in zs for x in xs])

    def direct_light(
        self, points: np.ndarray, normal: tuple[float, float, float] | None
    ) -> np.ndarray:
        """Unnormalised light from the ceiling lights at world ``points (..., 3)``.

        Lambertian with soft inverse-square fall-off; ``normal=None`` treats the point as facing
        the light (people). Distances along z wrap with the period so the pattern tiles.
        """
        pts = np.asarray(points, dtype=np.float64)
        out = np.zeros(pts.shape[:-1])
        r0sq = 1.5**2
        for lx, lz in self.lights:
            dz = (pts[..., 2] - lz + PERIOD_M / 2) % PERIOD_M - PERIOD_M / 2
            dx, dy = lx - pts[..., 0], self.ceiling_m - pts[..., 1]
            dsq = dx * dx + dy * dy + dz * dz
            dist = np.sqrt(dsq)
            # Downlights: emission falls off as cos^3 away from straight down, hence the pools.
            lobe = (np.clip(dy, 0, None) / dist) ** 3
            if normal is None:
                cos = np.ones_like(dsq)
            else:
                # (dx, dy, -dz) points from the surface to the light.
                cos = np.clip(dx * normal[0] + dy * normal[1] - dz * normal[2], 0, None) / dist
            out += lobe * cos / (1.0 + dsq / r0sq)
        return out

    @cached_property
    def _light_norm(self) -> float:
        # Mean direct light on the floor, so that ``ambient`` alone sets the pool contrast.
        x = np.linspace(-self.width_m / 2, self.width_m / 2, 9)
        z = np.linspace(0.0, PERIOD_M, 129)
        grid = np.stack(np.broadcast_arrays(x[:, None], 0.0, z[None, :]), -1)
        return float(self.direct_light(grid, (0.0, 1.0, 0.0)).mean())

    def daylight(
        self, points: np.ndarray, normal: tuple[float, float, float] | None = None
    ) -> np.ndarray:
        """Outdoor irradiance at ``points (..., 3)``: sky light, nearly uniform.

        Surfaces facing up see the whole sky (1.0), facades about 0.8 (the sun's side a little
        more), and a gentle, periodic variation along the street stands for clouds and the
        shade of buildings across.
        """
        pts = np.asarray(points, dtype=np.float64)
        phase = (self.texture_seed % 997) / 997 * 2 * math.pi
        w = 2 * math.pi * pts[..., 2] / PERIOD_M
        vary = 1.0 + 0.025 * np.sin(w + phase) + 0.015 * np.sin(3 * w + 2 * phase)
        if normal is None:
            facing = 0.92
        else:
            n = np.asarray(normal, dtype=np.float64)
            n = n / max(float(np.linalg.norm(n)), 1e-9)
            facing = 0.81 + 0.19 * n[1] + 0.07 * n[0] + 0.02 * n[2]
        # Slightly less sky near the ground (the street is a canyon).
        canyon = 1.0 - 0.06 * np.exp(-np.clip(pts[..., 1], 0, None) / 1.5)
        return facing * vary * canyon

    def illumination(
        self, points: np.ndarray, normal: tuple[float, float, float] | None = None
    ) -> np.ndarray:
        """Irradiance at ``points (..., 3)``, about 1 on average on the floor."""
        if self.outdoor:
            return self.daylight(points, normal)
        direct = self.direct_light(points, normal) / self._light_norm
        return self.ambient + (1.0 - self.ambient) * direct

    def colour_gain(self) -> np.ndarray:
        """(3,) factor from reflectance in [0, 1] to grey levels, exposure and tint included."""
        return 255.0 * self.exposure * np.asarray(self.tint)

    def fog(self, distance_m: np.ndarray | float) -> np.ndarray:
        """Weight of the far colour at a distance."""
        return 1.0 - np.exp(-np.asarray(distance_m) / self.fog_m)


@dataclass(frozen=True)
class Platform:
    """Speed profile of the pushed platform: a mean speed with two slow sinusoidal wobbles.

    ``speed(t) = speed_mps * (1 + sum_k a_k sin(2 pi t / T_k + phi_k))``.
    """

    speed_mps: float = 0.8
    wobble: tuple[float, float] = (0.0, 0.0)
    wobble_period_s: tuple[float, float] = (7.0, 13.0)
    wobble_phase: tuple[float, float] = (0.0, 0.0)

    def speed(self, t_s: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t_s, dtype=np.float64)
        rel = np.ones_like(t)
        for a, period, phi in zip(self.wobble, self.wobble_period_s, self.wobble_phase):
            rel = rel + a * np.sin(2 * np.pi * t / period + phi)
        return self.speed_mps * rel

    def z(self, t_s: np.ndarray | float) -> np.ndarray:
        """Distance travelled since t = 0 (closed-form integral of ``speed``)."""
        t = np.asarray(t_s, dtype=np.float64)
        dist = t.copy()
        for a, period, phi in zip(self.wobble, self.wobble_period_s, self.wobble_phase):
            w = 2 * np.pi / period
            dist = dist + a * (np.cos(phi) - np.cos(w * t + phi)) / w
        return self.speed_mps * dist
