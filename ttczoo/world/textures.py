"""Procedural, lit surface textures of the synthetic hallway.

Each of the four planes gets one texture, rows across the plane and columns along the hallway,
periodic along z with ``PERIOD_M``. Light is baked in: the lights are fixed in the world, so the
pools of light slide through the image as the platform moves.

    floor, ceiling: rows = x + width / 2     walls: rows = y (height)     columns = z mod PERIOD_M

The hallway's ``environment`` picks the kind of place: a ``corridor`` (ceiling lights), an
``open_hall`` (larger light panels over a wide concourse) or a ``walkway`` outdoors, where the
ceiling plane is the sky (unlit, no lamps), the walls are facades whose rooflines let the sky show
above them, and daylight replaces the lamps. ``Hallway.openings`` are painted as dark recesses
(doorways with a frame, or side passages) exactly at the texels they cover.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ttczoo.world.scene import DOORWAY_MAX_M, PERIOD_M, Hallway

__all__ = ["PLANES", "HallwayTextures", "build_textures"]

#: Plane order everywhere in the renderer.
PLANES = ("floor", "ceiling", "left_wall", "right_wall")

_FLOOR_COLOURS = {
    "tiles": [(0.78, 0.76, 0.72), (0.62, 0.62, 0.6), (0.85, 0.84, 0.8), (0.66, 0.45, 0.33)],
    "planks": [(0.55, 0.38, 0.22), (0.68, 0.52, 0.34), (0.42, 0.3, 0.2), (0.75, 0.63, 0.45)],
    "vinyl": [(0.5, 0.52, 0.55), (0.45, 0.55, 0.5), (0.7, 0.66, 0.58), (0.4, 0.45, 0.58)],
    "stone": [(0.74, 0.71, 0.66), (0.58, 0.58, 0.58), (0.8, 0.76, 0.68), (0.48, 0.47, 0.47)],
    "paving": [(0.6, 0.58, 0.55), (0.55, 0.38, 0.3), (0.5, 0.5, 0.5), (0.66, 0.6, 0.5)],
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

_BRICK_COLOURS = [(0.55, 0.27, 0.2), (0.62, 0.36, 0.26), (0.45, 0.25, 0.2), (0.72, 0.6, 0.45)]
_RENDER_COLOURS = [
    (0.88, 0.84, 0.74),
    (0.85, 0.72, 0.55),
    (0.86, 0.7, 0.66),
    (0.92, 0.91, 0.88),
    (0.7, 0.72, 0.72),
    (0.75, 0.8, 0.72),
]
_SIGN_COLOURS = [
    (0.75, 0.15, 0.12),
    (0.12, 0.3, 0.6),
    (0.1, 0.45, 0.3),
    (0.9, 0.7, 0.15),
    (0.15, 0.15, 0.17),
    (0.92, 0.92, 0.9),
    (0.55, 0.2, 0.5),
]
#: Zenith colours of the sky (radiance in reflectance units): clear, pale, overcast.
_SKY_COLOURS = [(0.36, 0.56, 0.86), (0.5, 0.66, 0.88), (0.62, 0.68, 0.76), (0.42, 0.6, 0.8)]
_HAZE = (0.8, 0.85, 0.9)


class HallwayTextures:
    """The four lit textures (uint8 RGB) and the hallway's far colour.

    Attributes:
        planes: ``{name: (rows, columns, 3) uint8}`` in ``PLANES`` order.
        res_m: Texels per metre across a plane.
        res_z: Texels per metre along the hallway (columns = ``PERIOD_M * res_z``).
        far_colour: (3,) float grey levels of the fully fogged distance (by default a shade of
            the walls' mean; outdoors a bright haze).
    """

    def __init__(
        self,
        planes: dict[str, np.ndarray],
        res_m: float,
        res_z: float,
        far_colour: np.ndarray | None = None,
    ) -> None:
        self.planes = planes
        self.res_m = res_m
        self.res_z = res_z
        if far_colour is None:
            walls = np.concatenate([planes["left_wall"], planes["right_wall"]], 0)
            far_colour = 0.85 * walls.reshape(-1, 3).mean(0)
        self.far_colour = np.asarray(far_colour, dtype=np.float64)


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


def _stripes(x: np.ndarray, period: float, width: float, texel: float) -> np.ndarray:
    """Share of each texel (centre ``x``, size ``texel``) covered by ``[k period, k period + w)``.

    Box-filtered, so thin joints and mortar lines fade instead of aliasing.
    """

    def integral(t: np.ndarray) -> np.ndarray:
        return np.floor(t / period) * width + np.minimum(t % period, width)

    return ((integral(x + texel / 2) - integral(x - texel / 2)) / texel).astype(np.float32)


def _inside(x: np.ndarray, lo: float | np.ndarray, hi: float | np.ndarray, texel: float):
    """Box-filtered share of each texel inside ``[lo, hi)``."""
    return (np.clip((x - lo) / texel + 0.5, 0, 1) * np.clip((hi - x) / texel + 0.5, 0, 1)).astype(
        np.float32
    )


def _blend(out: np.ndarray, cover: np.ndarray, colour) -> None:
    """``out = out (1 - cover) + colour cover`` in place; ``colour`` (3,) or like ``out``."""
    c = cover[..., None] if cover.ndim == out.ndim - 1 else cover
    out += (np.asarray(colour, np.float32) - out) * c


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
    elif style == "vinyl":  # speckled sheet with cross bands every few metres
        out[:] = base * (1 + 0.06 * _smooth_noise(rng, rows, cols, 6))[..., None]
        spacing, _ = _periodic_cells(rng.uniform(2.0, 5.0))
        band = rng.uniform(0.08, 0.25)
        out[np.broadcast_to(z % spacing < band, (rows, cols))] = _pick(rng, _FLOOR_COLOURS["vinyl"])
    elif style == "stone":
        _stone_floor(rng, out, base, a, z)
    else:
        _paving_floor(rng, out, base, a, z)
    out *= 1 + rng.normal(0, 0.05, (rows, cols, 1)).astype(np.float32)  # fine grain
    return out


def _cell_jitter(rng: np.random.Generator, ia: np.ndarray, iz: np.ndarray, std: float, nz: int):
    table = rng.normal(0, std, (int(ia.max()) + 1, nz)).astype(np.float32)
    return table[ia, iz % nz]


def _stone_floor(rng, out: np.ndarray, base: np.ndarray, a: np.ndarray, z: np.ndarray) -> None:
    """Large polished stone slabs in running bond, mottled, some of a second stone."""
    rows, cols = out.shape[:2]
    texel_a, texel_z = 1 / _res(a), PERIOD_M / cols
    length, nz = _periodic_cells(rng.uniform(0.6, 1.2))
    across = length * rng.uniform(0.5, 1.0)
    ia = np.floor(a / across).astype(int)
    pos = z / length + 0.5 * (ia % 2)
    iz = np.floor(pos).astype(int) % nz
    second = base * rng.uniform(0.8, 1.15) * (1 + rng.uniform(-0.03, 0.03, 3)).astype(np.float32)
    share = rng.uniform(0.0, 0.4)
    pick = _cell_jitter(rng, ia, iz, 1.0, nz) > 1.0 - 2 * share  # ~ share of the slabs
    colour = np.where(pick[..., None], second, base)
    mottle = 0.06 * _smooth_noise(rng, rows, cols, 6) + 0.03 * _smooth_noise(rng, rows, cols, 2)
    out[:] = colour * (1 + _cell_jitter(rng, ia, iz, 0.05, nz) + mottle)[..., None]
    joint = np.maximum(
        _stripes(np.broadcast_to(a, (rows, cols)), across, 0.01, texel_a),
        _stripes(pos * length, length, 0.01, texel_z),
    )
    _blend(out, joint, base * 0.55)


def _res(a: np.ndarray) -> float:
    """Texels per metre of an ``across`` coordinate column ``(rows, 1)`` of texel centres."""
    return 1.0 / float(a[1, 0] - a[0, 0]) if a.shape[0] > 1 else 1.0 / (2 * float(a[0, 0]))


def _paving_floor(rng, out: np.ndarray, base: np.ndarray, a: np.ndarray, z: np.ndarray) -> None:
    """Outdoor ground: brick pavers, concrete slabs or asphalt, with gutters along the facades."""
    rows, cols = out.shape[:2]
    texel_a, texel_z = 1 / _res(a), PERIOD_M / cols
    aa = np.broadcast_to(a, (rows, cols))
    kind = int(rng.integers(3))
    if kind == 0:  # pavers, 2:1, running bond across the path, several shades
        length, nz = _periodic_cells(rng.uniform(0.18, 0.24))
        across = length * 2
        ia = np.floor(a / across).astype(int)
        pos = z / length + 0.5 * (ia % 2)
        iz = np.floor(pos).astype(int) % nz
        shades = np.stack([base * rng.uniform(0.75, 1.15) for _ in range(3)])
        shades[2] = _pick(rng, _FLOOR_COLOURS["paving"], 0.03) if rng.random() < 0.5 else shades[2]
        which = np.clip((_cell_jitter(rng, ia, iz, 1.0, nz) + 1.5).astype(int), 0, 2)
        out[:] = shades[which] * (1 + _cell_jitter(rng, ia, iz, 0.06, nz))[..., None]
        joint = np.maximum(
            _stripes(aa, across, 0.008, texel_a), _stripes(pos * length, length, 0.008, texel_z)
        )
        _blend(out, joint, base * 0.6)
    elif kind == 1:  # concrete slabs
        size, nz = _periodic_cells(rng.uniform(0.4, 0.7))
        ia, iz = np.floor(a / size).astype(int), np.floor(z / size).astype(int) % nz
        grey = np.float32(rng.uniform(0.5, 0.68))
        out[:] = grey * (1 + _cell_jitter(rng, ia, iz, 0.05, nz))[..., None]
        out *= (1 + 0.07 * _smooth_noise(rng, rows, cols, 10))[..., None]
        joint = np.maximum(
            _stripes(aa, size, 0.01, texel_a),
            _stripes(np.broadcast_to(z, aa.shape), size, 0.01, texel_z),
        )
        _blend(out, joint, np.full(3, grey * 0.6, np.float32))
    else:  # asphalt: dark, speckled, a few lighter patches of repair
        grey = np.float32(rng.uniform(0.24, 0.34))
        out[:] = grey
        out *= (
            1
            + 0.08 * _smooth_noise(rng, rows, cols, 12)
            + 0.1 * _smooth_noise(rng, rows, cols, 1.5)
        )[..., None]
        patch = _smooth_noise(rng, rows, cols, 40) > 1.4
        out[patch] *= 1.15
    # Gutters / kerb lines along both facades.
    gutter = rng.uniform(0.12, 0.25)
    edge = np.minimum(aa, aa.max() + aa.min() - aa)
    cover = np.clip((gutter - edge) / texel_a + 0.5, 0, 1)
    _blend(out, cover, 0.6 * out.mean((0, 1)))


def _doors_and_boards(rng: np.random.Generator, out, colours, yy, zz, outdoor: bool) -> None:
    """Doors and notice boards (outdoors: shop signs) at random places (``openings is None``)."""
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
            if outdoor:
                w, h, y0, colour = _sign(rng)
            else:
                w, h, y0 = rng.uniform(0.4, 1.4), rng.uniform(0.3, 0.9), rng.uniform(1.1, 1.5)
                colour = None
            board = (dz > 0) & (dz < w) & (yy > y0) & (yy < y0 + h)
            out[board] = rng.uniform(0.15, 0.95, 3) if colour is None else colour
            pos += w + rng.uniform(1.0, 5.0)


def _sign(rng: np.random.Generator) -> tuple[float, float, float, np.ndarray]:
    """A shop sign over a ground floor: width, height, bottom, colour."""
    w, h, y0 = rng.uniform(1.2, 3.0), rng.uniform(0.35, 0.6), rng.uniform(2.5, 2.9)
    return w, h, y0, _pick(rng, _SIGN_COLOURS, 0.08)


def _boards(
    rng: np.random.Generator, out, yy, zz, spans: list[tuple[float, float]], outdoor: bool
) -> None:
    """Notice boards (outdoors: shop signs) only, clear of the openings' ``spans`` (z0, z1)."""
    pos = rng.uniform(0, 3)
    while pos < PERIOD_M - 1.2:
        if outdoor:
            w, h, y0, colour = _sign(rng)
        else:
            w, h, y0 = rng.uniform(0.4, 1.4), rng.uniform(0.3, 0.9), rng.uniform(1.1, 1.5)
            colour = rng.uniform(0.15, 0.95, 3)
        clear = all(
            (pos - z1 + PERIOD_M / 2) % PERIOD_M - PERIOD_M / 2 > 0.15
            or (z0 - pos - w + PERIOD_M / 2) % PERIOD_M - PERIOD_M / 2 > 0.15
            for z0, z1 in spans
        )
        if clear:
            dz = zz - pos
            out[(dz > 0) & (dz < w) & (yy > y0) & (yy < y0 + h)] = colour
        pos += w + rng.uniform(1.5, 5.0)


def _segments(rng: np.random.Generator, mean_m: float, z: np.ndarray):
    """Random segments tiling the period (buildings, shop units).

    Returns ``(index (cols,), local z within the segment (cols,), lengths (n,))``.
    """
    n = max(2, round(PERIOD_M / mean_m))
    lengths = rng.uniform(0.6, 1.4, n)
    lengths *= PERIOD_M / lengths.sum()
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    offset = rng.uniform(0, PERIOD_M)
    zl = (z[0] - offset) % PERIOD_M
    idx = np.clip(np.searchsorted(starts, zl, side="right") - 1, 0, n - 1)
    return idx, (zl - starts[idx]).astype(np.float32), lengths


def _shop_fronts(rng: np.random.Generator, out, colours, yy, zz, height, texel) -> None:
    """``glass``: storeys of shop fronts: piers, glazing with mullions, sign boards."""
    rows, cols = out.shape[:2]
    tz, ty = texel
    idx, lz, lengths = _segments(rng, rng.uniform(4.5, 8.0), zz[:1])
    n = len(lengths)
    pier = rng.uniform(0.25, 0.5)
    storey = min(height, rng.uniform(3.6, 5.0))
    riser, fascia = rng.uniform(0.1, 0.35), rng.uniform(0.45, 0.75)
    glaze_top = storey - fascia - rng.uniform(0.3, 0.8)
    metal = _pick(rng, [(0.2, 0.2, 0.22), (0.78, 0.78, 0.76), (0.35, 0.3, 0.25)])
    pier_colour = _pick(rng, _WALL_COLOURS + [(0.6, 0.58, 0.55), (0.45, 0.44, 0.42)])
    mull_n = np.maximum(1, np.round((lengths - pier) / rng.uniform(1.0, 2.0, n))).astype(int)
    mull_sp = ((lengths - pier) / mull_n)[idx]
    # Shop interiors: a muted colour each, some brightly lit, shelves and goods.
    hue = rng.uniform(0.0, 1.0, (n, 3)).astype(np.float32)
    inner = (0.3 + 0.3 * hue) * rng.uniform(0.6, 1.25, (n, 1)).astype(np.float32)
    shelf = rng.uniform(0.35, 0.6)
    signs = np.stack([_pick(rng, _SIGN_COLOURS, 0.08) for _ in range(n)])
    letters = np.stack([_pick(rng, _SIGN_COLOURS, 0.08) for _ in range(n)])
    blobs = _smooth_noise(rng, rows, cols, 0.35 / ty)
    in_glass_z = _inside(lz, pier, lengths[idx], tz)[None]
    mull = _stripes((lz - pier) % mull_sp, mull_sp, 0.05, tz)[None]
    for k in range(max(1, int(height // storey) + 1)):
        y0 = k * storey
        if y0 + riser + 1.0 > height:
            break
        gy = _inside(yy, y0 + riser, min(y0 + glaze_top, height), ty)
        fy = _inside(yy, y0 + glaze_top, min(y0 + glaze_top + fascia, height), ty)
        # Glazing: the lit shop behind (blotchy goods) with the sky's reflection towards the top.
        t = np.clip((yy - y0 - riser) / max(glaze_top - riser, 0.1), 0, 1)
        shelves = 1 - 0.25 * _stripes(yy - y0 - riser, shelf, 0.05, ty)
        shop = inner[idx][None] * ((1 + 0.12 * blobs) * shelves * (0.8 + 0.35 * t))[..., None]
        glass = shop * (0.8 - 0.3 * t[..., None]) + np.float32(0.6) * (0.12 + 0.3 * t[..., None])
        _blend(out, gy * in_glass_z, glass)
        _blend(out, gy * in_glass_z * mull, metal)
        _blend(out, _inside(yy, y0, y0 + riser, ty) * in_glass_z, metal * 0.8)
        # The sign: a band in the shop's colour with a row of "letters" in the middle.
        _blend(out, fy * in_glass_z, signs[idx][None])
        mid = _inside(lz, pier + 0.25 * lengths[idx], 0.75 * lengths[idx], tz)[None]
        ly = _inside(yy, y0 + glaze_top + 0.3 * fascia, y0 + glaze_top + 0.7 * fascia, ty)
        glyph = _stripes(lz, 0.16, 0.1, tz)[None]
        _blend(out, fy * ly * mid * glyph, letters[idx][None])
        if k > 0:  # the gallery's slab edge
            _blend(out, _inside(yy, y0 - 0.35, y0, ty), np.float32(0.62) * colours["wall"])
    _blend(out, np.broadcast_to(_inside(lz, 0.0, pier, tz)[None], (rows, cols)), pier_colour)


def _buildings(rng: np.random.Generator, hall: Hallway, zz: np.ndarray) -> dict:
    """Buildings along one side: per column index, local z, length and roofline."""
    idx, lz, lengths = _segments(rng, rng.uniform(7.0, 14.0), zz[:1])
    n = len(lengths)
    top = hall.ceiling_m
    if hall.outdoor:
        low = max(min(top, 3.5), 0.55 * top)
        roofs = rng.uniform(low, top, n)
        roofs[rng.integers(n)] = top  # at least one reaches the sky plane
    else:
        roofs = np.full(n, top)
    return {"idx": idx, "lz": lz, "lengths": lengths, "roofs": roofs.astype(np.float32), "n": n}


def _facades(rng: np.random.Generator, out, colours, yy, zz, height, texel, style, b) -> None:
    """``brick`` / ``facade``: building fronts with a grid of windows, of brick or render."""
    rows, cols = out.shape[:2]
    tz, ty = texel
    idx, lz, n = b["idx"], b["lz"], b["n"]
    length, roof = b["lengths"][idx], b["roofs"][idx]
    is_brick = rng.random(n) < (0.75 if style == "brick" else 0.25)
    palette = np.stack(
        [_pick(rng, _BRICK_COLOURS if br else _RENDER_COLOURS, 0.06) for br in is_brick]
    )
    colour = palette[idx][None]
    out[:] = colour
    out *= (1 + 0.035 * _smooth_noise(rng, rows, cols, 0.6 / ty))[..., None]  # render
    # Brick bond: courses of 75 mm, bricks of 225 mm, half-brick offset, mortar lines.
    brick_len, nbr = _periodic_cells(0.225)
    table = rng.normal(0, 0.07, (64, nbr)).astype(np.float32)
    mortar_colour = _pick(rng, [(0.72, 0.7, 0.66), (0.5, 0.48, 0.45)])
    bc = np.flatnonzero(is_brick[idx])
    if bc.size:
        yb, zb = yy[:, bc], zz[:, bc]
        course = np.floor(yb / 0.075).astype(int)
        zs = zb + 0.5 * brick_len * (course % 2)
        bid = np.floor(zs / brick_len).astype(int) % nbr
        brick = colour[:, bc] * (1 + table[course % 64, bid])[..., None]
        mortar = np.maximum(_stripes(yb, 0.075, 0.01, ty), _stripes(zs, brick_len, 0.01, tz))
        out[:, bc] = brick + (mortar_colour - brick) * mortar[..., None]
    # Storeys and windows.
    ground = rng.uniform(3.2, 4.2, n)[idx][None]
    storey = rng.uniform(2.9, 3.5, n)[idx][None]
    win_w = rng.uniform(0.9, 1.5, n)[idx]
    win_h = np.minimum(rng.uniform(1.3, 1.8, n)[idx][None], storey - 1.2)
    bay = np.maximum(win_w + 0.6, rng.uniform(2.2, 3.4, n)[idx])
    bays = np.floor((length - 0.8) / bay)
    first = (length - bays * bay) / 2
    ib = np.floor((lz - first) / bay)
    wz = lz - first - ib * bay - (bay - win_w) / 2
    col_ok = ((ib >= 0) & (ib < bays)).astype(np.float32)
    s = np.floor((yy - ground) / storey)
    ys = np.where(yy < ground, yy, yy - ground - s * storey)
    sill = np.where(yy < ground, 1.0, 0.9)
    wh = np.where(yy < ground, np.minimum(ground - 1.6, 1.8), win_h)
    level_top = np.where(yy < ground, ground, ground + (s + 1) * storey)
    row_ok = (level_top <= roof[None] - 0.3) | (yy < ground)
    frame_w = 0.07
    frame_colour = _pick(rng, [(0.92, 0.92, 0.9), (0.2, 0.2, 0.2), (0.45, 0.32, 0.2)])
    outer = (
        _inside(wz, -frame_w, win_w + frame_w, tz)[None]
        * _inside(ys, sill - frame_w, sill + wh + frame_w, ty)
        * col_ok[None]
        * row_ok
    )
    glass_c = (
        _inside(wz, 0, win_w, tz)[None] * _inside(ys, sill, sill + wh, ty) * col_ok[None] * row_ok
    )
    _blend(out, outer, frame_colour)
    mood = rng.uniform(0, 1, 97).astype(np.float32)
    key = (
        idx[None] * 31 + (np.where(yy < ground, -1, s) + 2).astype(int) * 7 + ib[None].astype(int)
    ) % 97
    lit = mood[key]
    t = np.clip((ys - sill) / np.maximum(wh, 0.1), 0, 1)
    dark = np.array([0.16, 0.19, 0.23], np.float32)
    sky = np.array([0.5, 0.57, 0.66], np.float32)
    warm = np.array([0.75, 0.62, 0.42], np.float32)
    glass = dark + (sky - dark) * (t * (0.3 + 0.6 * lit))[..., None]
    glass = np.where((lit > 0.85)[..., None], warm * (0.8 + 0.2 * t[..., None]), glass)
    _blend(out, glass_c, glass)
    ledge = (
        _inside(wz, -frame_w - 0.05, win_w + frame_w + 0.05, tz)[None]
        * _inside(ys, sill - frame_w - 0.06, sill - frame_w, ty)
        * col_ok[None]
        * row_ok
    )
    _blend(out, ledge, np.full(3, 0.82, np.float32))
    # String courses between storeys, a plinth band, edges between buildings.
    band = _inside(yy, ground - 0.18, ground, ty) + _inside(
        (yy - ground) % storey, storey - 0.12, storey, ty
    ) * (yy > ground)
    _blend(out, np.clip(band, 0, 1) * (yy < roof[None] - 0.3), colour * 0.82)
    edge = _inside(lz, 0, 0.05, tz)[None] + _inside(lz, length - 0.05, length, tz)[None]
    _blend(out, np.broadcast_to(np.clip(edge, 0, 1), (rows, cols)), colour * 0.55)


def _skyline(
    out, b: dict, yy, height: float, sky_top: np.ndarray, ty: float, rng
) -> tuple[np.ndarray, np.ndarray]:
    """Outdoors: each building gets a cornice, the sky shows above its roofline.

    Returns the sky's coverage (rows, cols) and radiance (rows, cols, 3).
    """
    roof = b["roofs"][b["idx"]][None]
    cornice = _pick(rng, [(0.85, 0.83, 0.78), (0.4, 0.38, 0.36), (0.7, 0.66, 0.6)])
    c = _inside(yy, roof - rng.uniform(0.2, 0.4), roof, ty)
    _blend(out, c, cornice)
    shade = _inside(yy, roof - 0.55, roof - 0.35, ty)
    out *= (1 - 0.25 * shade)[..., None]
    cover = np.clip((yy - roof) / ty + 0.5, 0, 1)
    low = float(roof.min())
    t = np.clip((yy - low) / max(height - low, 1e-3), 0, 1) ** 0.7
    haze = np.asarray(_HAZE, np.float32)
    radiance = haze + (sky_top - haze) * t[..., None] * np.ones_like(out)
    return cover.astype(np.float32), radiance.astype(np.float32)


def _opening(
    out: np.ndarray,
    glow: list,
    opening: tuple,
    yy: np.ndarray,
    zz: np.ndarray,
    colours: dict,
    context: dict,
    hall: Hallway,
) -> None:
    """Paint one opening (a dark recess) exactly over the texels whose centres it covers."""
    _, z0, width, height = opening
    dz = (zz - z0) % PERIOD_M
    doorway = width <= DOORWAY_MAX_M
    if doorway:
        f = 0.06
        frame = ((dz < width + f) | (dz >= PERIOD_M - f)) & (yy < height + f)
        out[frame] = colours["frame"]
    inside = (dz < width) & (yy < height)
    if not inside.any():
        return
    # Work on the rows and columns it touches (columns may wrap around the period).
    r1 = int(np.flatnonzero(inside.any(1)).max()) + 1
    r0, sel = 0, np.flatnonzero(inside.any(0))
    y = np.broadcast_to(yy, out.shape[:2])[r0:r1][:, sel]
    d = np.broadcast_to(dz, out.shape[:2])[r0:r1][:, sel]
    mask = inside[r0:r1][:, sel]
    # One-point perspective of a passage: vanishing point at eye height in the middle; each
    # texel belongs to the passage's floor, side walls or top, whichever is "nearest the mouth".
    y_vp = min(0.85, 0.5 * height)
    side = np.abs(d - width / 2) / (width / 2)
    below = np.clip((y_vp - y) / y_vp, 0, None)
    above = np.clip((y - y_vp) / max(height - y_vp, 1e-3), 0, None)
    s = np.maximum(side, np.maximum(below, above))  # 1 at the mouth, 0 at the vanishing point
    outdoor_street = hall.outdoor and not doorway
    s_back = 0.3 if doorway else 0.12
    wall, floor_c, top_c = colours["wall"], context["floor"], context["ceiling"]
    if hall.outdoor:  # a building's entrance hall, or an arcade: no lamps, a plain soffit
        top_c = wall * 0.85
    surface = np.where((side >= below) & (side >= above), 0, np.where(below >= above, 1, 2))
    base = np.stack([wall, floor_c, top_c])[surface]
    if outdoor_street:
        light = 0.55 + 0.4 * s
        back_light = 0.5
    else:
        light = 0.12 + 0.5 * s**1.3
        back_light = 0.1 + 0.5 * s_back**1.3
    interior_fog = np.float32(0.06) if not outdoor_street else np.asarray(_HAZE, np.float32) * 0.8
    colour = base * light[..., None]
    colour = colour + (interior_fog - colour) * (0.35 * (1 - s))[..., None]
    back = s < s_back
    back_colour = wall * back_light * 0.8 if not outdoor_street else np.asarray(_HAZE) * 0.7
    colour[back] = back_colour
    block = out[r0:r1][:, sel]
    block[mask] = colour[mask]
    out[r0:r1, sel] = block
    sky_cover, sky_radiance = glow
    if sky_cover is not None:
        # No sky through a doorway; a side street's top is open (the sky shows there).
        sky_b = sky_cover[r0:r1][:, sel]
        rad_b = sky_radiance[r0:r1][:, sel]
        if outdoor_street and height >= hall.ceiling_m - 1e-6:
            street_sky = (surface == 2) & mask
            sky_b[street_sky] = 1.0
            t = np.clip((y - y_vp) / max(height - y_vp, 1e-3), 0, 1)[..., None]
            grad = (
                np.asarray(_HAZE, np.float32)
                + (context["sky_top"] - np.asarray(_HAZE, np.float32)) * t**0.7
            )
            rad_b[street_sky] = grad[street_sky]
            sky_b[mask & ~street_sky] = 0.0
        else:
            sky_b[mask] = 0.0
        sky_cover[r0:r1, sel] = sky_b
        sky_radiance[r0:r1, sel] = rad_b


def _full32(y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    shape = (y.shape[0], z.shape[1])
    return (
        np.ascontiguousarray(np.broadcast_to(y.astype(np.float32), shape)),
        np.ascontiguousarray(np.broadcast_to(z.astype(np.float32), shape)),
    )


def _wall(
    rng: np.random.Generator,
    hall: Hallway,
    colours: dict,
    y: np.ndarray,
    z: np.ndarray,
    side: int,
    context: dict,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """One wall's reflectance, and outdoors the sky's coverage and radiance on it."""
    style, height = hall.wall_style, hall.ceiling_m
    rows, cols = y.shape[0], z.shape[1]
    out = np.empty((rows, cols, 3), np.float32)
    out[:] = colours["wall"]
    yy = np.broadcast_to(y, (rows, cols))
    zz = np.broadcast_to(z, (rows, cols))
    texel = (PERIOD_M / cols, 1.0 / _res(y))
    buildings = None
    if hall.outdoor or style in ("brick", "facade"):
        buildings = _buildings(rng, hall, z)
    if style == "two_tone":
        out[yy < colours["dado_m"]] = colours["lower"]
        out[np.abs(yy - colours["dado_m"]) < 0.02] = colours["wall"] * 0.6
    elif style == "panels":
        spacing, _ = _periodic_cells(colours["panel_m"])
        out[zz % spacing < 0.015] *= 0.7
    elif style == "stripe":
        y0 = colours["stripe_y"]
        out[(yy > y0) & (yy < y0 + colours["stripe_h"])] = colours["lower"]
    elif style == "glass":
        _shop_fronts(rng, out, colours, *_full32(y, z), height, texel)
    elif style in ("brick", "facade"):
        _facades(rng, out, colours, *_full32(y, z), height, texel, style, buildings)
    out *= (1 + 0.025 * _smooth_noise(rng, rows, cols, 20))[..., None]
    if hall.openings is None:
        _doors_and_boards(rng, out, colours, yy, zz, hall.outdoor)
    else:
        mine = [(z0, z0 + w) for s, z0, w, _ in hall.openings if s == side]
        _boards(rng, out, yy, zz, mine, hall.outdoor)
    skirting_m = colours["skirting_m"]
    if style in ("brick", "facade"):  # a stone plinth instead of a skirting board
        skirting_m = rng.uniform(0.25, 0.6)
        colours = {**colours, "skirting": _pick(rng, [(0.5, 0.5, 0.5), (0.62, 0.6, 0.55)])}
    out[yy < skirting_m] = colours["skirting"]
    sky_cover = sky_radiance = None
    if hall.outdoor:
        sky_cover, sky_radiance = _skyline(
            out, buildings, _full32(y, z)[0], height, context["sky_top"], texel[1], rng
        )
    else:
        out[yy > height - 0.05] *= 0.8  # shadow line under the ceiling
    for opening in hall.openings or ():
        if opening[0] == side:
            _opening(out, [sky_cover, sky_radiance], opening, yy, zz, colours, context, hall)
    return out, sky_cover, sky_radiance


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
    if hall.environment == "open_hall":  # coffers and big light panels over a concourse
        size, _ = _periodic_cells(rng.uniform(1.2, 2.4))
        coffer = (a / size % 1 < 0.04) | (z / size % 1 < 0.04)
        out[coffer] *= 0.75
        length, across = 1.6 * length + 0.4, min(1.5 * across + 0.3, hall.width_m / 4)
    emissive = np.zeros((rows, cols), bool)
    for lx, lz in hall.lights:
        dz = (z - lz + PERIOD_M / 2) % PERIOD_M - PERIOD_M / 2
        emissive |= (np.abs(dz) < length / 2) & (np.abs(a - hall.width_m / 2 - lx) < across / 2)
    return out, emissive


def _sky(
    rng: np.random.Generator, a: np.ndarray, z: np.ndarray, res_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The sky plane's radiance (blue with soft clouds) and its zenith colour."""
    rows, cols = a.shape[0], z.shape[1]
    zenith = _pick(rng, _SKY_COLOURS, 0.05)
    cover = rng.uniform(0.05, 0.6)
    # Clouds: two octaves of smooth noise, soft-thresholded; elongated along the street.
    n = _smooth_noise(rng, rows, cols, 5.0 * res_m) + 0.5 * _smooth_noise(
        rng, rows, cols, 1.6 * res_m
    )
    thresh = np.quantile(n, 1 - cover)
    c = np.clip((n - thresh) / 0.6, 0, 1) ** 1.5
    cloud = _pick(rng, [(0.93, 0.93, 0.94), (0.85, 0.86, 0.88), (0.78, 0.8, 0.83)], 0.02)
    shade = (1 - 0.12 * np.clip(n - thresh - 0.6, 0, 1))[..., None]  # thicker = greyer
    out = zenith + (cloud * shade - zenith) * c[..., None]
    return out.astype(np.float32), zenith


def _sky_scale(hall: Hallway) -> float:
    return min(1.0, 240.0 / float((np.asarray(_HAZE) * hall.colour_gain()).max()))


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
    if hall.outdoor:
        ceiling, sky_top = _sky(rng, a_floor, z, res_m)
        emissive = None
    else:
        ceiling, emissive = _ceiling(rng, hall, a_floor, z)
        sky_top = None
    context = {
        "floor": floor.reshape(-1, 3).mean(0),
        "ceiling": ceiling.reshape(-1, 3).mean(0),
        "sky_top": sky_top,
    }
    left, left_sky, left_rad = _wall(rng, hall, wall_colours, a_wall, z, -1, context)
    right, right_sky, right_rad = _wall(rng, hall, wall_colours, a_wall, z, 1, context)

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
        "left_wall": left
        * light(left.shape[:2], lambda a, zz: grid(-w2, a, zz), (1, 0, 0))[..., None],
        "right_wall": right
        * light(right.shape[:2], lambda a, zz: grid(w2, a, zz), (-1, 0, 0))[..., None],
    }
    if hall.outdoor:
        # The sky shines by itself (no lamps); at high exposures it is kept off saturation so
        # the haze it fades into stays a colour (and the renderer's sums stay below 255).
        sky_scale = _sky_scale(hall)
        lit["ceiling"] = ceiling * sky_scale
        for name, cover, radiance in (
            ("left_wall", left_sky, left_rad),
            ("right_wall", right_sky, right_rad),
        ):
            _blend(lit[name], cover, radiance * sky_scale)
    else:
        # The ceiling only gets bounced light; brighter around the lamps.
        lit["ceiling"] = (
            ceiling
            * (
                0.5
                + 0.2
                * light(
                    ceiling.shape[:2], lambda a, zz: grid(a - w2, hall.ceiling_m - 0.8, zz), None
                )
            )[..., None]
        )
        lit["ceiling"][emissive] = _LIGHT_EMISSION
    gain = hall.colour_gain().astype(np.float32)
    planes = {k: np.clip(v * gain + 0.5, 0, 255).astype(np.uint8) for k, v in lit.items()}
    far = None
    if hall.outdoor:  # aerial perspective: the distance fades into a bright haze
        far = 0.95 * np.asarray(_HAZE) * hall.colour_gain() * _sky_scale(hall)
    elif hall.environment == "open_hall":  # a bright concourse: all its surfaces, not the walls
        far = 0.85 * np.concatenate([p.reshape(-1, 3) for p in planes.values()]).mean(0)
    return HallwayTextures({k: planes[k] for k in PLANES}, res_m, res_z, far)
