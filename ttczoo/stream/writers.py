"""Where a stream's forecasts go: a CSV flushed row by row, an overlay video, a window."""

from __future__ import annotations

import csv
import os
import re
from pathlib import Path

import cv2
import numpy as np

from ttczoo.stream.predictor import FrameForecast

__all__ = [
    "CSV_COLUMNS",
    "ForecastCSV",
    "LiveOverlayVideo",
    "OverlayVideo",
    "Window",
    "WindowUnavailable",
    "video_codec",
]

CSV_COLUMNS = ("frame", "time_s", "ttc_s", "ttc_lo", "ttc_hi", "p_event", "latency_ms")
# Codecs OpenCV's own builds can always write, by container.
_FOURCC = {".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".avi": "MJPG", ".mkv": "MJPG"}


def _cell(value: float | None, digits: int) -> str:
    return "" if value is None else f"{value:.{digits}f}"


class ForecastCSV:
    """One row per forecast, flushed as it is written, so a killed stream keeps every row."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w", newline="")  # noqa: SIM115 - closed by close()
        self._writer = csv.writer(self._file)
        self._writer.writerow(CSV_COLUMNS)
        self.rows = 0

    def write(self, frame: int, time_s: float, forecast: FrameForecast) -> None:
        self._writer.writerow(
            [
                frame,
                f"{time_s:.4f}",
                _cell(forecast.ttc_s, 3),
                _cell(forecast.ttc_lo, 3),
                _cell(forecast.ttc_hi, 3),
                _cell(forecast.p_event, 4),
                f"{forecast.latency_ms:.2f}",
            ]
        )
        self._file.flush()
        self.rows += 1

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()


def video_codec(path: Path) -> str:
    """The codec OpenCV writes ``path``'s container with; a clear error for other suffixes."""
    fourcc = _FOURCC.get(path.suffix.lower())
    if fourcc is None:
        raise ValueError(
            f"{path}: cannot write a {path.suffix or 'suffix-less'} video; "
            f"use one of {', '.join(sorted(_FOURCC))}"
        )
    return fourcc


class OverlayVideo:
    """The overlay frames as a video of the source's size and rate (playable once closed)."""

    def __init__(self, path: Path | str, *, fps: float, size: tuple[int, int]) -> None:
        self.path = Path(path)
        fourcc = video_codec(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*fourcc), fps, size)
        if not self._writer.isOpened():
            raise ValueError(f"{self.path}: OpenCV cannot write a {fourcc} video there")
        self.size, self.frames = size, 0

    def write(self, frame_bgr: np.ndarray) -> None:
        if (frame_bgr.shape[1], frame_bgr.shape[0]) != self.size:
            # A source whose frame size changes mid-way (some streams): keep the video's size.
            frame_bgr = cv2.resize(frame_bgr, self.size, interpolation=cv2.INTER_AREA)
        self._writer.write(frame_bgr)
        self.frames += 1

    def close(self) -> None:
        self._writer.release()


class LiveOverlayVideo:
    """An overlay video of a live source, written at the rate its frames arrived: the first
    frames are held until their timestamps tell the rate (a camera's declared fps is often not
    what it delivers, and frames come at the rate they are handled)."""

    def __init__(
        self, path: Path | str, *, size: tuple[int, int], fallback_fps: float, measure: int = 15
    ) -> None:
        self.path, self.size, self.fallback_fps = Path(path), size, fallback_fps
        video_codec(self.path)  # a bad suffix fails now, not after the first frames
        self.measure = measure
        self._held: list[tuple[float, np.ndarray]] = []
        self._video: OverlayVideo | None = None
        self.frames = 0

    @property
    def fps(self) -> float | None:
        """The rate the video is written at (None until it is known)."""
        return None if self._video is None else self._fps

    def _open(self) -> None:
        times = [t for t, _ in self._held]
        span = times[-1] - times[0] if len(times) > 1 else 0.0
        self._fps = (len(times) - 1) / span if span > 0 else self.fallback_fps
        self._video = OverlayVideo(self.path, fps=self._fps, size=self.size)
        for _, frame in self._held:
            self._video.write(frame)
        self._held = []

    def write(self, frame_bgr: np.ndarray, time_s: float) -> None:
        self.frames += 1
        if self._video is not None:
            self._video.write(frame_bgr)
            return
        self._held.append((time_s, frame_bgr))
        if len(self._held) >= self.measure:
            self._open()

    def close(self) -> None:
        if self._video is None and self._held:
            self._open()
        if self._video is not None:
            self._video.close()


class WindowUnavailable(RuntimeError):
    """No window can be shown here (no display, or OpenCV built without a GUI)."""


def window_problem() -> str | None:
    """Why no window can be shown here (None: one can, as far as can be told without opening
    one), so that ``--show`` fails before the model loads."""
    if os.name != "nt" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "--show needs a display (DISPLAY is not set)"
    if re.search(r"^\s*GUI:\s*NONE\s*$", cv2.getBuildInformation(), re.MULTILINE):
        return (
            "--show needs OpenCV with a GUI: this one is a headless build (pip install "
            "opencv-python instead of opencv-python-headless)"
        )
    return None


class Window:
    """A live window of the overlay; ``q`` or Esc asks the stream to stop."""

    def __init__(self, title: str) -> None:
        problem = window_problem()
        if problem is not None:
            raise WindowUnavailable(problem)
        self.title = title
        try:
            cv2.namedWindow(title, cv2.WINDOW_NORMAL)
        except cv2.error as e:
            raise WindowUnavailable(
                "--show needs OpenCV with a GUI: this one is a headless build (pip install "
                f"opencv-python instead of opencv-python-headless) ({str(e).strip()[:80]})"
            ) from None

    def show(self, frame_bgr: np.ndarray) -> bool:
        """Show a frame; False when the user asked to stop."""
        cv2.imshow(self.title, frame_bgr)
        return (cv2.waitKey(1) & 0xFF) not in (ord("q"), 27)

    def close(self) -> None:
        try:
            cv2.destroyWindow(self.title)
        except cv2.error:
            pass
