"""Raw recordings of the near-collision dataset (Manglik et al., IROS 2019) as MATLAB files.

A raw recording is one ``.mat`` file holding cell arrays with one entry per frame (10 Hz)::

    left_imgs   {F}  H×W×3 uint8 RGB      (required)
    right_imgs  {F}  H×W×3 uint8 RGB      (optional, the stereo partner)
    clouds      {F}  M×C double, C >= 3   (required; x y z in the LIDAR frame, M may be 0)

MATLAB v7.3 files are HDF5: a cell array is a dataset of object references into ``#refs#``,
arrays are stored column-major (an H×W×3 image is an HDF5 dataset of shape (3, W, H)).
:class:`RawRecording` reads them through h5py one frame at a time. MATLAB v5 files are read with
``scipy.io.loadmat``, which cannot read part of a cell array: the reader loads one variable (say
all of ``left_imgs``) when a frame of it is asked for and drops it when another variable is asked
for, so at most one variable is in memory at a time (v5 variables are limited to 2 GB by the
format). Read variable by variable (all left frames, then all clouds) to load each once.
"""

from __future__ import annotations

import os
import struct
import time
import uuid
from collections.abc import Sequence
from pathlib import Path

import h5py
import numpy as np
import scipy.io

from ttczoo.data.errors import DataError

__all__ = ["CELL_KEYS", "RawDataError", "RawRecording", "write_raw_mat"]

#: The cell arrays of a raw recording; left images and clouds are required.
CELL_KEYS = ("left_imgs", "right_imgs", "clouds")
_REQUIRED = ("left_imgs", "clouds")
_H5_SKIP = ("#refs#", "#subsystem#")


class RawDataError(DataError):
    """A raw recording is missing a key, has inconsistent cells or a malformed entry."""


class RawRecording:
    """One raw ``.mat`` recording, opened lazily (a context manager).

    Args:
        path: A MATLAB v5 or v7.3 file with ``left_imgs``, ``clouds`` and optionally
            ``right_imgs``.

    Raises:
        RawDataError: a required key is missing (the message lists the keys found), a cell
            array is not one-dimensional, or the cell arrays have different lengths.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"raw recording not found: {self.path}")
        self._h5: h5py.File | None = None
        self._v5_name: str | None = None
        self._v5_cells: np.ndarray | None = None
        self.version = "7.3" if h5py.is_hdf5(self.path) else "5"
        try:
            self._open()
        except BaseException:
            self.close()
            raise

    def _open(self) -> None:
        if self.version == "7.3":
            self._h5 = h5py.File(self.path, "r")
            shapes = {k: _h5_shape(self._h5[k]) for k in self._h5 if k not in _H5_SKIP}
            classes = {k: _h5_class(self._h5[k]) for k in shapes}
        else:
            try:
                info = scipy.io.whosmat(str(self.path))
            except Exception as e:  # scipy raises several types for a non-MAT file
                raise RawDataError(f"{self.path}: not a readable MATLAB file ({e})") from None
            shapes = {name: tuple(shape) for name, shape, _ in info}
            classes = {name: cls for name, _, cls in info}
        self._check_keys(shapes, classes)
        lengths = {k: _cell_length(shapes[k], self.path, k) for k in CELL_KEYS if k in shapes}
        if len(set(lengths.values())) > 1:
            found = ", ".join(f"{k} has {n}" for k, n in lengths.items())
            raise RawDataError(f"{self.path}: cell arrays differ in length ({found})")
        self.num_frames: int = lengths["left_imgs"]
        self.has_right: bool = "right_imgs" in lengths
        self._refs: dict[str, np.ndarray] = {}
        if self._h5 is not None:  # the references themselves are small: 8 bytes a frame
            self._refs = {k: self._h5[k][()].reshape(-1) for k in lengths}

    def _check_keys(self, shapes: dict, classes: dict) -> None:
        missing = [k for k in _REQUIRED if k not in shapes]
        if missing:
            raise RawDataError(
                f"{self.path}: no {', '.join(missing)} in the file; expected cell arrays "
                f"{', '.join(CELL_KEYS)} (right_imgs optional); found keys: "
                f"{', '.join(sorted(shapes)) or '(none)'}"
            )
        for key in CELL_KEYS:
            if key in classes and classes[key] != "cell":
                raise RawDataError(
                    f"{self.path}: {key} is a MATLAB {classes[key]}, expected a cell array "
                    "with one entry per frame"
                )

    def __enter__(self) -> RawRecording:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the file and drop any loaded variable."""
        if self._h5 is not None:
            self._h5.close()
            self._h5 = None
        self._v5_name, self._v5_cells = None, None

    def __len__(self) -> int:
        return self.num_frames

    def __repr__(self) -> str:
        return (
            f"RawRecording({str(self.path)!r}, v{self.version}, frames={self.num_frames}, "
            f"right={self.has_right})"
        )

    def _entry(self, key: str, i: int) -> np.ndarray:
        if not -self.num_frames <= i < self.num_frames:
            raise IndexError(f"{self.path}: frame {i} outside 0..{self.num_frames - 1}")
        i = int(i) % self.num_frames
        if self.version == "7.3":
            if self._h5 is None:
                raise RawDataError(f"{self.path}: recording is closed")
            return self._deref(self._refs[key][i])
        if self._v5_name != key:
            self._v5_cells = None  # drop the previous variable before loading the next
            data = scipy.io.loadmat(str(self.path), variable_names=[key], squeeze_me=False)
            self._v5_cells, self._v5_name = data[key].reshape(-1), key
        return np.asarray(self._v5_cells[i])

    def _deref(self, ref) -> np.ndarray:
        ds = self._h5[ref]
        data = ds[()]
        if ds.attrs.get("MATLAB_empty", 0):  # MATLAB stores an empty array as its dims
            dims = [int(d) for d in np.asarray(data).reshape(-1)]
            return np.zeros(dims if len(dims) >= 2 else (0, 0), dtype=np.float64)
        return np.asarray(data).T  # column-major on disk

    def _image(self, key: str, i: int) -> np.ndarray:
        img = self._entry(key, i)
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise RawDataError(
                f"{self.path}: {key} frame {i} is {img.dtype}{img.shape}, expected H×W×3 uint8"
            )
        return np.ascontiguousarray(img)

    def left(self, i: int) -> np.ndarray:
        """Left image of frame ``i``: (H, W, 3) uint8 RGB."""
        return self._image("left_imgs", i)

    def right(self, i: int) -> np.ndarray | None:
        """Right image of frame ``i`` (None when the file has no ``right_imgs``)."""
        return self._image("right_imgs", i) if self.has_right else None

    def cloud(self, i: int) -> np.ndarray:
        """LIDAR points of frame ``i``: (M, C) float64, C >= 3, x y z first; M may be 0."""
        pts = self._entry("clouds", i)
        if pts.size == 0:
            return np.zeros((0, max(3, pts.shape[1] if pts.ndim == 2 else 3)), dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] < 3:
            raise RawDataError(
                f"{self.path}: clouds frame {i} has shape {pts.shape}, expected M×3 or more "
                "columns (x y z in the LIDAR frame)"
            )
        return pts.astype(np.float64, copy=False)


def _h5_shape(obj) -> tuple:
    """MATLAB's dims of a v7.3 variable: () for a struct (an HDF5 group); an empty array is
    stored as its dims (``MATLAB_empty``), e.g. ``{}`` as [0, 0]."""
    if not isinstance(obj, h5py.Dataset):
        return ()
    if obj.attrs.get("MATLAB_empty", 0):
        return tuple(int(d) for d in np.asarray(obj[()]).reshape(-1))
    return obj.shape


def _h5_class(obj) -> str:
    cls = obj.attrs.get("MATLAB_class", b"") if isinstance(obj, h5py.Dataset) else b"struct"
    return cls.decode() if isinstance(cls, bytes) else str(cls)


def _cell_length(shape: tuple, path: Path, key: str) -> int:
    if len(shape) != 2 or min(shape) > 1:
        raise RawDataError(f"{path}: {key} has shape {shape}, expected a 1×F or F×1 cell array")
    return int(np.prod(shape))


def write_raw_mat(
    path: str | Path,
    left_imgs: Sequence[np.ndarray],
    right_imgs: Sequence[np.ndarray] | None,
    clouds: Sequence[np.ndarray],
    *,
    version: str = "7.3",
    compress: bool = False,
) -> None:
    """Write a raw recording as MATLAB would (v5 via scipy, v7.3 via h5py), atomically.

    Cells are written as 1×F cell arrays. In v7.3 each entry is a dataset in ``#refs#`` with its
    ``MATLAB_class``, stored transposed (column-major); empty clouds follow MATLAB's convention
    (the dims as uint64 data and ``MATLAB_empty = 1``); the file starts with MATLAB's 512-byte
    header so ``scipy.io.loadmat`` recognises it as v7.3.

    Args:
        path: Output ``.mat`` file.
        left_imgs: F images (H, W, 3) uint8 RGB.
        right_imgs: F images or None.
        clouds: F arrays (M, C >= 3) of LIDAR points.
        version: ``"7.3"`` or ``"5"``.
        compress: Deflate-compress the entries (slower to write, smaller).
    """
    version = str(version)
    if version not in ("5", "7.3"):
        raise ValueError(f"version must be '5' or '7.3', got {version!r}")
    cells = {"left_imgs": list(left_imgs), "clouds": list(clouds)}
    if right_imgs is not None:
        cells["right_imgs"] = list(right_imgs)
    lengths = {k: len(v) for k, v in cells.items()}
    if len(set(lengths.values())) != 1:
        raise ValueError(f"{path}: cell arrays differ in length: {lengths}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        if version == "5":
            scipy.io.savemat(
                tmp, {k: _object_row(v) for k, v in cells.items()}, do_compression=compress
            )
        else:
            _write_v73(tmp, cells, compress)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _object_row(arrays: list[np.ndarray]) -> np.ndarray:
    cell = np.empty((1, len(arrays)), dtype=object)
    for i, a in enumerate(arrays):
        cell[0, i] = np.asarray(a)
    return cell


_CLASSES = {
    np.dtype(np.uint8): "uint8",
    np.dtype(np.float64): "double",
    np.dtype(np.float32): "single",
}
_LETTERS = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"


def _ref_name(n: int) -> str:
    name = ""
    while True:
        n, r = divmod(n, len(_LETTERS))
        name = _LETTERS[r] + name
        if n == 0:
            return name


def _write_v73(path: Path, cells: dict[str, list[np.ndarray]], compress: bool) -> None:
    with h5py.File(path, "w", userblock_size=512) as f:
        refs = f.create_group("#refs#")
        counter = 0
        for key, arrays in cells.items():
            table = np.empty((len(arrays), 1), dtype=h5py.ref_dtype)  # MATLAB 1×F → (F, 1)
            for i, a in enumerate(arrays):
                a = np.asarray(a)
                if a.dtype not in _CLASSES:
                    a = a.astype(np.float64)
                name = _ref_name(counter)
                counter += 1
                if a.size == 0:
                    ds = refs.create_dataset(name, data=np.asarray(a.shape, dtype=np.uint64))
                    ds.attrs["MATLAB_empty"] = np.uint8(1)
                else:
                    opts = {"compression": "gzip", "compression_opts": 3} if compress else {}
                    ds = refs.create_dataset(name, data=a.T, **opts)
                ds.attrs["MATLAB_class"] = np.bytes_(_CLASSES[a.dtype])
                table[i, 0] = ds.ref
            ds = f.create_dataset(key, data=table)
            ds.attrs["MATLAB_class"] = np.bytes_("cell")
    text = (
        "MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: "
        f"{time.strftime('%a %b %d %H:%M:%S %Y')} HDF5 schema 1.00 ."
    ).encode("ascii")
    header = text.ljust(116, b" ") + b"\x00" * 8 + struct.pack("<H", 0x0200) + b"IM"
    with open(path, "r+b") as fh:
        fh.write(header.ljust(512, b"\x00"))
