"""Plain videos and image folders, ingested once into ttczoo recordings in the cache.

A source is a video file (any container OpenCV decodes: .mp4, .avi, .mkv, .mov, ...) or a folder
of images (.png, .jpg, ... sorted naturally: ``2.png`` before ``10.png``). Its optional labels
are a CSV ``frame,near_collision[,min_distance_m]`` indexed by **source** frame (0-based):

    walk.mp4 + walk.csv                   a video and its labels (same stem, same folder)
    seq_01/000001.png … + seq_01/labels.csv  an image sequence and its labels

Ingestion decodes strictly sequentially (OpenCV seeking is inexact), resamples to the model's
frame rate and stores square frames of ``store_size`` px::

    source frames i at source_fps ──keep i(j) = floor(j · source_fps / fps)──► output frame j
    label[j] = source label[i(j)]     (the label of the source frame the output frame comes from)

Kept frames are spooled to a temporary file while decoding (the frame count is only known at the
end), then written as one recording with RecordingWriter (atomic) under
``ttczoo_home()/videos/<key>/<name>``, the key hashing the source's size and mtime and the
parameters, so a second use costs nothing. A source without labels gets all-zero labels and
``extra.labelled = False``: it serves ``predict`` only.

Nothing half-made stays in the cache: one process ingests into it at a time (its lock), a
failure (a truncated video, a full disk, Ctrl-C, SIGTERM) removes its spool and its folders, and
what a killed run left (spools, temporary recordings, empty folders) is removed by the next.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import uuid
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from ttczoo.cache import ttczoo_home
from ttczoo.data.errors import DataError
from ttczoo.data.partial import exclusive, sigterm_as_exit
from ttczoo.data.recordings import (
    Recording,
    RecordingWriteError,
    RecordingWriter,
    is_complete_recording,
    read_label_csv,
    remove_partial_recordings,
)
from ttczoo.task import FPS

__all__ = [
    "IMAGE_SUFFIXES",
    "VIDEO_SUFFIXES",
    "VideoDecodeError",
    "VideoSource",
    "check_video_sources",
    "find_video_sources",
    "image_files",
    "ingest_video",
    "ingest_videos",
    "is_labelled",
]

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
IMAGE_FOLDER_LABELS = "labels.csv"
DEFAULT_IMAGE_FPS = FPS
INGEST_VERSION = 1
_CHUNK = 256  # frames copied from the spool per step
_SPOOL = ".spool-"
_SOURCES_HINT = (
    "give a video file (" + ", ".join(VIDEO_SUFFIXES) + "), a folder of images, or a folder of them"
)


class VideoDecodeError(DataError):
    """A video or image sequence that is none, or that cannot be decoded to its end."""


@dataclass(frozen=True)
class VideoSource:
    """One video file or image folder and its optional label CSV."""

    path: Path
    is_image_folder: bool
    labels: Path | None

    @property
    def name(self) -> str:
        return self.path.name if self.is_image_folder else self.path.stem


def _natural_key(path: Path) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def image_files(folder: Path) -> list[Path]:
    """The images of ``folder`` in natural order (``2.png`` before ``10.png``)."""
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
    return sorted(files, key=_natural_key)


def _source(path: Path) -> VideoSource:
    if path.is_dir():
        labels = path / IMAGE_FOLDER_LABELS
        return VideoSource(path, True, labels if labels.is_file() else None)
    labels = path.with_suffix(".csv")
    return VideoSource(path, False, labels if labels.is_file() else None)


def find_video_sources(path: Path | str) -> list[VideoSource]:
    """The sources under `path`: a video file, an image folder, or a folder of either.

    A folder that holds images itself is one image sequence; otherwise its videos and its
    subfolders that hold images are the sources, sorted by name.
    """
    # Resolved: "." or ".." would otherwise name the recording "" or "..", and its folder in the
    # cache would be the cache itself.
    path = Path(path).expanduser().resolve()
    if path.is_file():
        if path.suffix.lower() not in VIDEO_SUFFIXES:
            raise VideoDecodeError(f"{path}: not a video file", hint=_SOURCES_HINT)
        return [_source(path)]
    if not path.is_dir():
        raise FileNotFoundError(f"videos {path} does not exist")
    if image_files(path):
        return [_source(path)]
    entries = sorted(path.iterdir(), key=_natural_key)
    sources = [
        _source(p)
        for p in entries
        if (p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES) or (p.is_dir() and image_files(p))
    ]
    if not sources:
        raise VideoDecodeError(f"{path}: no videos and no image folders found", hint=_SOURCES_HINT)
    names: dict[str, Path] = {}
    for s in sources:
        if s.name in names:
            raise VideoDecodeError(
                f"{path}: {names[s.name].name} and {s.path.name} share the name {s.name!r} "
                "(and so a label CSV); rename one"
            )
        names[s.name] = s.path
    return sources


def check_video_sources(path: Path | str) -> list[VideoSource]:
    """The sources under ``path``, each checked without decoding it: videos open, label CSVs
    read (what fails here would fail ingestion, which decodes everything first)."""
    sources = find_video_sources(path)
    for source in sources:
        if source.labels is not None:
            read_label_csv(source.labels)
        if not source.is_image_folder:
            capture = _capture(source.path)
            opened = capture.isOpened()
            capture.release()
            if not opened:
                raise _unopenable(source)
    return sources


def _capture(path: Path) -> cv2.VideoCapture:
    # FFmpeg's own report of a broken file ("moov atom not found") says less than the error
    # raised for it, and comes before it; a user's OPENCV_FFMPEG_LOGLEVEL wins.
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET
    return cv2.VideoCapture(str(path))


def _unopenable(source: VideoSource) -> VideoDecodeError:
    return VideoDecodeError(
        f"{source.path}: OpenCV cannot open it (not a video, an unsupported codec, or "
        "truncated); decoding stopped at frame 0",
        hint="play it to check it; re-encode it (e.g. ffmpeg -i IN -c:v libx264 OUT.mp4)",
    )


def _decode(source: VideoSource) -> tuple[Iterator[np.ndarray], float, int]:
    """Frames (RGB) in order, the container fps (0 when unknown), the declared frame count."""
    if source.is_image_folder:
        files = image_files(source.path)

        def images() -> Iterator[np.ndarray]:
            for i, file in enumerate(files):
                image = cv2.imread(str(file), cv2.IMREAD_COLOR)
                if image is None:
                    raise VideoDecodeError(f"image {file.name} (frame {i}) cannot be decoded")
                yield cv2.cvtColor(image, cv2.COLOR_BGR2RGB)

        return images(), 0.0, len(files)
    capture = _capture(source.path)
    if not capture.isOpened():
        raise _unopenable(source)
    fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
    declared = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)

    def frames() -> Iterator[np.ndarray]:
        try:
            while True:
                ok, frame = capture.read()
                if not ok:
                    return
                yield cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
        finally:
            capture.release()

    return frames(), (fps if math.isfinite(fps) else 0.0), max(declared, 0)


def _fingerprint(source: VideoSource) -> list:
    files = image_files(source.path) if source.is_image_folder else [source.path]
    if source.labels is not None:
        files = [*files, source.labels]
    return [[p.name, p.stat().st_size, p.stat().st_mtime_ns] for p in files]


def _cache_dir(source: VideoSource, params: dict, root: Path | None) -> Path:
    blob = json.dumps(
        {
            "version": INGEST_VERSION,
            "path": str(source.path.resolve()),
            "files": _fingerprint(source),
            **params,
        },
        sort_keys=True,
    )
    key = hashlib.sha1(blob.encode()).hexdigest()[:16]
    return (root if root is not None else ttczoo_home() / "videos") / key / source.name


def is_labelled(recording: Recording) -> bool:
    """False for a recording ingested from a source without labels."""
    return bool(recording.meta.get("extra", {}).get("labelled", True))


def ingest_video(
    source: VideoSource | Path | str,
    *,
    fps: float = FPS,
    store_size: int = 112,
    source_fps: float | None = None,
    allow_truncated: bool = False,
    root: Path | str | None = None,
) -> Path:
    """Turn one video or image folder into a ttczoo recording (reused when already there).

    Args:
        source: the video file or image folder (or a VideoSource).
        fps: frame rate of the recording (the model's).
        store_size: side of the stored square frames.
        source_fps: the source's frame rate; default the container's (videos) or 10 (images).
        allow_truncated: keep the frames decoded before a truncated or corrupt part, warning,
            instead of failing.
        root: cache folder; default ``ttczoo_home()/videos``.

    Returns:
        The recording folder.

    Raises:
        VideoDecodeError: the video cannot be opened or stops before its declared end (the
            error names the file and the frame), unless `allow_truncated`.
        ValueError: a label CSV whose frame count differs from the decoded frames.
        RecordingWriteError: writing failed (a full disk): the step is named.
    """
    if not isinstance(source, VideoSource):
        source = _source(Path(source))
    if fps <= 0 or store_size < 1:
        raise ValueError(f"fps and store_size must be positive, got {fps}, {store_size}")
    params = {"fps": fps, "store_size": store_size, "source_fps": source_fps}
    params["allow_truncated"] = allow_truncated
    dest = _cache_dir(source, params, Path(root) if root is not None else None)
    if is_complete_recording(dest):
        return dest
    cache = dest.parent.parent
    with exclusive(cache), sigterm_as_exit():
        if is_complete_recording(dest):  # another process ingested it while we waited
            return dest
        _remove_stale(cache)
        try:
            _ingest(source, dest, cache, fps, store_size, source_fps, allow_truncated)
        except BaseException:
            with contextlib.suppress(OSError):
                dest.parent.rmdir()  # only when empty: a key folder holds nothing half-made
            raise
    return dest


def _remove_stale(cache: Path) -> None:
    """What killed ingestions left in ``cache`` (whose lock we hold): spools, temporary
    recordings, key folders left empty."""
    for spool in cache.glob(f"{_SPOOL}*"):
        spool.unlink(missing_ok=True)
    for key in (p for p in cache.iterdir() if p.is_dir()):
        remove_partial_recordings(key)
        with contextlib.suppress(OSError):
            key.rmdir()  # only when empty


def _ingest(source, dest, cache, fps, store_size, source_fps, allow_truncated) -> None:
    labels = read_label_csv(source.labels) if source.labels is not None else None
    frames, container_fps, declared = _decode(source)
    rate = source_fps or (DEFAULT_IMAGE_FPS if source.is_image_folder else container_fps)
    if not rate or rate <= 0:
        raise VideoDecodeError(
            f"{source.path}: the container gives no frame rate",
            hint="give it as source_fps (--data.source.source_fps)",
        )
    spool = cache / f"{_SPOOL}{uuid.uuid4().hex[:8]}.u8"
    try:
        picked, decoded, error = _spool(frames, spool, rate / fps, store_size, source, declared)
        truncated = error is not None or (declared > 0 and decoded < declared)
        declared_by = "images in the folder" if source.is_image_folder else "the container declares"
        where = (
            f"{source.path}: decoding stopped at frame {decoded}"
            + (f" of the {declared} {declared_by}" if declared > decoded else "")
            + (f" ({error})" if error else "")
        )
        if decoded == 0:
            raise VideoDecodeError(f"{where}; no frame could be read")
        if truncated and not allow_truncated:
            raise VideoDecodeError(
                f"{where}; the file is truncated or corrupt",
                hint=f"copy or re-encode it again; allow_truncated: true "
                f"(--data.source.allow_truncated true) keeps its {decoded} decoded frames",
            )
        if truncated:
            warnings.warn(f"{where}; keeping the {decoded} decoded frames", stacklevel=2)
        near, dist = _resampled_labels(labels, source, decoded, truncated, np.asarray(picked))
        _write(dest, spool, len(picked), store_size, fps, near, dist, source, rate, decoded)
    finally:
        spool.unlink(missing_ok=True)


def _spool(frames, spool, ratio, size, source, declared):
    """Decode, keep the resampled frames resized into `spool`; returns (picked, decoded, err)."""
    picked: list[int] = []  # source frame of each output frame
    decoded, error, next_j = 0, None, 0
    bar = tqdm(total=declared or None, desc=source.name, unit="frame", leave=False)
    with _spool_file(spool, source) as out, bar:
        try:
            for i, frame in enumerate(frames):
                decoded = i + 1
                bar.update()
                small = None
                while math.floor(next_j * ratio + 1e-6) == i:
                    if small is None:
                        small = cv2.resize(frame, (size, size), interpolation=cv2.INTER_AREA)
                    out.write(np.ascontiguousarray(small, dtype=np.uint8).tobytes())
                    picked.append(i)
                    next_j += 1
        except (VideoDecodeError, cv2.error) as e:
            error = str(e)
    return picked, decoded, error


@contextlib.contextmanager
def _spool_file(spool: Path, source: VideoSource):
    """``spool`` open for writing; a failed write (a full disk) names the video and the spool."""
    try:
        with open(spool, "wb") as out:
            yield out
    except OSError as e:
        raise RecordingWriteError(
            e.errno,
            f"{source.path}: writing its decoded frames to {spool} failed: {e.strerror or e}; "
            "nothing was written",
        ) from e


def _resampled_labels(labels, source, decoded, truncated, picked):
    if labels is None:
        return np.zeros(len(picked), dtype=np.uint8), None
    near, dist = labels
    count_ok = len(near) >= decoded if truncated else len(near) == decoded
    if not count_ok:
        raise VideoDecodeError(
            f"{source.labels}: {len(near)} labelled frames but {source.path} has {decoded} "
            "decoded frames",
            hint="labels are indexed by source frame: one row per frame of the video or image "
            "of the folder",
        )
    return near[picked], (dist[picked] if dist is not None else None)


def _write(dest, spool, count, size, fps, near, dist, source, rate, decoded) -> None:
    if count == 0:
        raise VideoDecodeError(f"{source.path}: no frame left after resampling to {fps:g} fps")
    frames = np.memmap(spool, dtype=np.uint8, mode="r", shape=(count, size, size, 3))
    extra = {
        "labelled": source.labels is not None,
        "source_path": str(source.path),
        "source_fps": rate,
        "source_frames": decoded,
    }
    with RecordingWriter(
        dest, num_frames=count, height=size, width=size, fps=fps, source="video", extra=extra
    ) as writer:
        for start in range(0, count, _CHUNK):
            for k, frame in enumerate(frames[start : start + _CHUNK], start=start):
                writer.write_frame("left", k, np.asarray(frame))
        writer.set_labels(near, dist)
    del frames


def ingest_videos(
    path: Path | str,
    *,
    fps: float = FPS,
    store_size: int = 112,
    source_fps: float | None = None,
    allow_truncated: bool = False,
    root: Path | str | None = None,
) -> list[Path]:
    """Ingest every source under `path` (see :func:`find_video_sources`); recording folders.

    Every source is checked (:func:`check_video_sources`) before the first is decoded.
    """
    sources = check_video_sources(path)
    return [
        ingest_video(
            s,
            fps=fps,
            store_size=store_size,
            source_fps=source_fps,
            allow_truncated=allow_truncated,
            root=root,
        )
        for s in tqdm(sources, desc="videos", unit="video", disable=len(sources) < 2)
    ]
