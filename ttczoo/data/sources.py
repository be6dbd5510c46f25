"""How ClipDataModule splits its sources: recordings by name, ``.h5`` files by split.

Recordings go to train/val/test by :func:`split_recordings`. The ``.h5`` source has one window
file per split:

    h5_files = {"train": …/6ImageTrain.h5, "val": …, "test": …/6ImageTest.h5}   (any subset)

Without a ``val`` file, ``val_fraction`` of the training file's windows are held out for
validation, chosen at random from ``seed``. That split is **by window**: the file holds no
recording ids, so neighbouring windows of one recording can land on both sides and the
validation error is optimistic. ``test`` never comes from the training file.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ttczoo.data.h5 import ChannelOrder, H5ClipDataset, H5FormatError, H5Windows, read_h5_windows
from ttczoo.data.windows import WindowIndex

__all__ = ["H5Splits", "split_recordings"]

SPLITS = ("train", "val", "test")


def split_recordings(
    names: list[str], *, val_fraction: float, test_fraction: float, seed: int
) -> dict[str, list[str]]:
    """Assign recordings to train/val/test, deterministically from `seed` and the names."""
    if not 0 <= val_fraction < 1 or not 0 <= test_fraction < 1 or val_fraction + test_fraction >= 1:
        raise ValueError(
            f"val_fraction + test_fraction must be in [0, 1), got {val_fraction} + {test_fraction}"
        )
    names = sorted(names)
    order = np.random.default_rng(seed).permutation(len(names))
    n_test = int(round(test_fraction * len(names)))
    n_val = int(round(val_fraction * len(names)))
    # a requested split gets at least one recording when there are enough to go round
    if test_fraction > 0 and n_test == 0 and len(names) >= 3:
        n_test = 1
    if val_fraction > 0 and n_val == 0 and len(names) >= 3:
        n_val = 1
    shuffled = [names[i] for i in order]
    return {
        "test": sorted(shuffled[:n_test]),
        "val": sorted(shuffled[n_test : n_test + n_val]),
        "train": sorted(shuffled[n_test + n_val :]),
    }


class H5Splits:
    """Split → window file, with the window subsets and target statistics of each split.

    Args:
        files: split name (train, val, test) → ``.h5`` file.
        val_fraction: share of the training windows held out when there is no val file.
        seed: seed of that hold-out.
        channel_order: the files' channel order.
        mean_from_file: target mean (and std) from the training file's ``Mean`` (and
            ``Variance``), or the only file's, instead of from the training labels.

    Files are checked and their labels read on first use; pixels only by the datasets.
    """

    def __init__(
        self,
        files: dict[str, str],
        *,
        val_fraction: float,
        seed: int,
        channel_order: ChannelOrder = "rgb",
        mean_from_file: bool = False,
    ) -> None:
        unknown = sorted(set(files) - set(SPLITS))
        if unknown or not files:
            raise ValueError(
                f"h5_files maps split names {list(SPLITS)} to files; got {sorted(files)}"
            )
        if channel_order not in ("rgb", "bgr"):
            raise ValueError(f"h5_channel_order must be 'rgb' or 'bgr', got {channel_order!r}")
        if not 0 <= val_fraction < 1:
            raise ValueError(
                f"val_fraction (the training windows held out without a val file) must be in "
                f"[0, 1), got {val_fraction}"
            )
        self.files = {s: Path(files[s]) for s in SPLITS if s in files}
        self.val_fraction, self.seed = val_fraction, seed
        self.channel_order, self.mean_from_file = channel_order, mean_from_file
        self._info: dict[Path, H5Windows] = {}
        self._indices: dict[str, np.ndarray] = {}

    def info(self, split: str) -> H5Windows:
        path = self.files[self._file_split(split)]
        if path not in self._info:
            self._info[path] = read_h5_windows(path)
        return self._info[path]

    def _file_split(self, split: str) -> str:
        if split == "val" and "val" not in self.files and "train" in self.files:
            return "train"
        if split not in self.files:
            raise ValueError(
                f"no .h5 file for the {split} split: h5_files has {sorted(self.files)}; "
                f"add h5_files.{split}"
            )
        return split

    def has(self, split: str) -> bool:
        return split in self.files or (split == "val" and "train" in self.files)

    def names(self) -> list[str]:
        """File names by position (the ``recording`` field of the items)."""
        return [p.stem for p in self.files.values()]

    def file_index(self, split: str) -> int:
        return list(self.files).index(self._file_split(split))

    def split_names(self) -> dict[str, list[str]]:
        out = {}
        for split in SPLITS:
            if not self.has(split):
                out[split] = []
            elif split == "val" and "val" not in self.files:
                out[split] = [f"{self.files['train'].stem} ({self.val_fraction:.0%} of windows)"]
            else:
                out[split] = [self.files[split].stem]
        return out

    def indices(self, split: str) -> np.ndarray:
        """Window numbers of `split` in its file."""
        if split not in self._indices:
            n = self.info(split).num_windows
            carve = "train" in self.files and "val" not in self.files and split in ("train", "val")
            if not carve:
                self._indices[split] = np.arange(n, dtype=np.int64)
            else:
                order = np.random.default_rng(self.seed).permutation(n)
                n_val = int(round(self.val_fraction * n))
                if self.val_fraction > 0 and n_val == 0 and n >= 2:
                    n_val = 1
                self._indices["val"] = np.sort(order[:n_val])
                self._indices["train"] = np.sort(order[n_val:])
        return self._indices[split]

    def windows(
        self, split: str, *, num_frames: int, window_step: int = 1, with_targets_only: bool = True
    ) -> WindowIndex:
        """The split's windows as a WindowIndex (end_frame = window number in the file)."""
        info = self.info(split)
        index = self.indices(split)[::window_step]
        if with_targets_only:
            index = index[np.isfinite(info.labels[index])]
        return WindowIndex(
            np.full(len(index), self.file_index(split), dtype=np.int64),
            index,
            info.labels[index],
            num_frames,
            1,
        )

    def dataset(
        self,
        split: str,
        windows: WindowIndex,
        *,
        image_size: int | None,
        transform: Callable | None,
    ) -> H5ClipDataset:
        info = self.info(split)
        return H5ClipDataset(
            info.path,
            num_frames=windows.num_frames,
            indices=windows.end_frame,
            image_size=image_size,
            channel_order=self.channel_order,
            transform=transform,
            file_index=self.file_index(split),
            windows=info,
        )

    def _stats_file(self) -> H5Windows:
        if "train" in self.files:
            return self.info("train")
        if len(self.files) == 1:
            return self.info(next(iter(self.files)))
        with_mean = [s for s in self.files if self.info(s).mean is not None]
        if not with_mean:
            raise H5FormatError(
                f"no training file and no Mean in {[str(p) for p in self.files.values()]}: "
                "give h5_files.train"
            )
        return self.info(with_mean[0])

    def _from_file(self) -> bool:
        return self.mean_from_file or "train" not in self.files

    def target_mean(self) -> float:
        """The training targets' mean, seconds (the file's Mean when asked or without train)."""
        if self._from_file():
            info = self._stats_file()
            if info.mean is None:
                raise H5FormatError(
                    f"{info.path}: no Mean scalar to take the target mean from"
                    + ("" if self.mean_from_file else "; give h5_files.train")
                )
            return info.mean
        labels = self.info("train").labels[self.indices("train")]
        return float(np.mean(labels[np.isfinite(labels)]))

    def target_std(self) -> float:
        """The training targets' std, seconds (sqrt of the file's Variance likewise)."""
        if self._from_file():
            info = self._stats_file()
            if info.variance is None:
                raise H5FormatError(f"{info.path}: no Variance scalar to take the target std from")
            return float(np.sqrt(info.variance))
        labels = self.info("train").labels[self.indices("train")]
        return float(np.std(labels[np.isfinite(labels)]))
