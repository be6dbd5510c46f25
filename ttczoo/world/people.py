"""Pedestrians of the synthetic world: where they walk and how their bodies are drawn.

A pedestrian is a piecewise-linear path on the floor plus a body. For one camera the whole
recording is projected at once (numpy over frames); a frame is then a handful of cv2 calls:

    path(t) -> feet, heading, gait phase (F,) -> 15 joints (F, 15, 3) -> camera -> BodyTrack
    BodyTrack[k] -> quads and ellipses in pixels, far limbs first, head last
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ttczoo.world.scene import Camera, Hallway

__all__ = ["KINDS", "Pedestrian", "BodyTrack", "body_track", "draw_body", "silhouette_stats"]

#: How a path was planned: world version 2's kinds, then version 3's (``crowd``).
KINDS = ("head_on", "crossing", "same_direction", "walking_away", "standing", "oncoming")
#: Bodies closer than this to the image plane are not drawn (they are passing the camera).
NEAR_PLANE_M = 0.12
_SHIFT = 4  # cv2 fixed-point bits: sub-pixel precise, anti-aliased shapes
_ONE = 1 << _SHIFT

Colour = tuple[float, float, float]


@dataclass(frozen=True)
class Pedestrian:
    """One person: a path on the floor (world x, z over time) and a body.

    Args:
        kind: One of ``KINDS`` (how the path was planned).
        near: Whether the path was planned to come within 1 m of the platform.
        knots_s, knots_x_m, knots_z_m: Path knots; linear in between, clamped outside.
        until_s: The person leaves (through a door) at this time and is gone after.
        since_s: The person appears (out of a door or a side corridor) at this time.
        facing_rad: Heading while standing still (0 = +z, pi/2 = +x).
        height_m, shoulder_m, depth_m: Body size (depth = chest front to back).
        step_m: Step length; the gait phase advances pi per step.
        gait_phase: Phase at the start of the path.
        shirt, trousers, skin, hair, shoes: Reflectances in [0, 1].
        stripes: Horizontal stripes across the shirt (0: plain), of ``stripe`` colour.
        bag: ``""``, ``backpack`` or ``shoulder_bag``, of ``bag_colour``.
    """

    kind: str
    near: bool
    knots_s: tuple[float, ...]
    knots_x_m: tuple[float, ...]
    knots_z_m: tuple[float, ...]
    until_s: float = math.inf
    since_s: float = -math.inf
    facing_rad: float = 0.0
    height_m: float = 1.75
    shoulder_m: float = 0.44
    depth_m: float = 0.24
    step_m: float = 0.7
    gait_phase: float = 0.0
    shirt: Colour = (0.3, 0.4, 0.6)
    trousers: Colour = (0.2, 0.2, 0.25)
    skin: Colour = (0.8, 0.6, 0.5)
    hair: Colour = (0.15, 0.1, 0.08)
    shoes: Colour = (0.1, 0.1, 0.1)
    stripes: int = 0
    stripe: Colour = (0.9, 0.9, 0.9)
    bag: str = ""
    bag_colour: Colour = (0.2, 0.2, 0.2)

    def floor_position(self, t_s: np.ndarray | float) -> np.ndarray:
        """Feet position ``(..., 2)`` as world (x, z); NaN before they appear and once they left."""
        t = np.asarray(t_s, dtype=np.float64)
        xz = np.stack(
            [
                np.interp(t, self.knots_s, self.knots_x_m),
                np.interp(t, self.knots_s, self.knots_z_m),
            ],
            -1,
        )
        gone = (t >= self.until_s) | (t < self.since_s)
        return np.where(gone[..., None], np.nan, xz)

    def poses(self, t_s: np.ndarray) -> dict[str, np.ndarray]:
        """Per-time ``x, z, heading, phase, speed`` and ``present`` (False before and after)."""
        t = np.asarray(t_s, dtype=np.float64)
        knots = np.asarray(self.knots_s)
        dx, dz = np.diff(self.knots_x_m), np.diff(self.knots_z_m)
        vx, vz = dx / np.diff(knots), dz / np.diff(knots)
        seg = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2)
        speed = np.hypot(vx, vz)[seg]
        heading = np.where(speed > 0.05, np.arctan2(vx[seg], vz[seg]), self.facing_rad)
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(dx, dz))])
        walked = np.interp(t, knots, arc)
        return {
            "x": np.interp(t, knots, self.knots_x_m),
            "z": np.interp(t, knots, self.knots_z_m),
            "heading": heading,
            "phase": self.gait_phase + np.pi * walked / self.step_m,
            "speed": speed,
            "present": (t < self.until_s) & (t >= self.since_s),
        }


# Joint indices: per side (left 0-4, right 5-9) hip, ankle, toe, shoulder, hand; then
_HIP_C, _NECK_0, _NECK_1, _HEAD, _NOSE = 10, 11, 12, 13, 14
# Colour indices of the primitives.
SHIRT, TROUSERS, SKIN, HAIR, SHOES, STRIPE, BAG = range(7)


@dataclass
class BodyTrack:
    """One person seen by one camera over a recording, everything in pixels per frame.

    Attributes:
        valid: (F,) present and the body centre in front of the near plane (drawable).
        depth_m: (F,) camera-frame z of the body's centre; larger is drawn first.
        distance_m: (F,) distance from the camera to the body's centre (for fog).
        bbox: (F, 4) x1, y1, x2, y2 extent of the body, unclipped.
        centre_px: (F, 2) pixel of the body's centre.
        quads: name -> (F, 4, 2) int32 fixed-point corners (``_SHIFT`` bits).
        ellipses: name -> (F, 4) int32 fixed-point centre and semi-axes.
        left_far: (F,) the person's left side is farther from the camera.
        face: (F,) the face is visible (not walking away from the camera).
        shadow: (F, 12, 2) int32 fixed-point contact shadow polygon; ``shadow_ok`` (F,).
        light: (F,) illumination at the body's centre.
        bag_behind: (F,) the bag (if any) is behind the body as the camera sees it.
    """

    valid: np.ndarray
    depth_m: np.ndarray
    distance_m: np.ndarray
    bbox: np.ndarray
    centre_px: np.ndarray
    quads: dict
    ellipses: dict
    left_far: np.ndarray
    face: np.ndarray
    shadow: np.ndarray
    shadow_ok: np.ndarray
    light: np.ndarray
    bag_behind: np.ndarray | None = None

    def prims(self, k: int) -> list[tuple[int, bool, np.ndarray]]:
        """Frame ``k`` as ``(colour index, is_quad, fixed-point data)``, in drawing order."""
        far, near = ("l", "r") if self.left_far[k] else ("r", "l")
        q, e = self.quads, self.ellipses
        bag = q.get("bag")
        out = []
        if bag is not None and self.bag_behind[k]:
            out.append((BAG, True, bag[k]))
        out += [(SHIRT, True, q["arm_" + far][k]), (SKIN, False, e["hand_" + far][k])]
        for side in (far, near):
            out += [(TROUSERS, True, q["leg_" + side][k]), (SHOES, True, q["shoe_" + side][k])]
        out.append((SHIRT, True, q["torso"][k]))
        out += [(STRIPE, True, band[k]) for band in q.get("stripes", ())]
        if bag is not None and not self.bag_behind[k]:
            out.append((BAG, True, bag[k]))
        out += [
            (SHIRT, True, q["arm_" + near][k]),
            (SKIN, False, e["hand_" + near][k]),
            (SKIN, True, q["neck"][k]),
            (HAIR, False, e["hair"][k]),
        ]
        if self.face[k]:
            out.append((SKIN, False, e["face"][k]))
        return out


def _fixed(p: np.ndarray) -> np.ndarray:
    return np.round(np.clip(np.nan_to_num(p), -1e5, 1e5) * _ONE).astype(np.int32)


def _quads(p0: np.ndarray, p1: np.ndarray, h0: np.ndarray, h1: np.ndarray) -> np.ndarray:
    """(F, 4, 2) corners of segments p0 -> p1 (F, 2) with half widths h0, h1 (F,)."""
    d = p1 - p0
    n = np.stack([-d[:, 1], d[:, 0]], 1) / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-6)[:, None]
    return np.stack(
        [p0 + n * h0[:, None], p1 + n * h1[:, None], p1 - n * h1[:, None], p0 - n * h0[:, None]], 1
    )


def body_track(
    person: Pedestrian,
    t_s: np.ndarray,
    camera: Camera,
    ego_z_m: np.ndarray,
    hall: Hallway | None = None,
) -> BodyTrack:
    """Project ``person`` into ``camera`` at times ``t_s`` with the platform at ``ego_z_m``.

    ``hall`` is only needed for ``light`` (shading); the silhouettes do not need it.
    """
    ps = person.poses(t_s)
    big_h, hs = person.height_m, person.height_m / 1.75
    num = len(ps["x"])
    zero, one = np.zeros(num), np.ones(num)
    fwd = np.stack([np.sin(ps["heading"]), zero, np.cos(ps["heading"])], 1)[:, None]
    side = np.stack([np.cos(ps["heading"]), zero, -np.sin(ps["heading"])], 1)[:, None]  # right
    up = np.array([0.0, 1.0, 0.0])
    leg = 0.5 * big_h
    swing = math.asin(min(0.45, person.step_m / 2 / leg)) * np.minimum(1.0, ps["speed"] / 0.6)
    theta = swing * np.sin(ps["phase"])
    bob = 0.01 * big_h * np.cos(2 * ps["phase"]) * (swing > 0)
    base = np.stack([ps["x"], bob, ps["z"]], 1)[:, None]

    def at(height: float) -> np.ndarray:
        return base + up * height

    joints = []
    for sgn in (-1.0, 1.0):  # left, right
        th = (theta * sgn)[:, None, None]
        hip = at(0.53 * big_h) + side * sgn * 0.22 * person.shoulder_m
        ankle = hip + leg * (np.sin(th) * fwd - np.cos(th) * up)
        shoulder = at(0.815 * big_h) + side * sgn * (person.shoulder_m / 2 - 0.04 * hs)
        arm = -0.8 * th
        hand = shoulder + 0.36 * big_h * (np.sin(arm) * fwd - np.cos(arm) * up) + side * sgn * 0.02
        joints += [hip, ankle, ankle + 0.13 * hs * fwd - up * 0.02 * hs, shoulder, hand]
    head = at(0.925 * big_h)
    joints += [at(0.5 * big_h), at(0.82 * big_h), at(0.87 * big_h), head, head + fwd * 0.05 * hs]
    pts = np.concatenate(joints, 1)  # (F, 15, 3)
    centre = camera.offset + np.stack([zero, zero, np.asarray(ego_z_m, np.float64)], 1)
    pc = (pts - centre[:, None]) @ camera.rotation
    # Drawable while the body's centre is ahead of the near plane; joints nearer than it (a
    # swinging hand or foot of a person at arm's length) are pushed onto it rather than dropping
    # the whole body, so a person under 1 m is always drawn when the world labels them.
    valid = ps["present"] & (pc[:, _HIP_C, 2] > NEAR_PLANE_M)
    pc[~valid, :, 2] = 1.0  # keep the arithmetic finite; these frames are never drawn
    pc[..., 2] = np.maximum(pc[..., 2], NEAR_PLANE_M)
    px = camera.project(pc)
    f, zc = camera.focal_px, pc[..., 2]

    def half(width: float, j: int) -> np.ndarray:
        return f * width / 2 / zc[:, j]

    view = pts[:, _NECK_1] - centre
    view[:, 1] = 0.0
    view /= np.maximum(np.linalg.norm(view, axis=1), 1e-6)[:, None]
    side_vis = np.sqrt(np.clip(1 - np.einsum("ij,ij->i", side[:, 0], view) ** 2, 0, 1))
    facing = np.einsum("ij,ij->i", fwd[:, 0], view)  # -1: walking towards the camera
    fwd_vis = np.sqrt(np.clip(1 - facing**2, 0, 1))

    def across(width: float, depth: float) -> np.ndarray:
        return width * side_vis + depth * fwd_vis  # projected width of a box

    quads, ellipses = {}, {}
    for name, j in (("l", 0), ("r", 5)):
        quads["arm_" + name] = _quads(
            px[:, j + 3], px[:, j + 4], half(0.09 * hs, j + 3), half(0.07 * hs, j + 4)
        )
        quads["leg_" + name] = _quads(
            px[:, j], px[:, j + 1], half(0.15 * hs, j), half(0.11 * hs, j + 1)
        )
        quads["shoe_" + name] = _quads(
            px[:, j + 1], px[:, j + 2], half(0.1 * hs, j + 1), half(0.1 * hs, j + 2)
        )
        r = half(0.05 * hs, j + 4)
        ellipses["hand_" + name] = np.concatenate([px[:, j + 4], r[:, None], r[:, None]], 1)
    quads["torso"] = _quads(
        px[:, _HIP_C],
        px[:, _NECK_0],
        f * across(0.85 * person.shoulder_m, 0.9 * person.depth_m) / 2 / zc[:, _HIP_C],
        f * across(person.shoulder_m, person.depth_m) / 2 / zc[:, _NECK_0],
    )
    if person.stripes:
        c = quads["torso"]
        n = 2 * person.stripes + 1
        bands = []
        for i in range(person.stripes):
            a, b = (2 * i + 1) / n, (2 * i + 2) / n
            bands.append(
                np.stack(
                    [
                        c[:, 0] + (c[:, 1] - c[:, 0]) * a,
                        c[:, 0] + (c[:, 1] - c[:, 0]) * b,
                        c[:, 3] + (c[:, 2] - c[:, 3]) * b,
                        c[:, 3] + (c[:, 2] - c[:, 3]) * a,
                    ],
                    1,
                )
            )
        quads["stripes"] = bands
    bag_behind = None
    if person.bag:
        if person.bag == "backpack":
            back = -fwd * (person.depth_m / 2 + 0.08 * hs)
            lo, hi, width = at(0.55 * big_h) + back, at(0.8 * big_h) + back, 0.3 * hs
        else:  # a shoulder bag hangs at the hip on the right side
            out = side * (person.shoulder_m / 2 + 0.05 * hs)
            lo, hi, width = at(0.42 * big_h) + out, at(0.58 * big_h) + out, 0.12 * hs
        ends = (np.concatenate([lo, hi], 1) - centre[:, None]) @ camera.rotation
        ends[..., 2] = np.maximum(ends[..., 2], NEAR_PLANE_M)
        ep = camera.project(ends)
        quads["bag"] = _quads(
            ep[:, 0], ep[:, 1], f * width / 2 / ends[:, 0, 2], f * width / 2 / ends[:, 1, 2]
        )
        bag_behind = ends[:, 0, 2] > zc[:, _HIP_C]
    quads["neck"] = _quads(
        px[:, _NECK_0], px[:, _NECK_1], half(0.11 * hs, _NECK_0), half(0.1 * hs, _NECK_1)
    )
    head_ax = f * across(0.155 * hs, 0.19 * hs) / 2 / zc[:, _HEAD]
    head_ay = f * 0.068 * big_h / zc[:, _HEAD]
    ellipses["hair"] = np.concatenate([px[:, _HEAD], head_ax[:, None], head_ay[:, None]], 1)
    face_c = px[:, _NOSE] + (px[:, _HEAD] - px[:, _NOSE]) * 0.3
    face_c[:, 1] += 0.15 * head_ay
    ellipses["face"] = np.concatenate(
        [face_c, (head_ax * (0.85 - 0.3 * fwd_vis))[:, None], (0.8 * head_ay)[:, None]], 1
    )

    angles = np.linspace(0, 2 * math.pi, 12, endpoint=False)
    ring = np.stack([np.cos(angles), np.zeros(12), np.sin(angles)], 1) * 0.3 * hs
    ring = base + ring[None] + np.array([0.0, 0.002, 0.0]) - bob[:, None, None] * up
    ring_c = (ring - centre[:, None]) @ camera.rotation
    shadow_ok = valid & (ring_c[..., 2].min(1) > NEAR_PLANE_M)
    ring_c[~shadow_ok, :, 2] = 1.0

    margin = head_ax + 1.0
    bbox = np.concatenate([px.min(1) - margin[:, None], px.max(1) + margin[:, None]], 1)
    mid = pc[:, _HIP_C]
    light = np.ones(num)
    if hall is not None:
        light = hall.illumination(np.stack([ps["x"], one * 0.55 * big_h, ps["z"]], 1), None)
    return BodyTrack(
        valid=valid,
        depth_m=mid[:, 2],
        distance_m=np.linalg.norm(mid, axis=1),
        bbox=bbox,
        centre_px=px[:, _HIP_C],
        quads={
            k: [_fixed(b) for b in v] if k == "stripes" else _fixed(v) for k, v in quads.items()
        },
        ellipses={k: _fixed(v) for k, v in ellipses.items()},
        left_far=zc[:, 3] > zc[:, 8],
        face=facing < 0.35,
        shadow=_fixed(camera.project(ring_c)),
        shadow_ok=shadow_ok,
        light=light,
        bag_behind=bag_behind,
    )


def _draw_prims(img: np.ndarray, prims: list, colours, line: int) -> None:
    for ci, is_quad, data in prims:
        if is_quad:
            cv2.fillConvexPoly(img, data, colours[ci], line, _SHIFT)
        else:
            cv2.ellipse(
                img,
                (int(data[0]), int(data[1])),
                (int(data[2]), int(data[3])),
                0.0,
                0.0,
                360.0,
                colours[ci],
                -1,
                line,
                _SHIFT,
            )


def track_colours(
    person: Pedestrian,
    track: BodyTrack,
    hall: Hallway,
    far_colour: np.ndarray,
    vignette: np.ndarray,
) -> np.ndarray:
    """(F, 7, 3) shaded grey levels of the person's colours: light, fog and vignetting."""
    size = vignette.shape[0]
    c = np.clip(np.nan_to_num(track.centre_px).astype(int), 0, size - 1)
    vig = vignette[c[:, 1], c[:, 0]]
    refl = np.array(
        [
            person.shirt,
            person.trousers,
            person.skin,
            person.hair,
            person.shoes,
            person.stripe,
            person.bag_colour,
        ]
    )
    refl[[TROUSERS, SHOES]] *= 0.85  # legs get less of the ceiling light
    lit = refl[None] * (hall.colour_gain() * (track.light * vig)[:, None, None])
    fog = hall.fog(track.distance_m)[:, None, None]
    return (1 - fog) * np.clip(lit, 0, 255) + fog * far_colour


def draw_body(img: np.ndarray, track: BodyTrack, k: int, colours: np.ndarray) -> None:
    """Draw frame ``k`` of a person (contact shadow, then body) into ``img``, anti-aliased."""
    size = img.shape[0]
    x1, y1, x2, y2 = track.bbox[k]
    if not track.valid[k] or x2 < 0 or y2 < 0 or x1 >= size or y1 >= size:
        return
    if track.shadow_ok[k]:
        poly = track.shadow[k]
        lo = np.maximum((poly.min(0) >> _SHIFT) - 2, 0)
        hi = np.minimum((poly.max(0) >> _SHIFT) + 3, size)
        if (hi > lo).all():
            roi = img[lo[1] : hi[1], lo[0] : hi[0]]
            mask = np.zeros(roi.shape[:2], np.uint8)
            cv2.fillConvexPoly(
                mask, poly - (lo << _SHIFT).astype(np.int32), 255, cv2.LINE_AA, _SHIFT
            )
            dark = 1.0 - 0.45 / 255.0 * mask.astype(np.float32)
            roi[:] = (roi * dark[..., None]).astype(np.uint8)
    cols = [tuple(map(float, c)) for c in colours[k]]
    _draw_prims(img, track.prims(k), cols, cv2.LINE_AA)


def silhouette_stats(
    tracks: list[BodyTrack],
    k: int,
    size: int,
    occluders: list[tuple[float, np.ndarray]] = (),
    to_image=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Boxes and visible fractions of all people in frame ``k``.

    ``occluders``: (depth, (size, size) bool mask) of things that are not people (obstacles);
    they hide the people behind them. ``to_image``: maps a (size, size) bool mask drawn on the
    camera's canvas to the recorded image's (world version 3: sway and lens), where the boxes
    and the visible pixels are then measured.

    Returns:
        ``boxes (P, 4)`` (x1, y1, x2, y2) of each silhouette clipped to the image, NaN when none of
        it is in the image; ``visibility (P,)``: share of the whole silhouette left visible after
        occlusion by nearer people and clipping by the image border.
    """
    num = len(tracks)
    boxes = np.full((num, 4), np.nan, np.float32)
    total = np.zeros(num)
    ids = None
    live = [i for i in range(num) if tracks[i].valid[k]]
    ones = [255] * 7
    order = [(-tracks[i].depth_m[k], 0, i) for i in live]
    order += [(-depth, 1, j) for j, (depth, _) in enumerate(occluders)]
    for _, is_occluder, i in sorted(order):
        if is_occluder:
            if ids is not None:
                ids[occluders[i][1] if to_image is None else to_image(occluders[i][1])] = 0
            continue
        x1, y1, x2, y2 = tracks[i].bbox[k]
        if x2 < 0 or y2 < 0 or x1 >= size or y1 >= size:
            continue
        prims = tracks[i].prims(k)
        mask = np.zeros((size, size), np.uint8)
        _draw_prims(mask, prims, ones, cv2.LINE_8)
        on = mask > 0
        count = int(np.count_nonzero(on))
        if x1 >= 0 and y1 >= 0 and x2 <= size and y2 <= size:
            total[i] = count
        else:  # the whole silhouette, image border ignored, at a resolution capped for near people
            scale = min(1.0, 128.0 / max(x2 - x1, y2 - y1, 1.0))
            h, w = math.ceil((y2 - y1) * scale) + 2, math.ceil((x2 - x1) * scale) + 2
            canvas = np.zeros((h, w), np.uint8)
            shift = np.array([x1 - 1 / scale, y1 - 1 / scale]) * _ONE
            moved = [(c, q, _rescale(d, shift, scale, q)) for c, q, d in prims]
            _draw_prims(canvas, moved, ones, cv2.LINE_8)
            total[i] = cv2.countNonZero(canvas) / scale**2
        if to_image is not None:
            on = to_image(on)
        if count == 0 or not on.any():
            continue
        ys, xs = np.nonzero(on)
        boxes[i] = (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
        if ids is None:
            ids = np.zeros(on.shape, np.int16)
        ids[on] = i + 1
    if ids is None:
        return boxes, np.zeros(num, np.float32)
    visible = np.bincount(ids.ravel(), minlength=num + 1)[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        vis = np.where(total > 0, np.minimum(visible / total, 1.0), 0.0)
    return boxes, vis.astype(np.float32)


def _rescale(data: np.ndarray, shift: np.ndarray, scale: float, is_quad: bool) -> np.ndarray:
    if is_quad:
        return np.round((data - shift) * scale).astype(np.int32)
    c = (data[:2] - shift) * scale
    return np.round(np.concatenate([c, data[2:] * scale])).astype(np.int32)
