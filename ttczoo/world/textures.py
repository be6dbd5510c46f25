"""Procedural, lit surface textures of the synthetic hallway.

Each of the four planes gets one texture, rows across the plane and columns along the hallway,
periodic along z with ``PERIOD_M``. Light is baked in: the lights are fixed in the world, so the
pools of light slide through the image as the platform moves.

    floor, ceiling: rows = x + width / 2     walls: rows = y (height)     columns = z mod PERIOD_M
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ttczoo.world.scene import PERIOD_M, Hallway

__all__ = ["PLANES", "HallwayTextures", "build_textures"]

#: Plane order everywhere in the renderer.
PLANES = ("floor", "ceiling", "left_wall", "right_wall")

_FLOOR_COLOURS = {
    "tiles": [(0.78, 0.76, 0.72), (0.62, 0.62, 0.6), (0.85, 0.84, 0.8), (0.66, 0.45, 0.33)],
    "planks": [(0.55, 0.38, 0.22), (0.68, 0.52, 0.34), (0.42, 0.3, 0.2), (0.75, 0.63, 0.45)],
    "vinyl": [(0.5, 0.52, 0.55), (0.45, 0.55, 0.5), (0.7, 0.66, 0.58), (0.4, 0.45, 0.58)],
}
_WALL_COLOURS = [
    (0.9, 0.88, 0.82),
    (0.8, 0.86, 0.9),
    (0.82, 0.88, 0.8),
    (0.75, 0.75, 0.75),
    (0.92, 0.86, 0.7),
    (0.9, 0.8, 0.78),
]
_DOOR_COLOURS = [
    (0.5, 0.34, 0.2),
    (0.35, 0.35, 0.38),
    (0.2, 0.28, 0.5),
    (0.6, 0.22, 0.2),
    (0.88, 0.88, 0.86),
    (0.3, 0.45, 0.35),
]
_LIGHT_EMISSION = 2.5  # light panels saturate to white at any exposure


class HallwayTextures:
    """The four lit textures (uint8 RGB) and the hallway's far colour.

    Attributes:
        planes: ``{name: (rows, columns, 3) uint8}`` in ``PLANES`` order.
        res_m: Texels per metre across a plane.
        res_z: Texels per metre along the hallway (columns = ``PERIOD_M * res_z``).
        far_colour: (3,) float grey levels of the fully fogged distance.
    """

    def __init__(self, planes: dict[str, np.ndarray], res_m: float, res_z: float) -> None:
        self.planes = planes
        self.res_m = res_m
        self.res_z = res_z
        walls = np.concatenate([planes["left_wall"], planes["right_wall"]], 0)
        self.far_colour = 0.85 * walls.reshape(-1, 3).mean(0)


def _pick(rng: np.random.Generator, colours: list, jitter: float = 0.04) -> np.ndarray:
    base = np.asarray(colours[rng.integers(len(colours))], dtype=np.float32)
    return np.clip(base * (1 + rng.uniform(-jitter, jitter, 3)), 0, 1).astype(np.float32)


def _smooth_noise(rng: np.random.Generator, rows: int, cols: int, cell_px: float) -> np.ndarray:
    """Zero-mean, unit-ish noise blobs about ``cell_px`` texels wide, periodic along columns."""
    lr, lc = max(2, round(rows / cell_px)), max(2, round(cols / cell_px))
    low = rng.standard_normal((lr, lc)).astype(np.float32)
    big = cv2.resize(np.tile(low, (1, 3)), (3 * cols, rows), interpolation=cv2.INTER_CUBIC)
    return big[:, cols : 2 * cols]


def _periodic_cells(length: float) -> tuple[float, int]:
    """A cell length close to ``length`` that divides the period, and the cell count."""
    count = max(1, round(PERIOD_M / length))
    return PERIOD_M / count, count


def _floor(rng: np.random.Generator, style: str, a: np.ndarray, z: np.ndarray) -> np.ndarray:
    rows, cols = a.shape[0], z.shape[1]
    base = _pick(rng, _FLOOR_COLOURS[style])
    out = np.empty((rows, cols, 3), np.float32)
    if style == "tiles":
        size, nz = _periodic_cells(rng.uniform(0.3, 0.6))
        ia, iz = np.floor(a / size).astype(int), np.floor(z / size).astype(int) % nz
        jitter = rng.normal(0, 0.04, (ia.max() + 1, nz)).astype(np.float32)
        alt = base * rng.uniform(0.7, 0.85) if rng.random() < 0.35 else base
        checker = ((ia + iz) % 2 == 1)[..., None]
        out[:] = np.where(checker, alt, base) * (1 + jitter[ia, iz])[..., None]
        gap = 0.012 / size
        grout = (a / size % 1 < gap) | (z / size % 1 < gap)
        out[grout] = base * 0.55
    elif style == "planks":
        width = rng.uniform(0.1, 0.22)
        length, nz = _periodic_cells(rng.uniform(0.9, 2.0))
        ia = np.floor(a / width).astype(int)
        shift = rng.uniform(0, length, ia.max() + 1)[ia]
        pos = (z + shift) / length
        iz = np.floor(pos).astype(int) % nz
        jitter = rng.normal(0, 0.08, (ia.max() + 1, nz)).astype(np.float32)
        grain = 0.05 * _smooth_noise(rng, rows, cols * 8, 3)[:, ::8]
        out[:] = base * (1 + jitter[ia, iz] + grain)[..., None]
        joint = (a / width % 1 < 0.006 / width) | (pos % 1 < 0.008 / length)
        out[joint] = base * 0.5
    else:  # vinyl: speckled sheet with cross bands every few metres
        out[:] = base * (1 + 0.06 * _smooth_noise(rng, rows, cols, 6))[..., None]
        spacing, _ = _periodic_cells(rng.uniform(2.0, 5.0))
        band = rng.uniform(0.08, 0.25)
        out[np.broadcast_to(z % spacing < band, (rows, cols))] = _pick(rng, _FLOOR_COLOURS["vinyl"])
    out *= 1 + rng.normal(0, 0.05, (rows, cols, 1)).astype(np.float32)  # fine grain
    return out


def _wall(
    rng: np.random.Generator, style: str, colours: dict, y: np.ndarray, z: np.ndarray, height: float
) -> np.ndarray:
    rows, cols = y.shape[0], z.shape[1]
    out = np.empty((rows, cols, 3), np.float32)
    out[:] = colours["wall"]
    yy = np.broadcast_to(y, (rows, cols))
    zz = np.broadcast_to(z, (rows, cols))
    if style == "two_tone":
        out[yy < colours["dado_m"]] = colours["lower"]
        out[np.abs(yy - colours["dado_m"]) < 0.02] = colours["wall"] * 0.6
    elif style == "panels":
        spacing, _ = _periodic_cells(colours["panel_m"])
        out[zz % spacing < 0.015] *= 0.7
    elif style == "stripe":
        y0 = colours["stripe_y"]
        out[(yy > y0) & (yy < y0 + colours["stripe_h"])] = colours["lower"]
    out *= (1 + 0.025 * _smooth_noise(rng, rows, cols, 20))[..., None]
    # Doors and notice boards at random places along the wall.
    pos = rng.uniform(0, 3)
    while pos < PERIOD_M - 1.2:
        dz = zz - pos
        if rng.random() < 0.7:
            w, h = rng.uniform(0.85, 1.0), rng.uniform(2.0, 2.2)
            frame = (dz > -0.06) & (dz < w + 0.06) & (yy < h + 0.06)
            out[frame] = colours["frame"]
            leaf = (dz > 0) & (dz < w) & (yy < h)
            out[leaf] = _pick(rng, [colours["door"]], 0.06)
            handle = (np.abs(dz - 0.85 * w) < 0.04) & (np.abs(yy - 1.0) < 0.025)
            out[handle] = (0.8, 0.78, 0.7)
            pos += w + rng.uniform(1.5, 7.0)
        else:
            w, h, y0 = rng.uniform(0.4, 1.4), rng.uniform(0.3, 0.9), rng.uniform(1.1, 1.5)
            board = (dz > 0) & (dz < w) & (yy > y0) & (yy < y0 + h)
            out[board] = rng.uniform(0.15, 0.95, 3)
            pos += w + rng.uniform(1.0, 5.0)
    out[yy < colours["skirting_m"]] = colours["skirting"]
    out[yy > height - 0.05] *= 0.8  # shadow line under the ceiling
    return out


def _ceiling(
    rng: np.random.Generator, hall: Hallway, a: np.ndarray, z: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = a.shape[0], z.shape[1]
    out = np.empty((rows, cols, 3), np.float32)
    out[:] = _pick(rng, [(0.85, 0.85, 0.83), (0.78, 0.79, 0.8), (0.9, 0.88, 0.82)])
    if rng.random() < 0.7:
        size, _ = _periodic_cells(0.6)
        grid = (a / size % 1 < 0.02) | (z / size % 1 < 0.02)
        out[grid] *= 0.8
    length, across = rng.uniform(0.6, 1.3), rng.uniform(0.15, 0.6)
    emissive = np.zeros((rows, cols), bool)
    for lx, lz in hall.lights:
        dz = (z - lz + PERIOD_M / 2) % PERIOD_M - PERIOD_M / 2
        emissive |= (np.abs(dz) < length / 2) & (np.abs(a - hall.width_m / 2 - lx) < across / 2)
    return out, emissive


def build_textures(hall: Hallway, res_m: float) -> HallwayTextures:
    """Generate, light and quantise the hallway's four textures at ``res_m`` texels per metre."""
    rng = np.random.default_rng(hall.texture_seed)
    cols = 64 * math.ceil(PERIOD_M * res_m / 64)  # divisible by the rip-map down-sampling
    res_z = cols / PERIOD_M
    z = ((np.arange(cols) + 0.5) / res_z)[None, :]

    def across(extent: float) -> np.ndarray:
        return ((np.arange(math.ceil(extent * res_m)) + 0.5) / res_m)[:, None]

    a_floor, a_wall = across(hall.width_m), across(hall.ceiling_m)
    wall_colours = {
        "wall": _pick(rng, _WALL_COLOURS),
        "lower": _pick(rng, _WALL_COLOURS + _DOOR_COLOURS),
        "door": _pick(rng, _DOOR_COLOURS),
        "frame": _pick(rng, _DOOR_COLOURS) * 0.7,
        "skirting": _pick(rng, [(0.2, 0.2, 0.2), (0.35, 0.25, 0.18), (0.5, 0.5, 0.5)]),
        "skirting_m": rng.uniform(0.07, 0.15),
        "dado_m": rng.uniform(0.85, 1.15),
        "panel_m": rng.uniform(0.9, 1.6),
        "stripe_y": rng.uniform(0.8, 1.4),
        "stripe_h": rng.uniform(0.1, 0.35),
    }
    floor = _floor(rng, hall.floor_style, a_floor, z)
    ceiling, emissive = _ceiling(rng, hall, a_floor, z)
    left = _wall(rng, hall.wall_style, wall_colours, a_wall, z, hall.ceiling_m)
    right = _wall(rng, hall.wall_style, wall_colours, a_wall, z, hall.ceiling_m)

    def light(shape: tuple[int, int], to_world, normal) -> np.ndarray:
        # Light varies slowly: evaluate on a coarse grid and interpolate.
        cr, cc = max(2, shape[0] // 4), cols // 4
        ca = ((np.arange(cr) + 0.5) * shape[0] / cr / res_m)[:, None]
        cz = ((np.arange(cc) + 0.5) * cols / cc / res_z)[None, :]
        coarse = hall.illumination(to_world(ca, cz), normal).astype(np.float32)
        return cv2.resize(coarse, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)

    def grid(x, y, zz):
        return np.stack(np.broadcast_arrays(x, y, zz), -1)

    w2 = hall.width_m / 2
    lit = {
        "floor": floor
        * light(floor.shape[:2], lambda a, zz: grid(a - w2, 0.0, zz), (0, 1, 0))[..., None],
        # The ceiling only gets bounced light; brighter around the lamps.
        "ceiling": ceiling
        * (
            0.5
            + 0.2
            * light(ceiling.shape[:2], lambda a, zz: grid(a - w2, hall.ceiling_m - 0.8, zz), None)
        )[..., None],
        "left_wall": left
        * light(left.shape[:2], lambda a, zz: grid(-w2, a, zz), (1, 0, 0))[..., None],
        "right_wall": right
        * light(right.shape[:2], lambda a, zz: grid(w2, a, zz), (-1, 0, 0))[..., None],
    }
    lit["ceiling"][emissive] = _LIGHT_EMISSION
    gain = hall.colour_gain().astype(np.float32)
    planes = {k: np.clip(v * gain + 0.5, 0, 255).astype(np.uint8) for k, v in lit.items()}
    return HallwayTextures({k: planes[k] for k in PLANES}, res_m, res_z)
