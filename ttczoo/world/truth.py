"""Ground truth of a synthetic-world recording: where everyone is, and the labels.

scene + paths ──simulate_people──► WorldRecording: per frame and person positions,
distances, in-view flags, silhouette boxes and visibility; per frame the near-collision label
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from ttczoo.task import FPS, NEAR_COLLISION_M
from ttczoo.world.lens import FrameWarp
from ttczoo.world.lidar import body_shapes, surface_distance
from ttczoo.world.obstacles import drawing_depths, obstacle_mask, obstacle_track
from ttczoo.world.people import Pedestrian, body_track, silhouette_stats
from ttczoo.world.scene import Camera, Hallway, Platform

__all__ = [
    "NEAR_COLLISION_M",
    "STEREO_BASELINE_M",
    "WorldRecording",
    "near_collision_labels",
    "simulate_people",
]

#: A person in view closer than this (horizontally) is a near collision.
#: The right camera sits this far to the right of the left one.
STEREO_BASELINE_M = 0.12


def near_collision_labels(
    distances: np.ndarray, in_view: np.ndarray, threshold_m: float = NEAR_COLLISION_M
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame labels from per-person distances ``(F, P)`` and in-view flags ``(F, P)``.

    Returns:
        ``near_collision (F,) uint8`` (1 when a person in view is closer than ``threshold_m``)
        and ``min_distance_m (F,) float32`` over people in view (NaN when nobody is in view).
    """
    dist = np.where(in_view, distances, np.inf)
    closest = dist.min(axis=1, initial=np.inf)
    labels = (closest < threshold_m).astype(np.uint8)
    return labels, np.where(np.isfinite(closest), closest, np.nan).astype(np.float32)


@dataclass
class WorldRecording:
    """One simulated recording: the scene and per-frame ground truth of the left camera.

    Positions are in the platform frame centred on the left camera: x right, y up, z along the
    direction of travel (metres), of the point on each person's vertical axis at half their
    height. ``P`` is the number of people in this recording (may be 0).

    Attributes:
        near_collision: (F,) uint8 label per frame.
        min_distance_m: (F,) float32 distance of the closest person in view (NaN if none).
        positions: (F, P, 3) float32; NaN once a person has left.
        distances: (F, P) float32 horizontal distance from the camera to the person's visible
            surface: the median range over it, as the paper's LIDAR rule measures it, but exact
            (``world_lidar.surface_distance``); NaN once a person has left.
        boxes: (F, P, 4) float32 silhouette box (x1, y1, x2, y2) px in the recorded image (after
            the sway and lens of version 3), clipped; NaN when not in the image.
        visibility: (F, P) float32 share of the silhouette visible in the recorded image after
            occlusion by nearer people and obstacles and clipping by the border.
        in_view: (F, P) bool, the person's axis is ahead (z > 0) and projects inside the image
            horizontally.
        ego_z_m, ego_speed_mps: (F,) distance travelled and speed of the platform.
        rotations: (F, 3, 3) the camera's sway (swayed to mean camera axes), world version 3;
            None when the camera keeps its mean pose.
        obstacles: Boxes standing in the scene (version 3).
        imaging: The camera's imaging style (version 3); ``lens_k1``: its radial distortion.
        version: World version that planned the recording.
    """

    seed: int
    index: int
    fps: float
    hallway: Hallway
    camera: Camera
    platform: Platform
    people: tuple[Pedestrian, ...]
    num_frames: int
    near_collision: np.ndarray
    min_distance_m: np.ndarray
    positions: np.ndarray
    distances: np.ndarray
    boxes: np.ndarray
    visibility: np.ndarray
    in_view: np.ndarray
    ego_z_m: np.ndarray
    ego_speed_mps: np.ndarray
    rotations: np.ndarray | None = None
    obstacles: tuple = ()
    imaging: object = None
    lens_k1: float = 0.0
    version: int = 2

    @property
    def image_size(self) -> int:
        return self.camera.image_size

    @property
    def times_s(self) -> np.ndarray:
        return np.arange(self.num_frames) / self.fps

    def camera_for(self, name: str) -> Camera:
        """The ``left`` or ``right`` camera of the stereo rig."""
        if name == "left":
            return self.camera
        if name == "right":
            return dataclasses.replace(self.camera, baseline_m=STEREO_BASELINE_M)
        raise ValueError(f"camera must be 'left' or 'right', got {name!r}")

    def ground_truth(self) -> dict[str, np.ndarray]:
        """The per-frame arrays saved as a recording's ``ground_truth.npz``."""
        return {
            "positions": self.positions,
            "distances": self.distances,
            "boxes": self.boxes,
            "visibility": self.visibility,
            "in_view": self.in_view,
            "near_collision": self.near_collision,
            "min_distance_m": self.min_distance_m,
            "ego_z_m": self.ego_z_m,
            "ego_speed_mps": self.ego_speed_mps,
            "person_height_m": np.array([p.height_m for p in self.people], np.float32),
        } | (
            {} if self.rotations is None else {"camera_rotation": self.rotations.astype(np.float32)}
        )

    def summary(self) -> dict:
        """JSON-ready description of the scene (stored as the recording's ``extra``)."""
        cam = self.camera
        return {
            "seed": self.seed,
            "index": self.index,
            "hallway_width_m": round(self.hallway.width_m, 3),
            "ceiling_m": round(self.hallway.ceiling_m, 3),
            "floor_style": self.hallway.floor_style,
            "wall_style": self.hallway.wall_style,
            "platform_speed_mps": round(self.platform.speed_mps, 3),
            "camera": {
                "height_m": round(cam.height_m, 3),
                "x_m": round(cam.x_m, 3),
                "yaw_deg": round(cam.yaw_deg, 2),
                "pitch_deg": round(cam.pitch_deg, 2),
                "focal_px": round(cam.focal_px, 2),
                "stereo_baseline_m": STEREO_BASELINE_M,
            },
            "num_people": len(self.people),
            "scenarios": [p.kind for p in self.people],
            "planned_near_collisions": sum(p.near for p in self.people),
            "near_collision_frames": int(self.near_collision.sum()),
        } | (self._summary_v3() if self.version >= 3 else {})

    def _summary_v3(self) -> dict:
        yaw, pitch, roll = self.platform.sway_deg(self.times_s)
        style = self.imaging
        return {
            "environment": self.hallway.environment,
            "openings": len(self.hallway.openings or ()),
            "obstacles": [o.kind for o in self.obstacles],
            "robot_speed_range_mps": [
                round(float(self.ego_speed_mps.min()), 3),
                round(float(self.ego_speed_mps.max()), 3),
            ],
            "camera_sway_deg": {
                "yaw": round(float(np.abs(yaw).max()), 2),
                "pitch": round(float(np.abs(pitch).max()), 2),
                "roll": round(float(np.abs(roll).max()), 2),
            },
            "lens_k1": round(self.lens_k1, 4),
            "canvas_margin_px": self.camera.margin_px,
            "imaging": {
                k: (list(v) if isinstance(v, tuple) else v)
                for k, v in dataclasses.asdict(style).items()
            }
            if style
            else None,
            "late_entries": sum(math.isfinite(p.since_s) for p in self.people),
        }


def simulate_people(
    *,
    hall: Hallway,
    camera: Camera,
    platform: Platform,
    people: tuple[Pedestrian, ...],
    num_frames: int,
    fps: float = FPS,
    seed: int = 0,
    index: int = 0,
    rotations: np.ndarray | None = None,
    lens_k1: float = 0.0,
    obstacles: tuple = (),
    imaging: object = None,
    version: int = 2,
) -> WorldRecording:
    """Ground truth of a given scene and paths (``SyntheticWorld.simulate`` plans them).

    Use it to script a scenario: build the ``Pedestrian`` paths yourself, then ``render`` it.
    With ``rotations`` (F, 3, 3) the camera sways per frame and ``lens_k1`` distorts: the in-view
    test and the boxes go through the same model as the pixels (``lens.FrameWarp``); people's
    visibility is measured on the camera's canvas, obstacles (``obstacles.Obstacle``) occluding.
    """
    cam = camera
    t = np.arange(num_frames) / fps
    ego_z = platform.z(t)
    num = len(people)
    floor = (
        np.stack([p.floor_position(t) for p in people], 1) if num else np.zeros((num_frames, 0, 2))
    )
    heights = np.array([p.height_m for p in people])
    rel_x = floor[..., 0] - cam.x_m
    rel_z = floor[..., 1] - ego_z[:, None]
    positions = np.stack(
        [rel_x, np.broadcast_to(heights / 2 - cam.height_m, rel_x.shape), rel_z], -1
    )
    # The paper's distance (median LIDAR range over the person) made exact, from the camera.
    sensor = np.stack([np.full(num_frames, cam.x_m), ego_z], 1)
    distances = (
        np.stack([surface_distance(body_shapes(p, t), sensor) for p in people], 1)
        if num
        else np.zeros((num_frames, 0))
    )
    # The axis at camera height, in the camera frame (yaw and pitch are fixed per recording).
    axis_cam = np.stack([rel_x, np.zeros_like(rel_x), rel_z], -1) @ cam.rotation
    warp = None
    if rotations is None:
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cam.image_size / 2 + cam.focal_px * axis_cam[..., 0] / axis_cam[..., 2]
    else:
        warp = FrameWarp(cam.image_size, cam.margin_px, cam.focal_px, lens_k1)
        axis_cam = np.einsum("fpi,fij->fpj", axis_cam, rotations)  # into the swayed camera
        u = warp.rays_to_pixels(axis_cam)[..., 0]
    with np.errstate(invalid="ignore"):
        in_view = (rel_z > 0) & (axis_cam[..., 2] > 0) & (u >= 0) & (u < cam.image_size)
    in_view &= np.isfinite(distances)
    labels, min_dist = near_collision_labels(np.nan_to_num(distances, nan=np.inf), in_view)
    boxes = np.full((num_frames, num, 4), np.nan, np.float32)
    visibility = np.zeros((num_frames, num), np.float32)
    if num:
        tracks = [body_track(p, t, cam, ego_z) for p in people]
        # Only the masks are needed here, not the shading (no far colour to look up).
        blocks = [obstacle_track(o, cam, ego_z, hall, far_colour=np.zeros(3)) for o in obstacles]
        centre = cam.offset + np.stack([0 * ego_z, 0 * ego_z, ego_z], 1)
        block_depth = drawing_depths(
            blocks,
            tuple(obstacles),
            [tr.bbox for tr in tracks],
            [tr.depth_m for tr in tracks],
            positions,
            centre,
        )
        size = cam.canvas_size
        for k in range(num_frames):
            occluders = [
                (float(block_depth[j, k]), m)
                for j, b in enumerate(blocks)
                if (m := obstacle_mask(b, k, size)) is not None
            ]
            to_image = None
            if warp is not None:
                mx, my = warp.maps(rotations[k])

                def to_image(mask, mx=mx, my=my):  # the pixels' own resampling, nearest
                    m = cv2.remap(mask.astype(np.uint8), mx, my, cv2.INTER_NEAREST)
                    return m > 0

            boxes[k], visibility[k] = silhouette_stats(tracks, k, size, occluders, to_image)
    return WorldRecording(
        seed=seed,
        index=index,
        fps=fps,
        hallway=hall,
        camera=cam,
        platform=platform,
        people=people,
        num_frames=num_frames,
        near_collision=labels,
        min_distance_m=min_dist,
        positions=positions.astype(np.float32),
        distances=distances.astype(np.float32),
        boxes=boxes,
        visibility=visibility,
        in_view=in_view,
        ego_z_m=ego_z.astype(np.float32),
        ego_speed_mps=platform.speed(t).astype(np.float32),
        rotations=rotations,
        obstacles=tuple(obstacles),
        imaging=imaging,
        lens_k1=lens_k1,
        version=version,
    )
