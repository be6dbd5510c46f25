"""Background renderer of the synthetic hallway.

The camera never turns or moves sideways, so each pixel's ray hits the same plane at the same
forward offset in every frame; only the platform's distance along the hallway changes. The rays
are traced once per camera and a frame is a texture gather shifted by the distance travelled:

    once:       pixel -> plane, row (across), column offset (along), rip-map level, fog
    per frame:  colour = A * bilinear(texture[level], row, offset + z_platform) + B

Textures are stored as rip-maps (down-sampled separately across and along the hallway) and a
pixel reads the level matching its footprint, so the far floor does not alias or shimmer.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ttczoo.world.scene import PERIOD_M, Camera, Hallway
from ttczoo.world.textures import PLANES, build_textures

__all__ = ["HallwayRenderer", "texture_resolution", "RIP_LEVELS"]

#: Down-sampling levels per axis (level k averages 2**k texels).
RIP_LEVELS = 7


def texture_resolution(image_size: int) -> float:
    """Texels per metre that keep the nearest floor about one texel per pixel."""
    return float(np.clip(round(0.45 * image_size), 12, 64))


def _half_cols(x: np.ndarray) -> np.ndarray:
    # [1 3 3 1] / 8 filter centred between texels 2j and 2j+1, wrapping along the hallway.
    y = np.roll(x, 1, 1) + 3 * x + 3 * np.roll(x, -1, 1) + np.roll(x, -2, 1)
    return y[:, ::2] / 8


def _half_rows(x: np.ndarray) -> np.ndarray:
    n = x.shape[0]
    if n == 1:
        return x
    even = n + n % 2
    p = np.pad(x, ((1, 1 + n % 2), (0, 0), (0, 0)), mode="edge")
    return (
        p[0:even:2] + 3 * p[1 : even + 1 : 2] + 3 * p[2 : even + 2 : 2] + p[3 : even + 3 : 2]
    ) / 8


class _Atlas:
    """All rip-map levels of all planes in one flat ``(texels, 3)`` uint8 array."""

    def __init__(self, hall: Hallway, res_m: float) -> None:
        tex = build_textures(hall, res_m)
        self.res_m, self.res_z, self.far_colour = tex.res_m, tex.res_z, tex.far_colour
        self.cols = tex.planes["floor"].shape[1]
        self.offset = np.zeros((len(PLANES), RIP_LEVELS, RIP_LEVELS), np.int64)
        self.rows = np.zeros((len(PLANES), RIP_LEVELS), np.int64)
        chunks, start = [], 0
        for p, name in enumerate(PLANES):
            by_rows = tex.planes[name].astype(np.float32)
            for kr in range(RIP_LEVELS):
                self.rows[p, kr] = by_rows.shape[0]
                level = by_rows
                for kz in range(RIP_LEVELS):
                    self.offset[p, kr, kz] = start
                    chunk = np.clip(level + 0.5, 0, 255).astype(np.uint8).reshape(-1, 3)
                    chunks.append(chunk)
                    start += chunk.shape[0]
                    level = _half_cols(level)
                by_rows = _half_rows(by_rows)
        self.flat = np.concatenate(chunks, 0)


@lru_cache(maxsize=2)
def _atlas(hall: Hallway, res_m: float) -> _Atlas:
    # Left and right cameras of one recording share the textures.
    return _Atlas(hall, res_m)


class HallwayRenderer:
    """Renders the empty hallway seen by one camera at any platform position.

    Args:
        hall: The hallway.
        camera: The camera (its pose relative to the platform).
        res_m: Texels per metre; defaults to ``texture_resolution(camera.image_size)``.
    """

    def __init__(self, hall: Hallway, camera: Camera, res_m: float | None = None) -> None:
        self.hall, self.camera = hall, camera
        self._atlas = atlas = _atlas(hall, res_m or texture_resolution(camera.image_size))
        self._flat = atlas.flat
        self.far_colour = atlas.far_colour.astype(np.float32)
        size = camera.canvas_size
        uv = np.arange(size) + 0.5
        u, v = (a.ravel() - size / 2 for a in np.meshgrid(uv, uv))
        r2 = (u**2 + v**2) / (size**2 / 2)
        self._vignette = (1 - hall.vignette * r2).reshape(size, size)
        centre = self._trace(u, v)
        # Plane boundaries are the only hard edges of the background: supersample those pixels
        # 2x2 so the wall-floor lines are anti-aliased like the people.
        offsets = [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)]
        sub_planes = np.stack([self._trace(u + du, v + dv, plane_only=True) for du, dv in offsets])
        edge = np.flatnonzero((sub_planes != sub_planes[0]).any(0))
        subs = [self._trace(u[edge] + du, v[edge] + dv) for du, dv in offsets]
        self._edge = edge
        sm = {k: np.concatenate([centre[k]] + [s[k] for s in subs]) for k in centre}
        self._ncols = sm["ncols"].astype(np.int32)
        self._col, self._scale, self._b = sm["col"], sm["scale"], sm["b"]
        self._base = np.stack([sm["base0"], sm["base1"]]).astype(np.int32)  # rows r0, r1
        self._a = np.stack([sm["a0"], sm["a1"]])  # row weights times light and fog
        self.plane = centre["plane"].reshape(size, size)
        self.depth_m = centre["depth"].reshape(size, size)

    def _trace(self, u: np.ndarray, v: np.ndarray, plane_only: bool = False) -> dict | np.ndarray:
        """Per-sample gather parameters of rays through pixel offsets ``(u, v)`` from centre."""
        hall, camera, atlas = self.hall, self.camera, self._atlas
        f, rot, c = camera.focal_px, camera.rotation, camera.offset
        d = np.stack([u / f, -v / f, np.ones_like(u)], 1) @ rot.T
        w2 = hall.width_m / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            ts = np.stack(
                [
                    np.where(d[:, 1] < 0, -c[1] / d[:, 1], np.inf),
                    np.where(d[:, 1] > 0, (hall.ceiling_m - c[1]) / d[:, 1], np.inf),
                    np.where(d[:, 0] < 0, (-w2 - c[0]) / d[:, 0], np.inf),
                    np.where(d[:, 0] > 0, (w2 - c[0]) / d[:, 0], np.inf),
                ],
                1,
            )
        plane = np.argmin(ts, 1)
        if plane_only:
            return plane
        idx = np.arange(len(plane))
        t = np.minimum(ts[idx, plane], 1e4)
        hit = c + t[:, None] * d
        normals = np.array([[0, 1, 0], [0, -1, 0], [1, 0, 0], [-1, 0, 0]], np.float64)[plane]
        across_axis = np.where(plane < 2, 0, 1)  # x on floor/ceiling, y on walls
        across = np.where(plane < 2, hit[:, 0] + w2, hit[:, 1])

        # Footprint of one pixel on the plane: dp/du = t (dd/du - (n.dd/du)/(n.d) d).
        nd = np.einsum("ij,ij->i", normals, d)
        fp_a, fp_z = np.zeros_like(t), np.zeros_like(t)
        for dd in (rot[:, 0] / f, -rot[:, 1] / f):
            dp = t[:, None] * (dd - (normals @ dd / nd)[:, None] * d)
            fp_a = np.maximum(fp_a, np.abs(dp[idx, across_axis]))
            fp_z = np.maximum(fp_z, np.abs(dp[:, 2]))
        kr = np.clip(np.round(np.log2(np.maximum(fp_a * atlas.res_m, 1))), 0, RIP_LEVELS - 1)
        kz = np.clip(np.round(np.log2(np.maximum(fp_z * atlas.res_z, 1))), 0, RIP_LEVELS - 1)
        kr, kz = kr.astype(np.int64), kz.astype(np.int64)

        rows = atlas.rows[plane, kr]
        ra = np.maximum(across * atlas.res_m / 2.0**kr - 0.5, 0)
        r0 = np.minimum(np.floor(ra).astype(np.int64), rows - 1)
        r1 = np.minimum(r0 + 1, rows - 1)
        wr = (ra - np.floor(ra)).astype(np.float32)[:, None]
        ncols = atlas.cols >> kz
        offset = atlas.offset[plane, kr, kz]
        scale = (atlas.res_z / 2.0**kz).astype(np.float32)

        depth = t * np.linalg.norm(d, axis=1)
        fog = hall.fog(depth)
        size = camera.canvas_size
        vig = 1 - hall.vignette * (u**2 + v**2) / (size**2 / 2)
        lit = ((1 - fog) * vig)[:, None].astype(np.float32)
        return {
            "plane": plane,
            "depth": depth,
            "ncols": ncols,
            "scale": scale,
            "base0": offset + r0 * ncols,
            "base1": offset + r1 * ncols,
            "col": ((hit[:, 2] % PERIOD_M) * scale - 0.5).astype(np.float32),
            "a0": lit * (1 - wr),
            "a1": lit * wr,
            "b": ((fog * vig)[:, None] * self.far_colour + 0.5).astype(np.float32),
        }

    @property
    def vignette_map(self) -> np.ndarray:
        """(H, W) vignetting factor of each pixel."""
        return self._vignette

    def background(self, platform_z_m: float) -> np.ndarray:
        """The empty hallway as ``(H, W, 3)`` uint8 RGB with the platform at ``platform_z_m``."""
        shift = np.float32(math.fmod(platform_z_m, PERIOD_M))
        col = self._col + shift * self._scale  # in [-0.5, 2 * ncols): wrap once, no fmod
        c0f = np.floor(col)
        wz = (col - c0f)[:, None]
        c0 = c0f.astype(np.int32)
        c0 += self._ncols * ((c0 < 0).astype(np.int32) - (c0 >= self._ncols))
        c1 = c0 + 1
        c1[c1 >= self._ncols] = 0
        idx = np.concatenate([self._base + c0, self._base + c1]).ravel()  # 00, 10, 01, 11
        # One np.take of all four bilinear taps (much faster than fancy indexing).
        t = np.take(self._flat, idx, 0).reshape(4, -1, 3).astype(np.float32)
        w0, w1 = self._a * (1 - wz), self._a * wz
        out = t[0] * w0[0] + t[1] * w0[1] + t[2] * w1[0] + t[3] * w1[1] + self._b
        size, n_edge = self.camera.canvas_size, len(self._edge)
        image = out[: size * size]
        if n_edge:
            image[self._edge] = out[size * size :].reshape(4, n_edge, 3).mean(0)
        return image.astype(np.uint8).reshape(size, size, 3)
