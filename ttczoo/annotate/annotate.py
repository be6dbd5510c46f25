"""LIDAR annotation of raw recordings: person boxes + point clouds → near-collision labels.

The rule of Manglik et al. (IROS 2019; DESIGN.md §6): a box's distance is the median of the
horizontal LIDAR distance ``sqrt(x² + y²)`` over the points that project inside it; a frame is
positive when any box is under 1 m. ``box_distance="nearest"`` reads the median of the box's
nearest layer of points instead, leaving out the background that the whole box also holds.

    raw .mat ──left frames──► boxes (files or detector) ─► threshold + NMS ─► corrections
             ──clouds──────► project with the calibration ─► distance per box ─► label
             ──left/right──► resized frames ──────────────────────────────────► ttczoo recording

A recording is written in three passes (left frames, clouds, right frames), so a MATLAB v5 file
holds one variable in memory at a time and a v7.3 file one frame. ``ground_truth.npz`` gains::

    boxes          (F, P, 4) float32  x1 y1 x2 y2 in original image pixels, NaN-padded
    box_scores     (F, P)    float32
    box_distance_m (F, P)    float32  NaN where no LIDAR point fell inside the box
    num_boxes      (F,)      int32
    label_overridden (F,)    bool     set by a corrections file
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from ttczoo.annotate.boxes import Corrections, filter_boxes, read_box_dir
from ttczoo.annotate.detectors import PersonDetector
from ttczoo.data.calibration import Calibration
from ttczoo.data.errors import DataError
from ttczoo.data.mat import RawRecording
from ttczoo.data.partial import exclusive, sigterm_as_exit
from ttczoo.data.recordings import (
    RecordingWriteError,
    RecordingWriter,
    is_complete_recording,
    remove_partial_recordings,
)
from ttczoo.task import FPS, NEAR_COLLISION_M

__all__ = [
    "NEAR_COLLISION_M",
    "AnnotationError",
    "annotate_folder",
    "annotate_recording",
    "BOX_DISTANCE_RULES",
    "box_distances",
    "frame_label",
    "nearest_layer_median",
]

#: A person closer than this (horizontally, metres) makes a frame positive.


class AnnotationError(DataError):
    """Annotating one recording failed; the message names it (and the hint of the cause)."""


#: How a box's distance is read from the LIDAR points inside it (``box_distances(rule=...)``).
BOX_DISTANCE_RULES = ("median", "nearest")
#: ``nearest``: the person is the points within this range behind the box's near surface.
LAYER_DEPTH_M = 0.3
#: ``nearest``: the near surface is this quantile of the box's ranges (robust to a few strays).
FRONT_QUANTILE = 0.05


def nearest_layer_median(
    ranges: np.ndarray, depth_m: float = LAYER_DEPTH_M, front_quantile: float = FRONT_QUANTILE
) -> float:
    """Median of the ranges within ``depth_m`` of the near surface (their ``front_quantile``).

    A box around a person also holds the background beside and, seen from a LIDAR mounted
    behind the camera, behind them; the paper's median over the whole box reads a few
    centimetres long near 1 m, and the hallway's distance once a person fills the frame.
    """
    r = np.asarray(ranges, dtype=np.float64)
    if r.size == 0:
        return float("nan")
    front = np.quantile(r, front_quantile)
    return float(np.median(r[r <= front + depth_m]))


def box_distances(
    boxes: np.ndarray, cloud: np.ndarray, calib: Calibration, rule: str = "median"
) -> np.ndarray:
    """Distance of each box from the horizontal LIDAR distances ``sqrt(x² + y²)`` inside it.

    Args:
        boxes: (n, >=4) ``x1 y1 x2 y2 …`` in the calibration's image pixels.
        cloud: (M, >=3) LIDAR points, x y z first.
        calib: Calibration of the image the boxes are in.
        rule: ``median`` of all the points in the box (the paper's), or ``nearest``: the median
            of the nearest layer (:func:`nearest_layer_median`), which leaves out background.

    Returns:
        (n,) float64 metres; NaN for a box no visible point falls in.
    """
    if rule not in BOX_DISTANCE_RULES:
        raise ValueError(f"unknown box distance rule {rule!r}; rules are {BOX_DISTANCE_RULES}")
    boxes = np.asarray(boxes, dtype=np.float64)
    boxes = boxes.reshape(-1, boxes.shape[-1]) if boxes.size else np.zeros((0, 4))
    out = np.full(len(boxes), np.nan)
    cloud = np.asarray(cloud, dtype=np.float64)
    if len(boxes) == 0 or len(cloud) == 0:
        return out
    uv, visible = calib.project(cloud)
    uv, horizontal = uv[visible], np.hypot(cloud[visible, 0], cloud[visible, 1])
    for k, (x1, y1, x2, y2) in enumerate(boxes[:, :4]):
        inside = (uv[:, 0] >= x1) & (uv[:, 0] <= x2) & (uv[:, 1] >= y1) & (uv[:, 1] <= y2)
        if inside.any():
            ranges = horizontal[inside]
            out[k] = np.median(ranges) if rule == "median" else nearest_layer_median(ranges)
    return out


def frame_label(distances: np.ndarray, threshold_m: float = NEAR_COLLISION_M) -> int:
    """1 when any box is closer than ``threshold_m`` (NaN distances ignored), else 0."""
    d = np.asarray(distances, dtype=np.float64)
    return int(bool((d[~np.isnan(d)] < threshold_m).any()))


def _frame_calibration(calib: Calibration, width: int, height: int, src: Path) -> Calibration:
    if calib.image_size == (width, height):
        return calib
    cw, ch = calib.image_size
    warnings.warn(
        f"{src.name}: frames are {width}x{height} but calibration {calib.name or ''} is for "
        f"{cw}x{ch}: scaling K by {width / cw:.4g} x {height / ch:.4g} (if K is already for "
        f"{width}x{height}, give a calibration file with image_size: [{width}, {height}])",
        stacklevel=3,
    )
    return calib.scaled(width, height)


def _pad(rows: list[np.ndarray], width: int, dtype=np.float32) -> np.ndarray:
    most = max((len(r) for r in rows), default=0)
    out = np.full((len(rows), most, width), np.nan, dtype=dtype)
    for i, r in enumerate(rows):
        out[i, : len(r)] = np.asarray(r).reshape(len(r), width)
    return out


def annotate_recording(
    src: str | Path,
    out: str | Path,
    *,
    calib: Calibration,
    boxes: Sequence[np.ndarray] | None = None,
    detector: PersonDetector | None = None,
    image_size: int | None = None,
    fps: float = FPS,
    score_threshold: float | None = 0.8,
    nms_iou: float | None = 0.3,
    corrections: Corrections | None = None,
    threshold_m: float = NEAR_COLLISION_M,
    box_distance: str = "median",
    progress: bool = True,
) -> Path:
    """Turn one raw ``.mat`` recording into a ttczoo recording folder.

    Args:
        src: Raw recording (see :mod:`ttczoo.data.mat`).
        out: Recording folder to write (replaced atomically when complete).
        calib: Calibration of the left camera (scaled to the frames' size if it differs).
        boxes: Per-frame (n, 5) boxes in original pixels (e.g. :func:`read_box_dir`), or
        detector: a :class:`PersonDetector` run on each left image (exactly one of the two).
        image_size: Store frames resized to this square size (INTER_AREA); None keeps them.
        fps: Frame rate of the recording.
        score_threshold: Minimum box score (None keeps all).
        nms_iou: NMS IoU (None skips NMS).
        corrections: Hand corrections, applied after thresholding.
        threshold_m: Near-collision distance.
        box_distance: How a box's distance is read from its LIDAR points: ``median`` (the
            paper's) or ``nearest`` (see :func:`box_distances`).
        progress: Show a progress bar per pass.

    Returns:
        ``out``.
    """
    src, out = Path(src), Path(out)
    if (boxes is None) == (detector is None):
        raise ValueError("give exactly one of boxes (per-frame arrays) or detector")
    if box_distance not in BOX_DISTANCE_RULES:
        raise ValueError(f"box_distance must be one of {BOX_DISTANCE_RULES}, got {box_distance!r}")
    corrections = corrections if corrections is not None else Corrections()
    if corrections.per_recording:  # a file with a recordings: section, as annotate_folder reads
        if src.stem not in corrections.recordings:
            raise ValueError(
                f"{corrections.source}: no section for recording {src.stem!r} (sections: "
                f"{', '.join(sorted(corrections.recordings)) or 'none'})"
            )
        corrections = corrections.for_recording(src.stem)
    with RawRecording(src) as raw:
        num = raw.num_frames
        if num < 1:
            raise AnnotationError(f"{src}: the recording has no frames")
        if boxes is not None and len(boxes) != num:
            raise AnnotationError(f"{src}: {len(boxes)} box lists for {num} frames")
        corrections.check(num, src.stem)
        first = raw.left(0)
        height, width = first.shape[:2]
        size = (image_size, image_size) if image_size else (width, height)
        frame_calib = _frame_calibration(calib, width, height, src)
        cameras = ("left", "right") if raw.has_right else ("left",)
        extra = {
            "annotation": {
                "calibration": frame_calib.to_dict(),
                "original_size": [width, height],
                "boxes": "files" if boxes is not None else repr(detector),
                "score_threshold": score_threshold,
                "nms_iou": nms_iou,
                "corrections": corrections.source if corrections.frames else None,
                "threshold_m": threshold_m,
                "box_distance": box_distance,
            }
        }
        with RecordingWriter(
            out,
            num_frames=num,
            height=size[1],
            width=size[0],
            cameras=cameras,
            fps=fps,
            source=str(src),
            extra=extra,
        ) as writer:
            kept = []
            for i in tqdm(range(num), desc=f"{src.stem} left", disable=not progress, leave=False):
                img = first if i == 0 else raw.left(i)
                _check_size(img, width, height, src, "left_imgs", i)
                found = _box_rows(detector(img) if detector is not None else boxes[i], src, i)
                found = filter_boxes(found, score_threshold=score_threshold, nms_iou=nms_iou)
                kept.append(corrections.apply(i, found))
                writer.write_frame("left", i, _resize(img, size))
            del first
            distances = [
                box_distances(kept[i], raw.cloud(i), frame_calib, box_distance)
                for i in tqdm(
                    range(num), desc=f"{src.stem} clouds", disable=not progress, leave=False
                )
            ]
            if raw.has_right:
                for i in tqdm(
                    range(num), desc=f"{src.stem} right", disable=not progress, leave=False
                ):
                    img = raw.right(i)
                    _check_size(img, width, height, src, "right_imgs", i)
                    writer.write_frame("right", i, _resize(img, size))
            labels = np.array([frame_label(d, threshold_m) for d in distances], dtype=np.uint8)
            overridden = np.zeros(num, dtype=bool)
            for i in range(num):
                label = corrections.label_override(i)
                if label is not None:
                    labels[i], overridden[i] = label, True
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames → NaN
                min_dist = np.array([np.nanmin(d) if len(d) else np.nan for d in distances])
            writer.set_labels(labels, min_dist)
            writer.set_ground_truth(
                boxes=_pad([b[:, :4] for b in kept], 4),
                box_scores=_pad([b[:, 4] for b in kept], 1)[..., 0],
                box_distance_m=_pad(distances, 1)[..., 0],
                num_boxes=np.array([len(b) for b in kept], dtype=np.int32),
                label_overridden=overridden,
            )
    return out


def _box_rows(found, src: Path, i: int) -> np.ndarray:
    """``(n, 5)`` boxes from a detector's or a box list's rows; one box may come as 5 values."""
    try:
        rows = np.asarray(found, dtype=np.float64)
    except (TypeError, ValueError):
        rows = None
    if rows is not None and rows.size == 0:
        return np.zeros((0, 5))
    if rows is not None and rows.shape == (5,):
        return rows.reshape(1, 5)
    if rows is None or rows.ndim != 2 or rows.shape[1] != 5:
        # Never regroup: 5 rows of 6 values would read as 6 boxes of garbage.
        raise AnnotationError(
            f"{src}: frame {i}: boxes of shape {np.shape(found)}, expected (n, 5) rows of "
            "x1 y1 x2 y2 score"
        )
    return rows


def _check_size(img: np.ndarray, width: int, height: int, src: Path, key: str, i: int) -> None:
    if img.shape[:2] != (height, width):
        raise AnnotationError(
            f"{src}: {key} frame {i} is {img.shape[1]}x{img.shape[0]}, frame 0 of left_imgs "
            f"is {width}x{height}"
        )


def _resize(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    if img.shape[1::-1] == size:
        return img
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA)


def annotate_folder(
    src_dir: str | Path,
    out_dir: str | Path,
    *,
    calib: Calibration,
    boxes_dir: str | Path | None = None,
    box_pattern: str = "*.txt",
    box_first_index: int | None = None,
    detector: PersonDetector | None = None,
    corrections: Corrections | None = None,
    progress: bool = True,
    **kwargs,
) -> list[Path]:
    """Annotate every ``*.mat`` in ``src_dir`` (or the one file ``src_dir``) into ``out_dir``.

    Recording ``NAME.mat`` becomes ``out_dir/NAME``; its boxes come from ``boxes_dir/NAME/``
    (for a single file, ``boxes_dir`` itself may hold its box files) or from ``detector``.
    Resumable: a finished ``out_dir/NAME`` is skipped; a half-written one (a folder lacking
    ``meta.json``) is redone, and the temporary folders of killed runs are removed. A failure
    stops the run with an :class:`AnnotationError` naming the recording (a failed write, such
    as a full disk, with a :class:`~ttczoo.data.recordings.RecordingWriteError`); finished
    recordings stay as they are, and Ctrl-C or SIGTERM leave no temporary folder. One
    annotation at a time writes into ``out_dir`` (a second waits for its lock).

    Args:
        src_dir: Folder of raw ``.mat`` recordings, or one ``.mat`` file.
        out_dir: Folder of ttczoo recordings.
        calib: Calibration (all recordings).
        boxes_dir: Folder of per-recording box folders (exactly one of this and ``detector``).
        box_pattern: Glob of the box files.
        box_first_index: Number of the first frame's box file (None: inferred, see
            :func:`read_box_dir`).
        detector: Person detector.
        corrections: Hand corrections; a file with a ``recordings`` section is needed for more
            than one recording.
        progress: Progress bars.
        **kwargs: More :func:`annotate_recording` options (image_size, fps, score_threshold,
            nms_iou, threshold_m, box_distance).

    Returns:
        The recording folders, in name order.
    """
    src_dir, out_dir = Path(src_dir), Path(out_dir)
    if src_dir.is_file():
        mats = [src_dir]
    elif src_dir.is_dir():
        mats = sorted(src_dir.glob("*.mat"))
        if not mats:
            raise FileNotFoundError(f"no .mat recordings in {src_dir}")
    else:
        raise FileNotFoundError(f"raw recordings not found: {src_dir}")
    if (boxes_dir is None) == (detector is None):
        raise ValueError("give exactly one of boxes_dir or detector")
    if corrections is not None:
        if corrections.per_recording:
            unknown = sorted(set(corrections.recordings) - {m.stem for m in mats})
            if unknown:
                raise ValueError(
                    f"{corrections.source}: no recording named {', '.join(unknown)} in {src_dir}"
                )
        elif len(mats) > 1 and corrections.frames:
            raise ValueError(
                f"{corrections.source}: corrections for {len(mats)} recordings need a "
                "'recordings: {name: {frames: ...}}' section"
            )
    out_dir.mkdir(parents=True, exist_ok=True)
    with exclusive(out_dir), sigterm_as_exit():
        remove_partial_recordings(out_dir)  # left by a killed run: we hold the folder's lock
        return _annotate_each(
            mats,
            out_dir,
            calib=calib,
            boxes_dir=boxes_dir,
            box_pattern=box_pattern,
            box_first_index=box_first_index,
            detector=detector,
            corrections=corrections,
            progress=progress,
            **kwargs,
        )


def _annotate_each(
    mats: list[Path],
    out_dir: Path,
    *,
    calib: Calibration,
    boxes_dir: str | Path | None,
    box_pattern: str,
    box_first_index: int | None,
    detector: PersonDetector | None,
    corrections: Corrections | None,
    progress: bool,
    **kwargs,
) -> list[Path]:
    done: list[Path] = []
    for mat in tqdm(mats, desc="annotate", unit="rec", disable=not progress):
        target = out_dir / mat.stem
        if is_complete_recording(target):
            done.append(target)
            continue
        try:
            boxes = None
            if boxes_dir is not None:
                with RawRecording(mat) as raw:
                    num = raw.num_frames
                folder = Path(boxes_dir) / mat.stem
                if not folder.is_dir() and len(mats) == 1:
                    folder = Path(boxes_dir)
                boxes = read_box_dir(folder, num, pattern=box_pattern, first_index=box_first_index)
            annotate_recording(
                mat,
                target,
                calib=calib,
                boxes=boxes,
                detector=detector,
                corrections=corrections.for_recording(mat.stem) if corrections else None,
                progress=progress,
                **kwargs,
            )
        except RecordingWriteError:
            raise  # a full disk, not the recording: the message names what was being written
        except Exception as e:
            hint = getattr(e, "hint", None)
            raise AnnotationError(f"annotating {mat.name} failed: {e}", hint=hint) from e
        done.append(target)
    return done
