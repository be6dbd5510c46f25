"""Recordings on disk: one folder per recording, frames stored once, labels per frame.

Layout of a recording folder::

    rec_0000/
      meta.json        format, version, fps, num_frames, height, width, cameras, source, extra
      left.npy         (F, H, W, 3) uint8 RGB, memory-mapped for random access
      right.npy        optional, same shape (the stereo partner, same instants)
      labels.csv       frame,near_collision[,min_distance_m]
      ground_truth.npz optional per-frame arrays (synthetic world, annotation)

A window of N frames reads N slices of the memory map, so every frame is stored once however
many windows use it. Folders are written under a temporary name and renamed when complete,
so an interrupted write never leaves a folder that looks finished.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import uuid
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ttczoo.task import FPS

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "Recording",
    "RecordingError",
    "RecordingWriter",
    "find_recordings",
    "is_complete_recording",
    "read_label_csv",
]

FORMAT = "ttczoo-recording"
FORMAT_VERSION = 1
META = "meta.json"
LABELS = "labels.csv"
GROUND_TRUTH = "ground_truth.npz"
_TMP_MARK = ".partial-"


class RecordingError(ValueError):
    """A recording folder is missing, incomplete or inconsistent."""


def _frames_file(camera: str) -> str:
    return f"{camera}.npy"


def is_complete_recording(path: Path | str) -> bool:
    """True when `path` is a finished recording folder (not a temporary one)."""
    path = Path(path)
    if _TMP_MARK in path.name or not (path / META).is_file():
        return False
    try:
        meta = json.loads((path / META).read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return (
        meta.get("format") == FORMAT
        and all((path / _frames_file(c)).is_file() for c in meta.get("cameras", ()))
        and (path / LABELS).is_file()
    )


def find_recordings(root: Path | str) -> list[Path]:
    """Finished recording folders directly under `root` (or `root` itself), sorted by name."""
    root = Path(root)
    if not root.is_dir():
        raise RecordingError(f"recordings folder {root} does not exist")
    if is_complete_recording(root):
        return [root]
    return sorted(p for p in root.iterdir() if p.is_dir() and is_complete_recording(p))


class RecordingWriter:
    """Writes one recording atomically.

    Frames go straight into memory-mapped ``.npy`` files in a temporary sibling folder; on a
    clean exit labels and metadata are written and the folder is renamed into place. On an
    exception the temporary folder is removed.
    """

    def __init__(
        self,
        path: Path | str,
        *,
        num_frames: int,
        height: int,
        width: int,
        cameras: Sequence[str] = ("left",),
        fps: float = FPS,
        source: str = "",
        extra: dict | None = None,
    ) -> None:
        if num_frames < 1:
            raise ValueError(f"a recording needs at least one frame, got num_frames={num_frames}")
        if not cameras or len(set(cameras)) != len(cameras):
            raise ValueError(f"cameras must be distinct names, got {list(cameras)}")
        self.path = Path(path)
        if self.path.name in ("", ".", ".."):
            # Finishing replaces the folder: never let that be a parent (or the cache itself).
            raise ValueError(f"a recording folder needs a name, got {str(path)!r}")
        self.num_frames, self.height, self.width = int(num_frames), int(height), int(width)
        self.cameras = tuple(cameras)
        self.fps, self.source, self.extra = float(fps), source, dict(extra or {})
        self._tmp = self.path.with_name(f"{self.path.name}{_TMP_MARK}{uuid.uuid4().hex[:8]}")
        self._frames: dict[str, np.memmap] = {}
        self._written: dict[str, np.ndarray] = {}
        self._labels: np.ndarray | None = None
        self._min_distance: np.ndarray | None = None
        self._ground_truth: dict[str, np.ndarray] = {}

    def __enter__(self) -> RecordingWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp.mkdir()
        shape = (self.num_frames, self.height, self.width, 3)
        for camera in self.cameras:
            self._frames[camera] = np.lib.format.open_memmap(
                self._tmp / _frames_file(camera), mode="w+", dtype=np.uint8, shape=shape
            )
            self._written[camera] = np.zeros(self.num_frames, dtype=bool)
        return self

    def write_frame(self, camera: str, index: int, frame: np.ndarray) -> None:
        """Store frame `index` of `camera`: (H, W, 3) uint8 RGB."""
        if camera not in self._frames:
            raise KeyError(f"camera {camera!r} not declared; cameras: {list(self.cameras)}")
        expected = (self.height, self.width, 3)
        if frame.shape != expected or frame.dtype != np.uint8:
            raise ValueError(
                f"{self.path.name}: frame {index} of {camera} is {frame.dtype}{frame.shape}, "
                f"expected uint8{expected}"
            )
        self._frames[camera][index] = frame
        self._written[camera][index] = True

    def set_labels(
        self, near_collision: np.ndarray, min_distance_m: np.ndarray | None = None
    ) -> None:
        """Per-frame near-collision labels (0/1) and optionally the closest person's distance."""
        labels = np.asarray(near_collision)
        if labels.shape != (self.num_frames,):
            raise ValueError(f"labels have shape {labels.shape}, expected ({self.num_frames},)")
        if not np.isin(labels, (0, 1)).all():
            raise ValueError("near_collision labels must be 0 or 1")
        self._labels = labels.astype(np.uint8)
        if min_distance_m is not None:
            dist = np.asarray(min_distance_m, dtype=np.float32)
            if dist.shape != (self.num_frames,):
                raise ValueError(f"min_distance_m has shape {dist.shape}, expected labels' shape")
            self._min_distance = dist

    def set_ground_truth(self, **arrays: np.ndarray) -> None:
        """Extra per-frame arrays, saved as ``ground_truth.npz``."""
        self._ground_truth.update({k: np.asarray(v) for k, v in arrays.items()})

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self._frames.clear()
            shutil.rmtree(self._tmp, ignore_errors=True)
            return
        try:
            self._finish()
        except BaseException:
            self._frames.clear()
            shutil.rmtree(self._tmp, ignore_errors=True)
            raise

    def _finish(self) -> None:
        for camera, written in self._written.items():
            if not written.all():
                missing = np.flatnonzero(~written)
                raise RecordingError(
                    f"{self.path.name}: {len(missing)} frame(s) of {camera} never written, "
                    f"first is frame {missing[0]}"
                )
        if self._labels is None:
            raise RecordingError(f"{self.path.name}: set_labels() was never called")
        for frames in self._frames.values():
            frames.flush()
        self._frames.clear()
        _write_labels(self._tmp / LABELS, self._labels, self._min_distance)
        if self._ground_truth:
            np.savez_compressed(self._tmp / GROUND_TRUTH, **self._ground_truth)
        meta = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "fps": self.fps,
            "num_frames": self.num_frames,
            "height": self.height,
            "width": self.width,
            "cameras": list(self.cameras),
            "source": self.source,
            "extra": self.extra,
        }
        (self._tmp / META).write_text(json.dumps(meta, indent=2))
        if self.path.exists():
            shutil.rmtree(self.path)
        os.replace(self._tmp, self.path)


def _write_labels(path: Path, labels: np.ndarray, min_distance: np.ndarray | None) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            ["frame", "near_collision"] + (["min_distance_m"] if min_distance is not None else [])
        )
        for i, label in enumerate(labels):
            row = [i, int(label)]
            if min_distance is not None:
                d = float(min_distance[i])
                row.append("" if np.isnan(d) else f"{d:.4f}")
            writer.writerow(row)


def read_label_csv(path: Path | str) -> tuple[np.ndarray, np.ndarray | None]:
    """Labels ``frame,near_collision[,min_distance_m]``, frames 0, 1, 2, … in order.

    The one reader of label files: a recording's ``labels.csv`` and a video's ``<stem>.csv``.

    Returns:
        ``(near_collision uint8, min_distance_m float32 or None)``, one value per frame.

    Raises:
        RecordingError: A missing file, missing columns, or a bad row (its line named).
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"label file {path} is missing")
    with open(path, newline="", encoding="utf-8-sig") as f:  # -sig: a spreadsheet's BOM
        reader = csv.DictReader(f)
        fields = reader.fieldnames or []
        if not {"frame", "near_collision"} <= set(fields):
            raise RecordingError(f"{path}: needs columns 'frame,near_collision', found {fields}")
        has_dist = "min_distance_m" in fields
        labels, dists = [], []
        for line, row in enumerate(reader, start=2):
            try:
                frame, label = int(row["frame"]), int(row["near_collision"])
                dist = row.get("min_distance_m") if has_dist else None
                dists.append(float(dist) if dist not in (None, "") else np.nan)
            except (TypeError, ValueError):
                raise RecordingError(f"{path} line {line}: cannot read {dict(row)}") from None
            if frame != len(labels):
                raise RecordingError(
                    f"{path} line {line}: frame {frame} out of order, expected frame {len(labels)}"
                )
            if label not in (0, 1):
                raise RecordingError(
                    f"{path} line {line}: near_collision must be 0 or 1, got {label}"
                )
            labels.append(label)
    dist_array = np.asarray(dists, dtype=np.float32) if has_dist else None
    return np.asarray(labels, dtype=np.uint8), dist_array


class Recording:
    """A finished recording folder, opened lazily.

    Metadata and labels are read and checked on construction; frame files are memory-mapped on
    first access, so a Recording pickles cheaply to loader workers and each worker maps its own.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.name = self.path.name
        meta_path = self.path / META
        if not meta_path.is_file():
            raise RecordingError(f"recording {self.path}: {META} is missing (incomplete write?)")
        try:
            self.meta = json.loads(meta_path.read_text())
        except json.JSONDecodeError as e:
            raise RecordingError(f"recording {self.path}: {META} is not valid JSON: {e}") from None
        if self.meta.get("format") != FORMAT:
            raise RecordingError(f"recording {self.path}: {META} is not a {FORMAT} file")
        self.fps = float(self.meta["fps"])
        self.num_frames = int(self.meta["num_frames"])
        self.height, self.width = int(self.meta["height"]), int(self.meta["width"])
        self.cameras: tuple[str, ...] = tuple(self.meta["cameras"])
        self.labels, self.min_distance_m = read_label_csv(self.path / LABELS)
        if len(self.labels) != self.num_frames:
            raise RecordingError(
                f"recording {self.name}: {LABELS} has {len(self.labels)} frames but "
                f"{META} says {self.num_frames}"
            )
        for camera in self.cameras:
            self._check_frames(camera)
        self._maps: dict[str, np.ndarray] = {}

    def _check_frames(self, camera: str) -> None:
        path = self.path / _frames_file(camera)
        if not path.is_file():
            raise RecordingError(
                f"recording {self.name}: frames of camera {camera} ({path.name}) missing"
            )
        expected = (self.num_frames, self.height, self.width, 3)
        try:
            frames = np.load(path, mmap_mode="r")
        except ValueError as e:
            # numpy refuses a memmap whose file is shorter than its header says
            frame_bytes = self.height * self.width * 3
            complete = max(0, (path.stat().st_size - 128) // frame_bytes)
            raise RecordingError(
                f"recording {self.name}: {path.name} is truncated or corrupt ({e}); "
                f"frames from about frame {min(complete, self.num_frames - 1)} on are unreadable"
            ) from None
        if frames.shape != expected or frames.dtype != np.uint8:
            raise RecordingError(
                f"recording {self.name}: {path.name} holds {frames.dtype}{frames.shape}, "
                f"expected uint8{expected} (missing frames?)"
            )

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_maps"] = {}  # each process maps the files itself
        return state

    def frames(self, camera: str, indices: Sequence[int] | np.ndarray) -> np.ndarray:
        """Frames `indices` of `camera` as (K, H, W, 3) uint8 RGB."""
        if camera not in self.cameras:
            raise KeyError(
                f"recording {self.name} has no camera {camera!r}; has {list(self.cameras)}"
            )
        frames = self._maps.get(camera)
        if frames is None:
            frames = self._maps[camera] = np.load(self.path / _frames_file(camera), mmap_mode="r")
        indices = np.asarray(indices)
        if indices.size and (indices.min() < 0 or indices.max() >= self.num_frames):
            raise IndexError(
                f"recording {self.name}: frame indices {indices.tolist()} outside "
                f"0..{self.num_frames - 1}"
            )
        return np.ascontiguousarray(frames[indices])

    def ground_truth(self) -> dict[str, np.ndarray]:
        """Extra per-frame arrays (empty when the recording has none)."""
        path = self.path / GROUND_TRUTH
        if not path.is_file():
            return {}
        with np.load(path) as data:
            return {k: data[k] for k in data.files}

    def __repr__(self) -> str:
        return (
            f"Recording({self.name!r}, frames={self.num_frames}, {self.width}x{self.height}, "
            f"fps={self.fps:g}, cameras={list(self.cameras)})"
        )
