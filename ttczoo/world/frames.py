"""Frames of a world version 3 recording, one camera at a time.

canvas   = hallway background + people and obstacles, far to near (the camera's mean pose)
image    = lens.FrameWarp(canvas, sway of this frame)          (sway and lens distortion)
recorded = imaging.Imager(image, blur from the sway's motion)   (blur, exposure, noise, JPEG)
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ttczoo.world.imaging import Imager, ImagingStyle
from ttczoo.world.lens import FrameWarp
from ttczoo.world.obstacles import draw_obstacle, drawing_depths, obstacle_track
from ttczoo.world.people import body_track, draw_body, track_colours
from ttczoo.world.render import HallwayRenderer
from ttczoo.world.truth import WorldRecording

__all__ = ["render_v3"]


def render_v3(sim: WorldRecording, camera: str = "left") -> Iterator[np.ndarray]:
    """Yield the recorded frames of ``camera`` (``left`` or ``right``), (S, S, 3) uint8 RGB."""
    cam = sim.camera_for(camera)
    hall = sim.hallway
    renderer = HallwayRenderer(hall, cam)
    tracks = [body_track(p, sim.times_s, cam, sim.ego_z_m, hall) for p in sim.people]
    colours = [
        track_colours(p, tr, hall, renderer.far_colour, renderer.vignette_map)
        for p, tr in zip(sim.people, tracks)
    ]
    blocks = [
        obstacle_track(o, cam, sim.ego_z_m, hall, far_colour=renderer.far_colour)
        for o in sim.obstacles
    ]
    centre = cam.offset + np.stack([0 * sim.ego_z_m, 0 * sim.ego_z_m, sim.ego_z_m], 1)
    rel = sim.positions - (cam.offset - sim.camera.offset)  # from this camera's centre
    block_depth = drawing_depths(
        blocks, sim.obstacles, [t.bbox for t in tracks], [t.depth_m for t in tracks], rel, centre
    )
    depth = np.zeros((len(tracks) + len(blocks), sim.num_frames))
    for i, tr in enumerate(tracks):
        depth[i] = tr.depth_m
    depth[len(tracks) :] = block_depth
    warp = FrameWarp(cam.image_size, cam.margin_px, cam.focal_px, sim.lens_k1)
    imager = Imager(
        sim.imaging or ImagingStyle(),
        cam.image_size,
        [sim.seed, sim.index, 1 + (camera == "right")],
    )
    rotations = sim.rotations
    # Image motion over one frame interval at the centre, from the sway (for motion blur).
    yaw, pitch, _ = sim.platform.sway_deg(sim.times_s)
    fpx = cam.focal_px
    dx = fpx * np.radians(np.gradient(yaw)) if len(yaw) > 1 else np.zeros(1)
    dy = -fpx * np.radians(np.gradient(pitch)) if len(pitch) > 1 else np.zeros(1)
    for k in range(sim.num_frames):
        img = renderer.background(float(sim.ego_z_m[k]))
        for i in np.argsort(-depth[:, k], kind="stable"):  # far to near: correct occlusion
            if i < len(tracks):
                draw_body(img, tracks[i], k, colours[i])
            else:
                draw_obstacle(img, blocks[i - len(tracks)], k)
        frame = warp.warp(img, rotations[k]) if rotations is not None else img
        yield imager.process(frame, (float(dx[k]), float(dy[k])))
