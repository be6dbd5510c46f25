"""Writers of tiny data files for the data tests: ``.h5`` window files, videos, image folders.

(Tiny ttczoo recordings come from ``tests/conftest.py``: ``write_tiny_recording``.)
"""

from __future__ import annotations

import csv

import cv2
import h5py
import numpy as np

from tests.conftest import QUIET_TRAINER_ARGS, TINY_MODEL_ARGS
from ttczoo.data.recordings import Recording

BITS = 8
WIDTH, HEIGHT = 64, 32

#: The smallest model the training CLI takes: ResNet-8 at 16 px, a tiny head, on the CPU.
TINY_MODEL = [
    "--seed_everything",
    "0",
    *TINY_MODEL_ARGS,
    "--data.batch_size",
    "4",
    *QUIET_TRAINER_ARGS,
    "--trainer.logger",
    "false",
]


def write_h5(
    path,
    num_windows: int = 12,
    frames: int = 6,
    size: int = 16,
    *,
    mean: float | None = 2.5,
    variance: float | None = 1.44,
    labels=None,
    rgb=None,
    skip: tuple[str, ...] = (),
):
    """Window i, frame k is filled with (i, k, 250); column 0 of every frame is 255 (for flips).

    Labels default to 0.1 … 6.0 s evenly; ``Variance`` is stored MATLAB-style as a 1x1 array.
    """
    if rgb is None:
        rgb = np.zeros((num_windows, frames, size, size, 3), dtype=np.uint8)
        rgb[..., 0] = np.arange(num_windows)[:, None, None, None]
        rgb[..., 1] = np.arange(frames)[None, :, None, None]
        rgb[..., 2] = 250
        rgb[:, :, :, 0, :] = 255
    if labels is None:
        labels = np.round(np.linspace(0.1, 6.0, num_windows), 1)
    with h5py.File(path, "w") as f:
        if "rgb" not in skip:
            chunks = (1, *rgb.shape[1:]) if rgb.ndim == 5 and len(rgb) else None
            f.create_dataset("rgb", data=rgb, chunks=chunks)
        if "labels" not in skip:
            f.create_dataset("labels", data=np.asarray(labels, dtype=np.float64))
        if mean is not None:
            f.create_dataset("Mean", data=np.float64(mean))
        if variance is not None:
            f.create_dataset("Variance", data=np.array([[variance]]))
    return path


def stamp(index: int) -> np.ndarray:
    """A BGR frame showing `index` in binary: 8 vertical stripes, white for a 1 bit."""
    frame = np.full((HEIGHT, WIDTH, 3), 0, dtype=np.uint8)
    stripe = WIDTH // BITS
    for bit in range(BITS):
        if (index >> bit) & 1:
            frame[:, bit * stripe : (bit + 1) * stripe] = 255
    return frame


def read_stamp(frame: np.ndarray) -> int:
    """Inverse of `stamp` on a stored (square, resized) RGB frame."""
    stripe = frame.shape[1] / BITS
    row = frame[frame.shape[0] // 2, :, 1].astype(float)
    bits = [row[int((b + 0.5) * stripe)] > 127 for b in range(BITS)]
    return sum(1 << b for b, on in enumerate(bits) if on)


def stamps(path) -> list[int]:
    """The stamped source frame numbers of a recording's frames."""
    recording = Recording(path)
    return [read_stamp(f) for f in recording.frames("left", range(recording.num_frames))]


def write_video(path, num_frames: int, fps: float = 30.0, fourcc: str | None = None):
    fourcc = fourcc or ("mp4v" if path.suffix == ".mp4" else "MJPG")
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (WIDTH, HEIGHT))
    assert writer.isOpened(), f"OpenCV cannot write {path.suffix} with {fourcc}"
    for i in range(num_frames):
        writer.write(stamp(i))
    writer.release()
    return path


def write_labels(path, labels) -> None:
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["frame", "near_collision"])
        out.writerows([i, int(v)] for i, v in enumerate(labels))


def write_images(folder, num_frames: int, suffix: str = ".png"):
    folder.mkdir(parents=True)
    for i in range(num_frames):
        cv2.imwrite(str(folder / f"{i + 1}{suffix}"), stamp(i))  # 1, 2, …, 10: natural order
    return folder
