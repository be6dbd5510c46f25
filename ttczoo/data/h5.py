"""The paper's preprocessed windows (``.h5``) as a clip dataset, read lazily.

Layout of a file (DESIGN.md §6)::

    rgb      (N, F, 224, 224, 3) uint8   F frames per window, oldest first
    labels   (N,)                        time to near-collision, seconds
    Mean     scalar                      mean of the *training* labels
    Variance scalar                      their variance

    rgb[i, F-T:] (T, H, W, 3) ──channel order──► a window's frames (ClipDataset does the rest)

:func:`read_h5_info` checks a file and reads its labels and scalars; :class:`H5Frames` reads
windows' frames for :class:`ttczoo.data.dataset.ClipDataset`. A file is opened once per process
on first read (never at construction or when pickled to a loader worker) and each item reads one
window's slab; ``rgb`` is never loaded whole. The file holds no recording ids, so its windows
cannot be split by recording.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from ttczoo.data.errors import DataError
from ttczoo.data.windows import WindowIndex

__all__ = ["H5FormatError", "H5Frames", "H5Info", "read_h5_info"]

ChannelOrder = Literal["rgb", "bgr"]
REQUIRED = ("rgb", "labels")
_LAYOUT = "an .h5 window file holds rgb (N, F, H, W, 3) uint8, labels (N,) seconds, Mean, Variance"


class H5FormatError(DataError):
    """An ``.h5`` window file lacks a dataset or holds shapes that disagree."""

    def __init__(self, message: str, *, hint: str | None = _LAYOUT) -> None:
        super().__init__(message, hint=hint)


@dataclass(frozen=True)
class H5Info:
    """What an ``.h5`` window file holds, without its pixels.

    Attributes:
        path: the file.
        num_windows: N.
        frames_per_window: F.
        height, width: frame size.
        labels: (N,) float32 seconds.
        mean, variance: the file's ``Mean`` and ``Variance`` (None when absent).
    """

    path: Path
    num_windows: int
    frames_per_window: int
    height: int
    width: int
    labels: np.ndarray
    mean: float | None
    variance: float | None


def _scalar(file, key: str, path: Path) -> float | None:
    if key not in file:
        return None
    value = np.asarray(file[key][()])
    if value.size != 1:
        raise H5FormatError(f"{path}: {key} should be a scalar, found shape {value.shape}")
    return float(value.reshape(()))


def read_h5_info(path: Path | str) -> H5Info:
    """Check an ``.h5`` window file and read its labels and scalars (not its pixels).

    Raises:
        H5FormatError: a missing dataset (the keys found are listed), ``rgb`` that is not
            uint8 ``(N, F, H, W, 3)``, or ``labels`` that are not ``(N,)``.
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f".h5 window file {path} does not exist")
    try:
        file = h5py.File(path, "r")
    except OSError as e:
        raise H5FormatError(
            f"{path}: not a readable HDF5 file ({e})",
            hint="is it an .h5 file, and was it copied completely?",
        ) from None
    with file:
        missing = [k for k in REQUIRED if k not in file]
        if missing:
            raise H5FormatError(
                f"{path}: missing dataset(s) {missing}; found keys {sorted(file.keys())}"
            )
        rgb, labels = file["rgb"], file["labels"]
        if not isinstance(rgb, h5py.Dataset) or not isinstance(labels, h5py.Dataset):
            raise H5FormatError(f"{path}: rgb and labels must be datasets, not groups")
        if rgb.ndim != 5 or rgb.shape[-1] != 3:
            raise H5FormatError(
                f"{path}: rgb has shape {rgb.shape}, expected (N, F, H, W, 3): "
                "N windows of F colour frames"
            )
        if rgb.dtype != np.uint8:
            raise H5FormatError(f"{path}: rgb is {rgb.dtype}, expected uint8")
        if labels.ndim == 2 and labels.shape[1] == 1:  # (N, 1) column vector, as MATLAB writes
            values = labels[:, 0]
        elif labels.ndim == 1:
            values = labels[()]
        else:
            raise H5FormatError(f"{path}: labels have shape {labels.shape}, expected (N,)")
        if len(values) != rgb.shape[0]:
            raise H5FormatError(
                f"{path}: rgb holds {rgb.shape[0]} windows but labels has {len(values)} values"
            )
        n, f, h, w, _ = rgb.shape
        if n == 0 or f == 0:
            raise H5FormatError(f"{path}: rgb holds no windows (shape {rgb.shape})")
        return H5Info(
            path=path,
            num_windows=int(n),
            frames_per_window=int(f),
            height=int(h),
            width=int(w),
            labels=np.asarray(values, dtype=np.float32),
            mean=_scalar(file, "Mean", path),
            variance=_scalar(file, "Variance", path),
        )


class H5Frames:
    """Reads windows' frames from ``.h5`` files (a window's ``recording`` is its file's position,
    its ``end_frame`` its number in the file).

    Args:
        paths: The files, by position.
        channel_order: The files' channel order; ``"bgr"`` is swapped to RGB on read.
    """

    def __init__(self, paths: Sequence[Path | str], *, channel_order: ChannelOrder = "rgb") -> None:
        if channel_order not in ("rgb", "bgr"):
            raise ValueError(f"channel_order must be 'rgb' or 'bgr', got {channel_order!r}")
        self.paths = [Path(p) for p in paths]
        self.channel_order = channel_order
        self._files: dict[int, object] = {}
        self._pid: int | None = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_files"], state["_pid"] = {}, None  # each process opens the files itself
        return state

    def close(self) -> None:
        """Close this process's handles (reopened on the next read)."""
        for f in self._files.values():
            f.close()
        self._files, self._pid = {}, None

    def cameras(self, recording: int) -> tuple[str, ...]:
        return ("left",)

    def _rgb(self, file: int):
        if self._pid != os.getpid():
            # A handle inherited through fork is not safe to use: open fresh ones.
            self._files, self._pid = {}, os.getpid()
        if file not in self._files:
            import h5py

            self._files[file] = h5py.File(self.paths[file], "r")
        return self._files[file]["rgb"]

    def read(self, windows: WindowIndex, i: int, camera: str) -> np.ndarray:
        rgb = self._rgb(int(windows.recording[i]))
        # The newest T of the F stored frames: they end where the target is measured from.
        frames = np.asarray(rgb[int(windows.end_frame[i]), rgb.shape[1] - windows.num_frames :])
        return frames[..., ::-1] if self.channel_order == "bgr" else frames
