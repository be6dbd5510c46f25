"""Obstacles of the synthetic world: boxes standing on the floor that hide what is behind them.

Like the people (``people.body_track``), an obstacle is projected for a whole recording at once
(numpy over frames); a frame is then a few cv2 calls:

    Obstacle (box) -> 8 corners -> camera frame (F, 8, 3) -> faces facing the camera, clipped
    against the near plane -> fixed-point polygons, shaded colours, depth -> ObstacleTrack
    ObstacleTrack[k] -> contact shadow, silhouette in one face's colour, the other faces

The caller orders obstacles and people by ``depth_m`` per frame (far first) and draws them in
that order with ``draw_obstacle`` / ``people.draw_body``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ttczoo.world.people import _SHIFT, NEAR_PLANE_M, _fixed
from ttczoo.world.scene import Camera, Hallway

__all__ = [
    "OBSTACLE_KINDS",
    "FACES",
    "Obstacle",
    "ObstacleTrack",
    "obstacle_track",
    "draw_obstacle",
    "obstacle_mask",
    "drawing_depths",
]

OBSTACLE_KINDS = ("pillar", "cabinet", "bench", "planter")
#: Faces a camera can see (never the bottom), in the order of ``ObstacleTrack.faces``.
FACES = ("front", "back", "left", "right", "top")
# Corner ``i`` of a box: bit 0 -> x max, bit 1 -> y max (top), bit 2 -> z max (back).
_FACE_CORNERS = np.array(
    [[0, 1, 3, 2], [4, 5, 7, 6], [0, 4, 6, 2], [1, 5, 7, 3], [2, 3, 7, 6]], np.int64
)
_FACE_NORMALS = ((0.0, 0.0, -1.0), (0.0, 0.0, 1.0), (-1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0, 1, 0))
# Besides the light: sides a little darker than the fronts, tops a little brighter (the faces
# of a box must read as different surfaces even under flat light).
_FACE_SHADE = (1.0, 1.0, 0.84, 0.84, 1.1)
_MAX_VERTS = 5  # a quad clipped by one plane
_SHADOW_MARGIN_M = 0.08
_SHADOW_DARKEN = 0.4


@dataclass(frozen=True)
class Obstacle:
    """A box standing on the floor (pillar, cabinet, bench, plant stand): it hides what is
    behind it.

    Args:
        x_m, z_m: Centre of its footprint, world coordinates.
        width_m, depth_m, height_m: Extent along x, along z, and up from the floor.
        colour: Reflectance (R, G, B) in [0, 1].
        kind: ``pillar``, ``cabinet``, ``bench`` or ``planter`` (only for descriptions).
    """

    x_m: float
    z_m: float
    width_m: float
    depth_m: float
    height_m: float
    colour: tuple[float, float, float] = (0.6, 0.6, 0.6)
    kind: str = "pillar"

    def __post_init__(self) -> None:
        if self.kind not in OBSTACLE_KINDS:
            raise ValueError(
                f"Obstacle kind must be one of {', '.join(OBSTACLE_KINDS)}; got {self.kind!r}"
            )
        if not (self.width_m > 0 and self.depth_m > 0 and self.height_m > 0):
            raise ValueError("Obstacle width_m, depth_m and height_m must be positive")
        if len(self.colour) != 3 or not all(0.0 <= c <= 1.0 for c in self.colour):
            raise ValueError(f"Obstacle colour must be 3 reflectances in [0, 1], got {self.colour}")

    @property
    def bounds(self) -> np.ndarray:
        """``(2, 3)`` min and max corner in world coordinates."""
        lo = (self.x_m - self.width_m / 2, 0.0, self.z_m - self.depth_m / 2)
        hi = (self.x_m + self.width_m / 2, self.height_m, self.z_m + self.depth_m / 2)
        return np.array([lo, hi], np.float64)

    def corners(self) -> np.ndarray:
        """``(8, 3)`` world corners; corner ``i`` takes x, y, z max where bits 0, 1, 2 are set."""
        b = self.bounds
        i = np.arange(8)
        return np.stack([b[(i >> 0) & 1, 0], b[(i >> 1) & 1, 1], b[(i >> 2) & 1, 2]], 1)


@dataclass
class ObstacleTrack:
    """One obstacle seen by one camera over a recording, everything in pixels per frame.

    Attributes:
        valid: (F,) part of the box is in front of the near plane (drawable).
        depth_m: (F,) camera-frame z of the box's nearest point (order of drawing with people:
            larger is drawn first).
        distance_m: (F,) distance from the optical centre to the nearest point of the box.
        bbox: (F, 4) x1, y1, x2, y2 of the visible faces in pixels, not clipped to the image;
            NaN where not valid.
        faces: (F, 5, 5, 2) int32 fixed-point (``_SHIFT`` bits) polygon of each face in
            ``FACES`` order, clipped against the near plane.
        counts: (F, 5) vertices of each face's polygon; 0 where the face is turned away or
            entirely behind the near plane.
        colours: (F, 5, 3) shaded grey levels of each face (light, fog, vignetting).
        shadow: (F, 5, 2) int32 fixed-point contact shadow polygon; ``shadow_counts`` (F,).
    """

    valid: np.ndarray
    depth_m: np.ndarray
    distance_m: np.ndarray
    bbox: np.ndarray
    faces: np.ndarray
    counts: np.ndarray
    colours: np.ndarray
    shadow: np.ndarray
    shadow_counts: np.ndarray

    def polygons(self, k: int) -> list[tuple[int, np.ndarray]]:
        """Frame ``k``'s drawable faces as ``(face index, (n, 2) int32 fixed-point polygon)``."""
        if not self.valid[k]:
            return []
        return [
            (f, self.faces[k, f, : self.counts[k, f]])
            for f in range(len(FACES))
            if self.counts[k, f] >= 3
        ]


def _clip_near(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clip polygons ``(F, N, 3)`` (camera frame) to ``z >= NEAR_PLANE_M`` (Sutherland-Hodgman).

    Returns ``(F, N + 1, 3)`` vertices (valid ones first, in boundary order) and counts ``(F,)``.
    """
    num, n = points.shape[:2]
    d = points[..., 2] - NEAR_PLANE_M
    inside = d >= 0
    nxt = np.roll(np.arange(n), -1)
    dn, pn = d[:, nxt], points[:, nxt]
    crosses = inside != inside[:, nxt]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, d / (d - dn), 0.0)
    cut = points + t[..., None] * (pn - points)
    cut[..., 2] = np.where(crosses, NEAR_PLANE_M, cut[..., 2])
    # Slots: vertex i, then the crossing on edge (i, i + 1): the polygon's boundary order.
    slots = np.stack([points, cut], 2).reshape(num, 2 * n, 3)
    keep = np.stack([inside, crosses], 2).reshape(num, 2 * n)
    order = np.argsort(~keep, axis=1, kind="stable")
    out = np.take_along_axis(slots, order[..., None], 1)[:, : n + 1]
    counts = np.minimum(keep.sum(1), n + 1)
    # Pad with the first vertex so the arithmetic stays finite.
    pad = np.arange(n + 1)[None] >= counts[:, None]
    out = np.where(pad[..., None], out[:, :1], out)
    return out, counts


def obstacle_track(
    obstacle: Obstacle,
    camera: Camera,
    ego_z_m: np.ndarray,
    hall: Hallway,
    far_colour: np.ndarray | None = None,
) -> ObstacleTrack:
    """Project ``obstacle`` into ``camera`` for every platform position in ``ego_z_m``.

    ``far_colour`` is the hallway's fog colour (``HallwayRenderer.far_colour``); by default it
    is looked up from the hallway's textures for this camera's resolution.
    """
    ego = np.asarray(ego_z_m, np.float64).reshape(-1)
    num = len(ego)
    rot = camera.rotation
    centre = camera.offset[None] + np.stack([np.zeros(num), np.zeros(num), ego], 1)  # (F, 3)
    corners = obstacle.corners()
    cam = (corners[None] - centre[:, None]) @ rot  # (F, 8, 3)
    bounds = obstacle.bounds
    nearest = np.clip(centre, bounds[0], bounds[1])
    distance = np.linalg.norm(nearest - centre, axis=1)
    depth = cam[..., 2].min(1)
    if far_colour is None:
        from ttczoo.world.render import _atlas, texture_resolution

        far_colour = _atlas(hall, texture_resolution(camera.image_size)).far_colour
    far = np.asarray(far_colour, np.float64)

    # A face is seen from the side its normal points to.
    c = centre
    facing = np.stack(
        [
            c[:, 2] < bounds[0, 2],
            c[:, 2] > bounds[1, 2],
            c[:, 0] < bounds[0, 0],
            c[:, 0] > bounds[1, 0],
            c[:, 1] > bounds[1, 1],
        ],
        1,
    )
    nf = len(FACES)
    faces = np.zeros((num, nf, _MAX_VERTS, 2), np.int32)
    counts = np.zeros((num, nf), np.int64)
    colours = np.zeros((num, nf, 3), np.float64)
    lo = np.full((num, 2), np.inf)
    hi = np.full((num, 2), -np.inf)
    size = getattr(camera, "canvas_size", camera.image_size)
    refl = np.asarray(obstacle.colour, np.float64)
    gain = hall.colour_gain()
    for f in range(nf):
        poly, n = _clip_near(cam[:, _FACE_CORNERS[f]])
        n = np.where(facing[:, f], n, 0)
        poly[n < 3, :, 2] = 1.0  # never drawn; keep the projection finite
        px = camera.project(poly)  # (F, 5, 2)
        real = np.arange(_MAX_VERTS)[None] < n[:, None]
        faces[:, f] = _fixed(px)
        counts[:, f] = n
        drawn = (n >= 3)[:, None, None] & real[..., None]
        lo = np.minimum(lo, np.where(drawn, px, np.inf).min(1))
        hi = np.maximum(hi, np.where(drawn, px, -np.inf).max(1))
        # Shading: light at the face's centre with its normal, vignetting there, fog with the
        # distance to it.
        mid_world = corners[_FACE_CORNERS[f]].mean(0)
        light = float(hall.illumination(mid_world[None], _FACE_NORMALS[f])[0]) * _FACE_SHADE[f]
        mid_px = np.where(real[..., None], px, 0).sum(1) / np.maximum(n, 1)[:, None]
        uv = np.clip(mid_px, 0, size) - size / 2
        vig = 1 - hall.vignette * (uv**2).sum(1) / (size**2 / 2)
        lit = np.clip(refl[None] * gain[None] * (light * vig)[:, None], 0, 255)
        fog = hall.fog(np.linalg.norm(mid_world[None] - centre, axis=1))[:, None]
        colours[:, f] = (1 - fog) * lit + fog * far[None]

    valid = (counts >= 3).any(1)
    bbox = np.concatenate([lo, hi], 1)
    bbox[~valid] = np.nan

    # Contact shadow: the footprint, a little larger, just above the floor.
    m = _SHADOW_MARGIN_M
    x0, x1 = bounds[0, 0] - m, bounds[1, 0] + m
    z0, z1 = bounds[0, 2] - m, bounds[1, 2] + m
    foot = np.array([[x0, 0.002, z0], [x1, 0.002, z0], [x1, 0.002, z1], [x0, 0.002, z1]])
    spoly, sn = _clip_near((foot[None] - centre[:, None]) @ rot)
    sn = np.where(valid, sn, 0)
    spoly[sn < 3, :, 2] = 1.0
    return ObstacleTrack(
        valid=valid,
        depth_m=depth,
        distance_m=distance,
        bbox=bbox,
        faces=faces,
        counts=counts,
        colours=colours,
        shadow=_fixed(camera.project(spoly)),
        shadow_counts=sn,
    )


def _in_image(track: ObstacleTrack, k: int, height: int, width: int) -> bool:
    if not track.valid[k]:
        return False
    x1, y1, x2, y2 = track.bbox[k]
    return not (x2 < 0 or y2 < 0 or x1 >= width or y1 >= height)


def _silhouette(polys: list[tuple[int, np.ndarray]]) -> np.ndarray:
    """The convex hull of the faces (the projection of a convex box is convex)."""
    return cv2.convexHull(np.concatenate([p for _, p in polys]).astype(np.int32))


def draw_obstacle(img: np.ndarray, track: ObstacleTrack, k: int) -> None:
    """Draw frame ``k`` of an obstacle (contact shadow, then its faces) into ``img``, anti-aliased.

    The silhouette is filled in the largest face's colour first and the other faces are drawn
    over it, so the seams between faces do not let the background through.
    """
    height, width = img.shape[:2]
    if not _in_image(track, k, height, width):
        return
    polys = track.polygons(k)
    if not polys:
        return
    n = track.shadow_counts[k]
    if n >= 3:
        poly = track.shadow[k, :n]
        lo = np.maximum((poly.min(0) >> _SHIFT) - 2, 0)
        hi = np.minimum((poly.max(0) >> _SHIFT) + 3, (width, height))
        if (hi > lo).all():
            roi = img[lo[1] : hi[1], lo[0] : hi[0]]
            mask = np.zeros(roi.shape[:2], np.uint8)
            shifted = (poly - (lo << _SHIFT)).astype(np.int32)
            cv2.fillConvexPoly(mask, shifted, 255, cv2.LINE_AA, _SHIFT)
            dark = 1.0 - _SHADOW_DARKEN / 255.0 * mask.astype(np.float32)
            roi[:] = (roi * dark[..., None]).astype(np.uint8)
    areas = [abs(cv2.contourArea(p.astype(np.float32))) for _, p in polys]
    base = int(np.argmax(areas))
    colour = tuple(float(v) for v in track.colours[k, polys[base][0]])
    cv2.fillConvexPoly(img, _silhouette(polys), colour, cv2.LINE_AA, _SHIFT)
    for i, (f, poly) in enumerate(polys):
        if i != base:
            colour = tuple(float(v) for v in track.colours[k, f])
            cv2.fillConvexPoly(img, poly, colour, cv2.LINE_AA, _SHIFT)


def obstacle_mask(track: ObstacleTrack, k: int, size: int | tuple[int, int]) -> np.ndarray | None:
    """Bool ``(H, W)`` mask of the obstacle's pixels in frame ``k`` (``size`` = side or (H, W));
    None when none of it is in the image."""
    height, width = (size, size) if np.isscalar(size) else (int(size[0]), int(size[1]))
    if not _in_image(track, k, height, width):
        return None
    polys = track.polygons(k)
    if not polys:
        return None
    mask = np.zeros((height, width), np.uint8)
    cv2.fillConvexPoly(mask, _silhouette(polys), 1, cv2.LINE_8, _SHIFT)
    return mask.astype(bool) if mask.any() else None


def drawing_depths(
    blocks: list[ObstacleTrack],
    obstacles: tuple[Obstacle, ...],
    people_bbox: list[np.ndarray],
    people_depth: list[np.ndarray],
    people_rel: np.ndarray,
    camera_centre: np.ndarray,
) -> np.ndarray:
    """(O, F) depths to order obstacles among people: far first, as a painter draws.

    One depth per box cannot order a box against everyone (a person standing beside a cabinet
    is in front of its side face though behind its nearest corner), so for every person whose
    box overlaps an obstacle's in the image, the line of sight decides: if the ray from the
    camera to the person's axis passes through the box first, the box is drawn after them,
    otherwise before.

    Args:
        blocks, obstacles: The obstacles' tracks and boxes.
        people_bbox, people_depth: Each person's (F, 4) image box and (F,) drawing depth.
        people_rel: (F, P, 3) each person's axis point at half height, world axes, relative to
            the optical centre.
        camera_centre: (F, 3) the optical centre in world coordinates.
    """
    out = np.zeros((len(blocks), len(camera_centre)))
    for j, block in enumerate(blocks):
        out[j] = block.depth_m
    for j, (block, box) in enumerate(zip(blocks, obstacles)):
        lo, hi = box.bounds[0] - camera_centre, box.bounds[1] - camera_centre  # (F, 3) each
        for i, (bbox, depth) in enumerate(zip(people_bbox, people_depth)):
            d = people_rel[:, i]
            overlap = (
                block.valid
                & np.isfinite(d).all(1)
                & (bbox[:, 0] < block.bbox[:, 2])
                & (bbox[:, 2] > block.bbox[:, 0])
                & (bbox[:, 1] < block.bbox[:, 3])
                & (bbox[:, 3] > block.bbox[:, 1])
            )
            if not overlap.any():
                continue
            with np.errstate(divide="ignore", invalid="ignore"):
                t0, t1 = lo / d, hi / d  # slab test of the segment camera -> person
            t_in = np.nanmax(np.minimum(t0, t1), 1)
            t_out = np.nanmin(np.maximum(t0, t1), 1)
            in_front = (t_in <= t_out) & (t_in > 0) & (t_in < 1)  # the box before the person
            out[j] = np.where(overlap & in_front, np.minimum(out[j], depth - 1e-3), out[j])
            out[j] = np.where(overlap & ~in_front, np.maximum(out[j], depth + 1e-3), out[j])
    return out
