"""Frames and their timestamps from a video file, an image folder, a camera or a stream URL.

    SOURCE                       opened as                     timestamps
    walk.mp4 (any OpenCV video)  a file: progress bar, length  the container's (POS_MSEC), or
                                                               frame / source_fps when given
    seq/ (a folder of images)    a file-like sequence          frame / source_fps (default 10)
    0, 1, ... (camera index)     live                          the clock at each frame
    rtsp://... http://...        live (unless it has a length) the clock at each frame

:class:`Resampler` turns those timestamps into the model's rate: each tick ``j / fps`` takes the
frame on show at that instant, as ingestion picks frames, so a 30 fps video keeps every third
frame and a source slower than the model repeats frames rather than squeezing time.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ttczoo.data.video import IMAGE_SUFFIXES, image_files

__all__ = [
    "FrameSource",
    "Resampler",
    "SourceBroken",
    "SourceError",
    "SourceFrame",
    "open_source",
]

DEFAULT_IMAGE_FPS = 10.0
# A frame whose interval ends this close after a tick leaves the tick to the next frame (float
# error on 1/30 s steps; ingestion's floor(j * ratio + 1e-6) allows the same).
_TICK_SLACK_S = 1e-6


class SourceError(ValueError):
    """A source that cannot be opened or read (the message names it)."""


class SourceBroken(SourceError):
    """A source that stopped mid-way; ``frame`` is the first frame that could not be read."""

    def __init__(self, message: str, frame: int) -> None:
        super().__init__(message)
        self.frame = frame


@dataclass(frozen=True)
class SourceFrame:
    """One decoded frame: its index in the source, its time and its RGB pixels ``(H, W, 3)``."""

    index: int
    time_s: float
    rgb: np.ndarray


class FrameSource:
    """An opened source: iterate it for :class:`SourceFrame`, close it when done.

    Attributes:
        name: What the source was called (for messages and the overlay).
        fps: Its nominal frame rate (0 when it declares none).
        frame_count: Frames it declares (None for live sources or when unknown).
        live: True for cameras and live streams (a live fps figure instead of a progress bar).
        size: ``(width, height)`` of its frames.
    """

    def __init__(
        self,
        name: str,
        *,
        fps: float,
        frame_count: int | None,
        live: bool,
        size: tuple[int, int],
        frames: Iterator[SourceFrame],
        close=None,
    ) -> None:
        self.name, self.fps, self.frame_count = name, fps, frame_count
        self.live, self.size = live, size
        self._frames, self._close = frames, close

    def __iter__(self) -> Iterator[SourceFrame]:
        return self._frames

    def close(self) -> None:
        if self._close is not None:
            self._close()
            self._close = None

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_source(
    source: str | Path, *, source_fps: float | None = None, timeout_s: float = 10.0
) -> FrameSource:
    """Open a video file, image folder, camera index or stream URL.

    Args:
        source: ``walk.mp4``, ``frames/``, ``0`` or ``rtsp://...``.
        source_fps: The source's frame rate when its timestamps are missing or wrong (image
            folders: default 10 fps; a video's own timestamps otherwise win).
        timeout_s: How long a camera or stream may take to open and to give a frame.

    Raises:
        SourceError: It cannot be opened, or gives no frame (the message names it and why).
    """
    text = str(source)
    if text.isdigit():
        return _open_capture(text, int(text), live=True, timeout_s=timeout_s, source_fps=source_fps)
    if "://" in text:
        return _open_capture(text, text, live=None, timeout_s=timeout_s, source_fps=source_fps)
    path = Path(text)
    if not path.exists():
        raise SourceError(
            f"{text}: no such file or folder (a video, an image folder, a camera "
            "index such as 0, or a stream URL)"
        )
    if path.is_dir():
        return _open_folder(path, source_fps or DEFAULT_IMAGE_FPS)
    return _open_capture(text, text, live=False, timeout_s=timeout_s, source_fps=source_fps)


def _open_folder(path: Path, fps: float) -> FrameSource:
    files = image_files(path)
    if not files:
        raise SourceError(
            f"{path}: no images in the folder (looked for {', '.join(IMAGE_SUFFIXES)})"
        )
    first = cv2.imread(str(files[0]), cv2.IMREAD_COLOR)
    if first is None:
        raise SourceError(f"{files[0]}: cannot be decoded as an image (frame 0 of {path})")

    def frames() -> Iterator[SourceFrame]:
        for i, file in enumerate(files):
            image = first if i == 0 else cv2.imread(str(file), cv2.IMREAD_COLOR)
            if image is None:
                raise SourceBroken(f"{file}: cannot be decoded (frame {i} of {path})", i)
            yield SourceFrame(i, i / fps, cv2.cvtColor(image, cv2.COLOR_BGR2RGB))

    height, width = first.shape[:2]
    return FrameSource(
        path.name,
        fps=fps,
        frame_count=len(files),
        live=False,
        size=(width, height),
        frames=frames(),
    )


def _open_capture(
    name: str, target: int | str, *, live: bool | None, timeout_s: float, source_fps: float | None
) -> FrameSource:
    if isinstance(target, int):
        # OpenCV's backends each warn about a missing camera; the one error below says it.
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    timeout_ms = int(timeout_s * 1000)
    params = [
        cv2.CAP_PROP_OPEN_TIMEOUT_MSEC,
        timeout_ms,
        cv2.CAP_PROP_READ_TIMEOUT_MSEC,
        timeout_ms,
    ]
    capture = cv2.VideoCapture(target, cv2.CAP_ANY, params)
    if not capture.isOpened():
        capture.release()
        if isinstance(target, int):
            raise SourceError(f"camera {target}: no camera at that index (or it is in use)")
        if live is None:
            raise SourceError(
                f"{name}: the stream could not be opened (refused, no answer within "
                f"{timeout_s:g} s, or not a stream OpenCV reads)"
            )
        raise SourceError(
            f"{name}: OpenCV cannot open it (not a video, an unsupported codec, or truncated)"
        )
    started = time.monotonic()
    ok, first = capture.read()
    if not ok or first is None:
        capture.release()
        what = "camera gave" if isinstance(target, int) else "source gave"
        raise SourceError(
            f"{name}: the {what} no frame"
            + (
                f" within {timeout_s:g} s"
                if live is not False
                else " (not a video, or an empty or truncated file)"
            )
        )
    fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
    fps = fps if math.isfinite(fps) and 0 < fps < 1000 else 0.0
    declared = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    if live is None:  # a URL: a file served over http declares its length, a live feed doesn't
        live = declared <= 0
    rate = source_fps or fps
    clock = _Clock(live=live, rate=rate, rate_given=bool(source_fps))

    def frames() -> Iterator[SourceFrame]:
        ok, frame, i = True, first, 0
        try:
            while True:
                yield SourceFrame(
                    i, clock.time_s(capture, i, started), cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
                )
                ok, frame = capture.read()
                i += 1
                if not ok or frame is None:
                    if not live and declared > 0 and i < declared:
                        raise SourceBroken(
                            f"{name}: decoding stopped at frame {i} of the {declared} the "
                            "container declares (truncated or corrupt)",
                            i,
                        )
                    if live:
                        raise SourceBroken(
                            f"{name}: the stream stopped giving frames at frame {i}", i
                        )
                    return
        finally:
            capture.release()

    height, width = first.shape[:2]
    return FrameSource(
        name,
        fps=rate,
        frame_count=declared if (declared > 0 and not live) else None,
        live=live,
        size=(width, height),
        frames=frames(),
        close=capture.release,
    )


class _Clock:
    """Timestamps of a capture's frames: the container's (``index / source_fps`` when the user
    gave the rate, as ingestion counts), the wall clock for live sources."""

    def __init__(self, *, live: bool, rate: float, rate_given: bool) -> None:
        self.live, self.rate = live, rate
        self.last = -math.inf
        self.use_container = not live and not rate_given

    def time_s(self, capture: cv2.VideoCapture, index: int, started: float) -> float:
        if self.use_container:
            t = float(capture.get(cv2.CAP_PROP_POS_MSEC) or 0.0) / 1e3
            if math.isfinite(t) and (t > self.last or index == 0):
                self.last = t
                return t
            # A stuck or missing timestamp: step this frame on by the rate, and keep reading
            # the container's for the next ones.
            step = 1.0 / self.rate if self.rate > 0 else 1e-3
            self.last += step
            return self.last
        if self.live or self.rate <= 0:
            t = time.monotonic() - started
        else:
            t = index / self.rate
        t = max(t, self.last + 1e-6)
        self.last = t
        return t


class Resampler:
    """Which source frames the model sees, by timestamp, as ingestion picks them: frame ``i``
    stands for the model's ticks ``j / fps`` in ``[t_i, t_i + dt)``, ``dt`` the source's frame
    interval (its rate when known, else the median of the last gaps between frames).

    For a constant-rate source this is ingestion's ``i(j) = floor(j * source_fps / fps)``
    without waiting for the next frame. ``ticks(time_s)`` says how many model frames a source
    frame stands for: 0 (dropped), 1, or more when the source is slower than the model (the
    frame is repeated so that time keeps its pace); ticks a late frame skipped past are given
    to the next frame.
    """

    def __init__(self, fps: float, source_fps: float | None = None) -> None:
        if fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.fps = fps
        self.source_fps = source_fps if source_fps and source_fps > 0 else None
        self._next: int | None = None  # the next tick, counted from the first frame's time
        self._origin = 0.0
        self._last: float | None = None
        self._gaps: deque[float] = deque(maxlen=15)

    def _interval(self, time_s: float) -> float:
        if self.source_fps is not None:
            return 1.0 / self.source_fps
        if self._last is not None and time_s > self._last:
            self._gaps.append(time_s - self._last)
        if not self._gaps:
            return 1.0 / self.fps  # the first frame of a source of unknown rate: one tick
        # The median of the recent gaps: a dropped frame's long gap does not stretch the next.
        return float(np.median(self._gaps))

    def ticks(self, time_s: float) -> int:
        if self._next is None:
            self._origin, self._next = time_s, 0
        end = time_s - self._origin + self._interval(time_s)
        self._last = time_s
        count = 0
        while self._next / self.fps < end - _TICK_SLACK_S:
            self._next += 1
            count += 1
        return count
