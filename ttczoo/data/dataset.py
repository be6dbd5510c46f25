"""ClipDataset: the frames of indexed windows as uint8 clips, one item builder for every source.

    window i ──reader──► (T, H, W, 3) uint8 RGB ──[resize]──► (T, 3, H', W') ──[transform]──► item

A reader knows where frames live (:class:`RecordingFrames` for ttczoo recordings,
:class:`ttczoo.data.h5.H5Frames` for the paper's window files); everything else — cameras,
resizing, augmentation, the item's fields — is here, once.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from ttczoo.data.recordings import Recording
from ttczoo.data.windows import WindowIndex

__all__ = ["CAMERAS", "ClipDataset", "FrameReader", "RecordingFrames", "resize_frames"]

CAMERAS = ("left", "right")


class FrameReader(Protocol):
    """Reads the frames of one window of a source."""

    def cameras(self, recording: int) -> tuple[str, ...]:
        """Cameras recording ``recording`` has (``("left",)`` or ``("left", "right")``)."""

    def read(self, windows: WindowIndex, i: int, camera: str) -> np.ndarray:
        """The frames of window ``i`` of ``windows``, oldest first, ``(T, H, W, 3)`` uint8 RGB."""


class RecordingFrames:
    """Frames of ttczoo recordings, memory-mapped (each worker process maps its own)."""

    def __init__(self, recordings: Sequence[Recording]) -> None:
        self.recordings = list(recordings)

    def cameras(self, recording: int) -> tuple[str, ...]:
        return self.recordings[recording].cameras

    def read(self, windows: WindowIndex, i: int, camera: str) -> np.ndarray:
        recording = self.recordings[int(windows.recording[i])]
        return recording.frames(camera, windows.frame_numbers(i))


def resize_frames(frames: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``(T, H, W, 3)`` uint8 -> ``(T, *size, 3)`` with area averaging (no-op at that size)."""
    if frames.shape[1:3] == tuple(size):
        return frames
    h, w = size
    return np.stack([cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA) for f in frames])


class ClipDataset(Dataset):
    """One sample per (window, camera).

    Args:
        reader: Reads a window's frames (see :class:`FrameReader`).
        windows: The window index (recording numbers are the reader's).
        cameras: Which cameras give samples; a camera a recording lacks is skipped for it.
            ``("left", "right")`` is the stereo-pair augmentation: the right camera's frames are
            extra samples of the same windows, with the same targets.
        image_size: Resize frames to this ``(H, W)`` (or side) in the loader; None keeps the
            stored size (the model resizes to its own input size).
        transform: Applied to each ``(T, 3, H, W)`` uint8 clip.

    Each item is a dict: ``clip`` (T, 3, H, W) uint8, ``ttc_s`` float32 (NaN without target),
    ``observed_s`` float32 (seconds of labels the window's horizon covers), ``recording`` and
    ``end_frame`` int64, ``camera`` int64 (position in CAMERAS).
    """

    def __init__(
        self,
        reader: FrameReader,
        windows: WindowIndex,
        *,
        cameras: Sequence[str] = ("left",),
        image_size: int | tuple[int, int] | None = None,
        transform: Callable[[torch.Tensor], torch.Tensor] | None = None,
    ) -> None:
        unknown = set(cameras) - set(CAMERAS)
        if unknown:
            raise ValueError(f"unknown camera(s) {sorted(unknown)}; choose from {CAMERAS}")
        self.reader = reader
        self.windows = windows
        self.image_size = (image_size, image_size) if isinstance(image_size, int) else image_size
        self.transform = transform
        recordings = np.unique(windows.recording)
        window_ids, camera_ids = [], []
        for camera in cameras:
            with_camera = [r for r in recordings if camera in reader.cameras(int(r))]
            ids = np.flatnonzero(np.isin(windows.recording, with_camera))
            window_ids.append(ids)
            camera_ids.append(np.full(len(ids), CAMERAS.index(camera), dtype=np.int64))
        self._window = np.concatenate(window_ids).astype(np.int64)
        self._camera = np.concatenate(camera_ids)

    def __len__(self) -> int:
        return len(self._window)

    @property
    def targets(self) -> np.ndarray:
        """TTC of every sample, seconds (NaN without target)."""
        return self.windows.ttc_s[self._window]

    def read_clip(self, index: int) -> np.ndarray:
        """Frames of sample `index` as (T, H, W, 3) uint8, resized when asked."""
        frames = self.reader.read(self.windows, self._window[index], CAMERAS[self._camera[index]])
        if self.image_size is not None:
            frames = resize_frames(frames, self.image_size)
        return np.ascontiguousarray(frames)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        clip = torch.from_numpy(self.read_clip(index)).permute(0, 3, 1, 2)
        if self.transform is not None:
            clip = self.transform(clip)
        w = self._window[index]
        return {
            "clip": clip.contiguous(),
            "ttc_s": torch.tensor(self.windows.ttc_s[w], dtype=torch.float32),
            "observed_s": torch.tensor(self.windows.observed_s[w], dtype=torch.float32),
            "recording": torch.tensor(self.windows.recording[w], dtype=torch.int64),
            "end_frame": torch.tensor(self.windows.end_frame[w], dtype=torch.int64),
            "camera": torch.tensor(self._camera[index], dtype=torch.int64),
        }
