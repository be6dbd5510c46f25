"""The synthetic world in the near-collision dataset's raw layout: proof on known ground truth.

Each world recording becomes what the released data holds, so the annotation pipeline can be
run on it and compared with labels known exactly (DESIGN.md §6, issue 4 item 7):

    out_dir/
      rec_0000.mat          left_imgs, right_imgs (rendered), clouds (simulated 16-beam LIDAR)
      boxes/rec_0000/…      exact person boxes, one text file per frame (x1 y1 x2 y2 1.0)
      truth/rec_0000.npz    the world's ground truth (labels, distances, in-view flags)
      calibration.json      K of the world camera + the chosen rig's LIDAR->camera extrinsic
      calibrations/rec_0000.json   the same with this recording's lens distortion (world
                            version 3 draws a lens per recording; annotate each such recording
                            with its own file)
      world_raw.json        world parameters, rig, LIDAR; "complete": true once all are written

The LIDAR is mounted through the rig's extrinsic (``rig1``: about 12 cm behind, 8 cm left of and
5 cm above the camera; ``rig2``: 8 cm left, 11 cm above). The released labels measure from that
sensor, so ``truth/`` holds the world's labels with the distances taken from the LIDAR's origin
(``sensor_truth``: the same exact surface distance the world uses, from another point of the
platform) next to the camera's (``camera_near_collision``); ``compare_annotation`` and
``explain_disagreement`` report how far an annotation agrees with them and why not.
"""

from __future__ import annotations

import dataclasses
import glob
import json
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ttczoo.data.calibration import Calibration
from ttczoo.data.windows import build_windows
from ttczoo.task import FPS, HORIZON_S
from ttczoo.world.lidar import Lidar, body_shapes, lidar_pose, scan_frames, surface_distance
from ttczoo.world.scene import Camera
from ttczoo.world.synthetic import NEAR_COLLISION_M, SyntheticWorld, WorldRecording
from ttczoo.world.truth import near_collision_labels

__all__ = [
    "MANIFEST",
    "CALIBRATION",
    "CALIBRATIONS",
    "write_world_raw",
    "world_calibration",
    "exact_boxes",
    "box_file_name",
    "write_box_files",
    "compare_annotation",
    "DISAGREEMENT_CAUSES",
    "explain_disagreement",
    "load_truth",
    "sensor_truth",
]

MANIFEST = "world_raw.json"
CALIBRATION = "calibration.json"
BOXES = "boxes"
TRUTH = "truth"
CALIBRATIONS = "calibrations"
#: World pixel coordinates (pixel i spans [i, i + 1)) minus this are OpenCV's (centre at i).
PIXEL_SHIFT = 0.5


def world_calibration(camera: Camera | int, rig: str = "rig1"):
    """A ``Calibration``: K of the world camera (or image size), extrinsic of preset ``rig``."""
    from ttczoo.data.calibration import PRESETS

    if rig not in PRESETS:
        raise ValueError(f"unknown rig {rig!r}; presets are {sorted(PRESETS)}")
    cam = camera if isinstance(camera, Camera) else Camera(image_size=int(camera))
    # The world's pixel i spans [i, i + 1); the calibration's has its centre at i (OpenCV).
    f, c = cam.focal_px, cam.image_size / 2.0 - PIXEL_SHIFT
    k = np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])
    return Calibration(
        K=k,
        extrinsic=np.asarray(PRESETS[rig].extrinsic, np.float64),
        image_size=(cam.image_size, cam.image_size),
        name=f"synthetic-world-{rig}",
    )


def exact_boxes(sim: WorldRecording) -> list[np.ndarray]:
    """Per frame the ``(n, 5)`` boxes of people in view with visible pixels, score 1.

    Boxes are the silhouettes' pixel extents in OpenCV pixel coordinates (centres at integers),
    the convention of the calibration: ``x1 = first column - 0.5``, ``x2 = last column + 0.5``.
    """
    ok = sim.in_view & np.isfinite(sim.boxes).all(-1) & (sim.visibility > 0)
    out = []
    for k in range(sim.num_frames):
        b = sim.boxes[k, ok[k]].astype(np.float64) - PIXEL_SHIFT
        out.append(np.concatenate([b, np.ones((len(b), 1))], 1))
    return out


def box_file_name(frame: int) -> str:
    """Name of frame ``frame``'s box file (0-based, the number ``read_box_dir`` reads)."""
    return f"{frame:06d}.txt"


def write_box_files(boxes: list[np.ndarray], folder: Path) -> None:
    """One text file per frame, rows ``x1 y1 x2 y2 score`` (an empty file: nobody)."""
    folder.mkdir(parents=True, exist_ok=True)
    for k, rows in enumerate(boxes):
        text = "".join(" ".join(f"{v:.3f}" for v in row) + "\n" for row in rows)
        (folder / box_file_name(k)).write_text(text)


def write_world_raw(
    world: SyntheticWorld,
    out_dir: Path | str,
    *,
    version: str = "7.3",
    rig: str = "rig1",
    image_width: int | None = None,
    num_recordings: int | None = None,
    lidar: Lidar | None = None,
    progress: bool = True,
) -> Path:
    """Write ``world``'s recordings as raw ``.mat`` files, exact boxes and a calibration.

    Args:
        world: The synthetic world.
        out_dir: Output folder (layout in the module docstring).
        version: MATLAB file version, ``"7.3"`` (HDF5) or ``"5"``.
        rig: Rig preset whose LIDAR->camera extrinsic places the LIDAR.
        image_width: Render at this (square) size instead of ``world.image_size``; the labels do
            not depend on it.
        num_recordings: Write only the first recordings (default all).
        lidar: LIDAR model (default ``Lidar()``: 16 rings, 0.3 deg, 1.5 cm noise).
        progress: Show a progress bar.

    Returns:
        ``out_dir``. Finished recordings are kept when rerun (a ``.mat`` is renamed into place
        only when complete).
    """
    from ttczoo.data.mat import write_raw_mat

    if version not in ("7.3", "5"):
        raise ValueError(f"version must be '7.3' or '5', got {version!r}")
    if image_width is not None:
        world = dataclasses.replace(world, image_size=int(image_width))
    lidar = lidar or Lidar()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    count = (
        world.num_recordings
        if num_recordings is None
        else min(num_recordings, world.num_recordings)
    )
    names = [f"rec_{i:04d}" for i in range(count)]
    setup = {"cache_key": world.cache_key(), "rig": rig, "mat_version": version}
    setup["lidar"] = lidar.params()
    if (out / MANIFEST).is_file():
        old = json.loads((out / MANIFEST).read_text())
        changed = [k for k, v in setup.items() if old.get(k) != v]
        if changed:
            raise ValueError(
                f"{out / MANIFEST}: this folder holds another setup ({', '.join(changed)} "
                "differ); use an empty folder"
            )
    meta = {
        "world_version": world.version,
        **setup,
        "world": world.params(),
        "recordings": names,
        "calibration": CALIBRATION,
        "boxes": BOXES,
        "complete": False,
    }
    (out / MANIFEST).write_text(json.dumps(meta, indent=2))
    calib = world_calibration(world.image_size, rig)
    calib.save(out / CALIBRATION)
    for i in tqdm(range(count), desc="world -> raw .mat", unit="rec", disable=not progress):
        target = out / f"{names[i]}.mat"
        if target.is_file():
            continue
        for stale in out.glob(f".{glob.escape(target.name)}.*.tmp"):  # a killed write's
            stale.unlink(missing_ok=True)
        sim = world.simulate(i)
        if sim.lens_k1:  # world version 3: this recording's camera has its own lens
            (out / CALIBRATIONS).mkdir(exist_ok=True)
            Calibration(
                calib.K,
                calib.extrinsic,
                calib.image_size,
                f"{names[i]} ({rig})",
                (sim.lens_k1, 0.0, 0.0, 0.0, 0.0),
            ).save(out / CALIBRATIONS / f"{names[i]}.json")
        write_box_files(exact_boxes(sim), out / BOXES / names[i])
        (out / TRUTH).mkdir(exist_ok=True)
        truth = sensor_truth(sim, calib.extrinsic)
        np.savez_compressed(
            out / TRUTH / f"{names[i]}.npz",
            **truth,
            in_view=sim.in_view,
            camera_near_collision=sim.near_collision,
            camera_min_distance_m=sim.min_distance_m,
        )
        left = list(world.render(sim, "left"))
        right = list(world.render(sim, "right")) if world.stereo else None
        rng = np.random.default_rng([world.seed, i, 7])
        clouds = list(
            scan_frames(
                lidar,
                sim.hallway,
                sim.camera,
                calib.extrinsic,
                sim.people,
                sim.times_s,
                sim.ego_z_m,
                rng,
                rotations=sim.rotations,
                obstacles=sim.obstacles,
            )
        )
        write_raw_mat(target, left, right, clouds, version=version)  # atomic
    meta["complete"] = True
    (out / MANIFEST).write_text(json.dumps(meta, indent=2))
    return out


def sensor_truth(sim: WorldRecording, extrinsic: np.ndarray) -> dict[str, np.ndarray]:
    """The world's labels measured from a LIDAR mounted through ``extrinsic`` (3, 4).

    Same rule as the world's own labels (people in the camera's view, exact surface distance
    under 1 m), with the distances taken from the sensor's origin instead of the camera's.

    Returns:
        ``near_collision (F,) uint8``, ``min_distance_m (F,)``, ``distances (F, P)`` float32.
    """
    origin, _ = lidar_pose(sim.camera, extrinsic)
    sensor = np.stack([np.full(sim.num_frames, origin[0]), origin[2] + sim.ego_z_m], 1)
    dist = np.zeros((sim.num_frames, len(sim.people)))
    for j, person in enumerate(sim.people):
        dist[:, j] = surface_distance(body_shapes(person, sim.times_s), sensor)
    labels, closest = near_collision_labels(np.nan_to_num(dist, nan=np.inf), sim.in_view)
    return {
        "near_collision": labels,
        "min_distance_m": closest,
        "distances": dist.astype(np.float32),
    }


def load_truth(raw_dir: Path | str) -> list[dict[str, np.ndarray]]:
    """The ``truth/`` arrays of every recording of a ``write_world_raw`` folder, in order."""
    raw = Path(raw_dir)
    names = json.loads((raw / MANIFEST).read_text())["recordings"]
    out = []
    for name in names:
        with np.load(raw / TRUTH / f"{name}.npz") as z:
            out.append({k: z[k] for k in z.files})
    return out


def compare_annotation(
    truth: list[np.ndarray],
    annotated: list[np.ndarray],
    *,
    truth_distance: list[np.ndarray] | None = None,
    annotated_distance: list[np.ndarray] | None = None,
    num_frames: int = 6,
    horizon_s: float = HORIZON_S,
    fps: float = FPS,
    tolerances_s: tuple[float, ...] = (0.1, 0.2, 0.5),
) -> dict:
    """Agreement of annotated near-collision labels with the ground truth, per recording lists.

    Returns:
        ``frames``, ``positive_frames``, ``frame_agreement``, ``false_pos``, ``false_neg``;
        ``windows``: windows with a TTC target in either labelling, ``target_agreement``: share
        of those with a target in both, ``ttc_agreement``: share with the same target,
        ``ttc_within``: {tolerance: share within it}, ``ttc_mae_s`` where both have one; with
        distances, ``disagreements``: (recording, frame, true m, annotated m) per wrong frame.
    """
    t_all, a_all = np.concatenate(truth).astype(bool), np.concatenate(annotated).astype(bool)
    if t_all.shape != a_all.shape:
        raise ValueError(f"{t_all.shape[0]} true labels but {a_all.shape[0]} annotated ones")
    opts = {"num_frames": num_frames, "horizon_s": horizon_s, "fps": fps}
    wt = build_windows(truth, with_targets_only=False, **opts)
    wa = build_windows(annotated, with_targets_only=False, **opts)
    has_t, has_a = ~np.isnan(wt.ttc_s), ~np.isnan(wa.ttc_s)
    either, both = has_t | has_a, has_t & has_a
    err = np.where(both, np.abs(np.nan_to_num(wt.ttc_s) - np.nan_to_num(wa.ttc_s)), np.inf)
    num = max(int(either.sum()), 1)
    result = {
        "frames": int(t_all.size),
        "positive_frames": int(t_all.sum()),
        "frame_agreement": float((t_all == a_all).mean()) if t_all.size else 1.0,
        "false_pos": int((a_all & ~t_all).sum()),
        "false_neg": int((t_all & ~a_all).sum()),
        "windows": int(either.sum()),
        "true_windows": int(has_t.sum()),
        "target_agreement": float(both.sum() / num) if either.any() else 1.0,
        "ttc_agreement": float((err < 1e-4).sum() / num) if either.any() else 1.0,
        "ttc_within": {
            tol: float((err <= tol + 1e-4).sum() / num) if either.any() else 1.0
            for tol in tolerances_s
        },
        "ttc_mae_s": float(err[both].mean()) if both.any() else 0.0,
    }
    if truth_distance is not None and annotated_distance is not None:
        rows = []
        for r, (t, a) in enumerate(zip(truth, annotated)):
            for k in np.flatnonzero(np.asarray(t) != np.asarray(a)):
                rows.append(
                    (r, int(k), float(truth_distance[r][k]), float(annotated_distance[r][k]))
                )
        result["disagreements"] = rows
    return result


#: ``explain_disagreement``'s causes, in the order it tests them.
DISAGREEMENT_CAUSES = ("threshold", "hidden", "unboxed", "missed", "fills box", "other")
#: A person nearer than this fills most of their box: the box's points are mostly background.
FILLS_BOX_M = 0.5


def explain_disagreement(
    sim: WorldRecording,
    frame: int,
    annotated_m: float,
    truth: dict[str, np.ndarray] | None = None,
    margin_m: float = 0.15,
) -> str:
    """Why the annotation of ``frame`` differs from the true label (one of ``DISAGREEMENT_CAUSES``).

    Args:
        truth: ``sensor_truth`` of ``sim`` (default the world's own, camera-referenced labels).

    Returns:
        ``threshold``: true and LIDAR distances both within ``margin_m`` of 1 m (range noise,
        background in the box, sampling); ``hidden``: a person in view under 1 m has no visible
        pixels (occluded), so no box; ``unboxed``: the truth is negative but a person under 1 m
        outside the world's field-of-view test (their axis outside the image while their body
        still covers part of it), who has no box, is hit by the LIDAR through another box;
        ``missed``: the truth is positive and no box has a distance (no box was given or
        detected, or no LIDAR point fell in it); ``fills box``: the truth is positive, the
        person is under ``FILLS_BOX_M`` and fills their box, so most of its LIDAR points are the
        background and the box reads over 1 m; else ``other``.
    """
    if truth is None:
        truth = {k: getattr(sim, k) for k in ("near_collision", "min_distance_m", "distances")}
    true_m = float(truth["min_distance_m"][frame])
    near = np.abs(np.array([true_m, annotated_m]) - NEAR_COLLISION_M) < margin_m
    if near.all():
        return "threshold"
    close = np.nan_to_num(truth["distances"][frame], nan=np.inf) < NEAR_COLLISION_M
    hidden = close & (sim.visibility[frame] == 0)
    positive = bool(truth["near_collision"][frame])
    if positive and (hidden & sim.in_view[frame]).any():
        return "hidden"
    if not positive and close.any():  # so everyone under 1 m is outside the view test
        return "unboxed"
    if positive and not np.isfinite(annotated_m):
        return "missed"
    if positive and true_m < FILLS_BOX_M and annotated_m >= NEAR_COLLISION_M:
        return "fills box"
    return "other"
