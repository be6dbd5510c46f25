"""Recordings on disk: one folder per recording, frames stored once, labels per frame.

Layout of a recording folder::

    rec_0000/
      meta.json        format, version, fps, num_frames, height, width, cameras, source, extra
      left.npy         (F, H, W, 3) uint8 RGB, memory-mapped for random access
      right.npy        optional, same shape (the stereo partner, same instants)
      labels.csv       frame,near_collision[,min_distance_m]
      ground_truth.npz optional per-frame arrays (synthetic world, annotation)

A window of N frames reads N slices of the memory map, so every frame is stored once however
many windows use it. Folders are written under a temporary name (``NAME.partial-XXXXXXXX``)
and renamed when complete, so an interrupted write never leaves a folder that looks finished;
frame files are allocated whole before the first frame, so a full disk fails at once, naming
the recording, and leaves whatever was there before.

A folder of recordings never loses one silently: :func:`find_recordings` refuses a folder that
holds an incomplete recording (a missing or broken ``meta.json``, frames or ``labels.csv``),
naming it and what it lacks, since leaving it out would change the split by recording of all the
others. Temporary folders of interrupted writes are left out with a warning.
"""

from __future__ import annotations

import csv
import errno
import json
import os
import shutil
import uuid
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ttczoo.data.errors import DataError
from ttczoo.task import FPS

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "Recording",
    "RecordingError",
    "RecordingWriteError",
    "RecordingWriter",
    "find_recordings",
    "is_complete_recording",
    "is_partial",
    "read_label_csv",
    "recording_problem",
    "remove_partial_recordings",
]

FORMAT = "ttczoo-recording"
FORMAT_VERSION = 1
META = "meta.json"
LABELS = "labels.csv"
GROUND_TRUTH = "ground_truth.npz"
_TMP_MARK = ".partial-"
#: Files of which any one makes a folder a recording (finished or not).
_RECORDING_FILES = (META, LABELS, "left.npy", "right.npy", GROUND_TRUTH)
_META_KEYS = {"fps": float, "num_frames": int, "height": int, "width": int}
_LABELS_HINT = (
    "labels are a text CSV with the header frame,near_collision[,min_distance_m] and one row "
    "per frame (0, 1, 2, ...)"
)


class RecordingError(DataError):
    """A recording folder is missing, incomplete or inconsistent."""


class RecordingWriteError(OSError):
    """Writing a recording failed (a full disk, ...); nothing of it was left behind.

    ``errno`` is the failure's (``errno.ENOSPC`` for a full disk); the message names the
    recording and the step.
    """

    def __str__(self) -> str:
        return str(self.strerror)


def _frames_file(camera: str) -> str:
    return f"{camera}.npy"


def is_partial(path: Path | str) -> bool:
    """True for the temporary folder of a write in progress (or of one that was killed)."""
    return _TMP_MARK in Path(path).name


def _read_meta(path: Path) -> dict:
    """``path/meta.json``, checked; a RecordingError names what is wrong."""
    meta_path = path / META
    if not meta_path.is_file():
        raise RecordingError(
            f"recording {path}: {META} is missing",
            hint="an interrupted write or copy? Write or copy the recording again",
        )
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RecordingError(
            f"recording {path}: {META} is not valid JSON, truncated? ({e})",
            hint="an interrupted write or copy? Write or copy the recording again",
        ) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise RecordingError(f"recording {path}: {META} is not a {FORMAT} file")
    for key, kind in _META_KEYS.items():
        try:
            meta[key] = kind(meta[key])
        except KeyError:
            raise RecordingError(f"recording {path}: {META} has no {key}") from None
        except (TypeError, ValueError):
            raise RecordingError(
                f"recording {path}: {META} has {key}={meta[key]!r}, not a number"
            ) from None
    cameras = meta.get("cameras")
    if not isinstance(cameras, list) or not cameras or not all(isinstance(c, str) for c in cameras):
        raise RecordingError(
            f"recording {path}: {META} has cameras={cameras!r}, not a list of names"
        )
    return meta


def recording_problem(path: Path | str) -> str | None:
    """What keeps ``path`` from being a finished recording (``"labels.csv is missing"``), or None.

    Reads ``meta.json`` and looks at the other files' presence and size, not their contents.
    """
    path = Path(path)
    if is_partial(path):
        return "a temporary folder of an unfinished write"
    try:
        meta = _read_meta(path)
    except RecordingError as e:
        return str(e).removeprefix(f"recording {path}: ")
    frame_bytes = meta["num_frames"] * meta["height"] * meta["width"] * 3
    for camera in meta["cameras"]:
        frames = path / _frames_file(camera)
        if not frames.is_file():
            return f"{frames.name} is missing (camera {camera})"
        if frames.stat().st_size < frame_bytes:
            return (
                f"{frames.name} is truncated ({frames.stat().st_size} bytes, {frame_bytes} needed)"
            )
    if not (path / LABELS).is_file():
        return f"{LABELS} is missing"
    return None


def is_complete_recording(path: Path | str) -> bool:
    """True when `path` is a finished recording folder (not a temporary one)."""
    return recording_problem(path) is None


def _looks_like_recording(path: Path) -> bool:
    return any((path / name).exists() for name in _RECORDING_FILES)


def find_recordings(root: Path | str) -> list[Path]:
    """Finished recording folders directly under `root` (or `root` itself), sorted by name.

    Folders that hold none of a recording's files are not recordings and are passed over;
    temporary folders of interrupted writes are left out with a warning.

    Raises:
        RecordingError: `root` does not exist, or it (or a folder in it) is an incomplete
            recording: an error, not a recording fewer, since leaving one out silently would
            change the split by recording of all the others. The message names each folder and
            what it lacks.
    """
    root = Path(root)
    if not root.is_dir():
        raise RecordingError(
            f"recordings folder {root} "
            + ("is a file, not a folder" if root.exists() else "does not exist"),
            hint="give the folder that holds the recording folders (or one recording folder)",
        )
    if _looks_like_recording(root):
        problem = recording_problem(root)
        if problem is not None:
            raise RecordingError(
                f"recording {root} is incomplete: {problem}",
                hint="write or copy it again (a folder of videos or images is a Videos source)",
            )
        return [root]
    found, incomplete, partial = [], [], []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        if is_partial(folder):
            partial.append(folder.name)
        elif _looks_like_recording(folder):
            problem = recording_problem(folder)
            if problem is None:
                found.append(folder)
            else:
                incomplete.append(f"{folder.name}: {problem}")
    if incomplete:
        shown = "; ".join(incomplete[:5]) + ("; ..." if len(incomplete) > 5 else "")
        raise RecordingError(
            f"{root}: {len(incomplete)} incomplete recording folder(s): {shown}",
            hint="an interrupted write or copy? Write or copy them again, or move them out of "
            "the folder",
        )
    if partial:
        warnings.warn(
            f"{root}: left out {len(partial)} temporary folder(s) of interrupted writes "
            f"({', '.join(partial[:3])}{', ...' if len(partial) > 3 else ''}); remove them",
            stacklevel=2,
        )
    return found


def remove_partial_recordings(root: Path | str) -> list[Path]:
    """Remove the temporary folders of interrupted writes directly under ``root``.

    Only for a folder no other process is writing (hold its lock:
    :func:`ttczoo.data.partial.exclusive`). Returns what was removed.
    """
    root = Path(root)
    stale = sorted(p for p in root.glob(f"*{_TMP_MARK}*") if p.is_dir()) if root.is_dir() else []
    for folder in stale:
        shutil.rmtree(folder, ignore_errors=True)
    return stale


def _reserve(path: Path) -> None:
    """Allocate all of ``path`` now, so that a full disk fails here, as an OSError, rather
    than as a SIGBUS that kills the process when a memory-mapped page is first written."""
    if not hasattr(os, "posix_fallocate"):  # macOS, Windows: writes as they come
        return
    with open(path, "r+b") as f:
        try:
            os.posix_fallocate(f.fileno(), 0, os.fstat(f.fileno()).st_size)
        except OSError as e:
            if e.errno not in (errno.EINVAL, errno.EOPNOTSUPP, errno.ENOSYS):
                raise  # ENOSPC above all; a filesystem that cannot say is left as it was


class RecordingWriter:
    """Writes one recording atomically.

    Frames go straight into memory-mapped ``.npy`` files, allocated whole on entry, in a
    temporary sibling folder; on a clean exit labels and metadata are written and the folder is
    renamed into place (a recording already there is replaced only then). On an exception (a
    full disk, Ctrl-C, SIGTERM where :func:`ttczoo.data.partial.sigterm_as_exit` is on) the
    temporary folder is removed; a failed write raises :class:`RecordingWriteError`, naming
    the recording and the step.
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
        shape = (self.num_frames, self.height, self.width, 3)
        step = f"creating {self._tmp.name}"
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._tmp.mkdir()
            for camera in self.cameras:
                file = self._tmp / _frames_file(camera)
                step = f"allocating {file.name} ({np.prod(shape) / 1e6:.1f} MB)"
                self._frames[camera] = np.lib.format.open_memmap(
                    file, mode="w+", dtype=np.uint8, shape=shape
                )
                _reserve(file)
                self._written[camera] = np.zeros(self.num_frames, dtype=bool)
        except BaseException as e:
            self._discard()
            if isinstance(e, OSError):
                raise self._write_error(e, step) from e
            raise
        return self

    def _discard(self) -> None:
        self._frames.clear()
        shutil.rmtree(self._tmp, ignore_errors=True)

    def _write_error(self, error: OSError, step: str) -> RecordingWriteError:
        return RecordingWriteError(
            error.errno,
            f"recording {self.path}: {step} failed: {error.strerror or error}; nothing of it "
            "was written"
            + (" (the recording already there is kept)" if self.path.exists() else ""),
        )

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
            self._discard()
            return
        try:
            self._finish()
        except BaseException:
            self._discard()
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
        step = "flushing the frames"
        try:
            for frames in self._frames.values():
                frames.flush()
            self._frames.clear()
            step = f"writing {LABELS}"
            _write_labels(self._tmp / LABELS, self._labels, self._min_distance)
            if self._ground_truth:
                step = f"writing {GROUND_TRUTH}"
                np.savez_compressed(self._tmp / GROUND_TRUTH, **self._ground_truth)
            step = f"writing {META}"
            self._write_meta()
            step = f"renaming {self._tmp.name} to {self.path.name}"
            self._replace()
        except OSError as e:
            raise self._write_error(e, step) from e

    def _write_meta(self) -> None:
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

    def _replace(self) -> None:
        if not self.path.exists():
            os.replace(self._tmp, self.path)
            return
        # Move the old recording aside first: it goes only once the new one is in place.
        old = self.path.with_name(f"{self.path.name}{_TMP_MARK}old-{uuid.uuid4().hex[:8]}")
        os.replace(self.path, old)
        os.replace(self._tmp, self.path)
        shutil.rmtree(old, ignore_errors=True)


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
        RecordingError: A missing file, one that is not a text CSV, missing columns, or a bad
            row (its line named).
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"label file {path} is missing", hint=_LABELS_HINT)
    try:
        return _read_labels(path)
    except UnicodeDecodeError as e:
        raise RecordingError(
            f"{path}: not a text CSV (byte {e.start} is not UTF-8 text)", hint=_LABELS_HINT
        ) from None
    except csv.Error as e:
        raise RecordingError(f"{path}: not a readable CSV ({e})", hint=_LABELS_HINT) from None


def _read_labels(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    with open(path, newline="", encoding="utf-8-sig") as f:  # -sig: a spreadsheet's BOM
        reader = csv.DictReader(f)
        fields = reader.fieldnames or []
        if not {"frame", "near_collision"} <= set(fields):
            raise RecordingError(
                f"{path}: needs columns 'frame,near_collision', found {fields}", hint=_LABELS_HINT
            )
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
        self.meta = _read_meta(self.path)
        self.fps = self.meta["fps"]
        self.num_frames = self.meta["num_frames"]
        self.height, self.width = self.meta["height"], self.meta["width"]
        self.cameras: tuple[str, ...] = tuple(self.meta["cameras"])
        self.labels, self.min_distance_m = read_label_csv(self.path / LABELS)
        if len(self.labels) != self.num_frames:
            raise RecordingError(
                f"recording {self.path}: {LABELS} has {len(self.labels)} frames but "
                f"{META} says {self.num_frames} (truncated?)"
            )
        for camera in self.cameras:
            self._check_frames(camera)
        self._maps: dict[str, np.ndarray] = {}

    def _check_frames(self, camera: str) -> None:
        path = self.path / _frames_file(camera)
        if not path.is_file():
            raise RecordingError(
                f"recording {self.path}: frames of camera {camera} ({path.name}) missing"
            )
        expected = (self.num_frames, self.height, self.width, 3)
        try:
            frames = np.load(path, mmap_mode="r")
        except ValueError as e:
            # numpy refuses a memmap whose file is shorter than its header says
            frame_bytes = self.height * self.width * 3
            complete = max(0, (path.stat().st_size - 128) // frame_bytes)
            raise RecordingError(
                f"recording {self.path}: {path.name} is truncated or corrupt ({e}); "
                f"frames from about frame {min(complete, self.num_frames - 1)} on are unreadable"
            ) from None
        if frames.shape != expected or frames.dtype != np.uint8:
            raise RecordingError(
                f"recording {self.path}: {path.name} holds {frames.dtype}{frames.shape}, "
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
