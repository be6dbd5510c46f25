"""Data sources: where a data module's windows come from, each owning its options and its split.

    ClipSource            the contract: prepare (on disk), split, windows, frames, target statistics
      RecordingSource     ttczoo recordings, split by recording (never by window)
        Recordings        a folder of recordings
        Videos            videos or image folders, ingested into recordings in the cache
        (SyntheticWorld and Benchmark, in ttczoo.world)
      H5Windows           the paper's preprocessed window files, one per split

In a config a source is chosen by ``class_path`` (its own arguments under ``init_args``):

    data:
      source:
        class_path: Recordings
        init_args: {path: /data/recordings, val_fraction: 0.15}

Recordings are split over recordings, so the frames of one recording (and its right camera, used
as stereo augmentation for training only) always stay in one split. The ``.h5`` files carry no
recording ids: without a val file, ``val_fraction`` of the training file's windows are held out
**by window**, so neighbouring windows of one recording can land on both sides and the validation
error is optimistic; test never comes from the training file.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from ttczoo.data.errors import DataError
from ttczoo.data.h5 import H5FormatError, H5Frames, H5Info, read_h5_info
from ttczoo.data.recordings import Recording, RecordingError, find_recordings
from ttczoo.data.video import check_video_sources, ingest_videos, is_labelled
from ttczoo.data.windows import WindowIndex, build_windows
from ttczoo.task import FPS

if TYPE_CHECKING:  # torch: not for world generation's worker processes, which never read
    from ttczoo.data.dataset import FrameReader

__all__ = [
    "SPLITS",
    "ClipSource",
    "H5Windows",
    "RecordingSource",
    "Recordings",
    "Videos",
    "WindowRule",
    "split_recordings",
]

SPLITS = ("train", "val", "test")
Split = Literal["train", "val", "test", "all"]
_NONE_HINT = (
    "a recording is a folder with meta.json, left.npy and labels.csv (written by ttczoo: "
    "annotate, the synthetic world); videos or image folders are a Videos source"
)


@dataclass(frozen=True)
class WindowRule:
    """How the data module cuts windows: frames, spacing, horizon, rate, end-frame step."""

    num_frames: int
    frame_stride: int
    horizon_s: float
    fps: float
    window_step: int = 1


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


class ClipSource(ABC):
    """Where clips come from: frames and labels on disk, their split, their target statistics.

    A source is a small value (its constructor arguments are its config); what it reads from
    disk is opened on first use and cached, so a source pickles cheaply to loader workers.
    """

    def check(self) -> None:  # noqa: B027 - optional: a generated source has nothing to check
        """Check the source's files cheaply, before any heavy work (decoding, generating,
        training): what fails here would fail later, with the same error naming the file."""

    def prepare(self) -> None:  # noqa: B027 - optional: most sources are on disk already
        """Make the data exist on disk (generate, ingest); Lightning runs it once per node."""

    @abstractmethod
    def split_names(self) -> dict[str, list[str]]:
        """Recording (or file) names of each of train, val and test."""

    @abstractmethod
    def windows(self, split: Split, rule: WindowRule, *, with_targets_only: bool) -> WindowIndex:
        """The window index of one split (``all``: every recording), recording numbers by
        position in :meth:`recording_names`."""

    @abstractmethod
    def frames(self) -> FrameReader:
        """What reads a window's frames."""

    @abstractmethod
    def recording_names(self) -> list[str]:
        """Names by position: the ``recording`` field of the items."""

    def unlabelled(self) -> list[str]:
        """Names of the recordings without labels (they serve predict only)."""
        return []

    def target_stats(self, rule: WindowRule) -> tuple[float, float]:
        """Mean and std of the training targets, seconds (the model trains on the centred ones)."""
        ttc = self.windows("train", rule, with_targets_only=True).ttc_s
        if len(ttc) == 0:
            raise DataError(
                "the train split has no window with a target, so there is no target mean "
                f"({self.describe()})",
                hint="give model.target_mean, or more training data with near collisions",
            )
        return float(np.mean(ttc)), float(np.std(ttc))

    def describe(self) -> str:
        """One line for summaries: what the source holds."""
        return repr(self)

    def config(self) -> dict:
        """``{class_path, init_args}``, as a config names this source (JSON-ready values)."""
        cls = type(self)
        args = {}
        if dataclasses.is_dataclass(self):
            for f in dataclasses.fields(self):
                if f.init:
                    args[f.name] = _plain(getattr(self, f.name))
        return {"class_path": f"{cls.__module__}.{cls.__qualname__}", "init_args": args}


def _plain(value):
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, Path):
        return str(value)
    return value


@dataclass(frozen=True, kw_only=True)
class RecordingSource(ClipSource):
    """ttczoo recordings, split by recording.

    Args:
        val_fraction: Share of recordings for validation.
        test_fraction: Share of recordings for test.
        split_seed: Seed of the split.
    """

    val_fraction: float = 0.15
    test_fraction: float = 0.15
    split_seed: int = 0
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        total = self.val_fraction + self.test_fraction
        if not (0 <= self.val_fraction < 1 and 0 <= self.test_fraction < 1 and total < 1):
            raise ValueError(
                "val_fraction and test_fraction must be in [0, 1) with a sum below 1, got "
                f"{self.val_fraction} and {self.test_fraction}"
            )

    @abstractmethod
    def recording_paths(self) -> list[Path]:
        """The recording folders (after :meth:`prepare`)."""

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_cache"] = {}  # loader workers open the recordings themselves
        return state

    def recordings(self) -> list[Recording]:
        """The recordings, opened (metadata and labels read) on first use."""
        if "recordings" not in self._cache:
            paths = self.recording_paths()
            if not paths:
                raise RecordingError(f"{self.describe()}: no finished recordings", hint=_NONE_HINT)
            self._cache["recordings"] = [Recording(p) for p in paths]
        return self._cache["recordings"]

    def _split(self) -> dict[str, list[int]]:
        if "split" not in self._cache:
            names = [r.name for r in self.recordings()]
            split = split_recordings(
                names,
                val_fraction=self.val_fraction,
                test_fraction=self.test_fraction,
                seed=self.split_seed,
            )
            position = {n: i for i, n in enumerate(names)}
            members = {k: [position[n] for n in v] for k, v in split.items()}
            members["all"] = list(range(len(names)))
            self._cache["split"] = members
        return self._cache["split"]

    def split_names(self) -> dict[str, list[str]]:
        recordings = self.recordings()
        return {k: [recordings[i].name for i in self._split()[k]] for k in SPLITS}

    def recording_names(self) -> list[str]:
        return [r.name for r in self.recordings()]

    def unlabelled(self) -> list[str]:
        return [r.name for r in self.recordings() if not is_labelled(r)]

    def windows(self, split: Split, rule: WindowRule, *, with_targets_only: bool) -> WindowIndex:
        recordings = self.recordings()
        for r in recordings:
            if abs(r.fps - rule.fps) > 1e-6:
                raise RecordingError(
                    f"recording {r.path} is at {r.fps:g} fps but the data module expects "
                    f"fps={rule.fps:g}",
                    hint=f"give --data.fps {r.fps:g} (videos are resampled to Videos.fps: give "
                    "both)",
                )
        members = set(self._split()[split])
        labels = [r.labels if i in members else r.labels[:0] for i, r in enumerate(recordings)]
        return build_windows(
            labels,
            num_frames=rule.num_frames,
            frame_stride=rule.frame_stride,
            horizon_s=rule.horizon_s,
            fps=rule.fps,
            window_step=rule.window_step,
            with_targets_only=with_targets_only,
        )

    def frames(self) -> FrameReader:
        from ttczoo.data.dataset import RecordingFrames

        return RecordingFrames(self.recordings())

    def target_stats(self, rule: WindowRule) -> tuple[float, float]:
        if self.recordings() and len(self.unlabelled()) == len(self.recordings()):
            return 0.0, 0.0  # nothing labelled: predict only, a checkpoint brings its own
        return super().target_stats(rule)

    def describe(self) -> str:
        recordings = self.recordings()
        frames = sum(r.num_frames for r in recordings)
        positives = sum(int(r.labels.sum()) for r in recordings)
        text = (
            f"{len(recordings)} recordings, {frames} frames, "
            f"{positives / max(frames, 1):.1%} frames labelled near collision"
        )
        if self.unlabelled():
            text += f" ({len(self.unlabelled())} unlabelled: predict only)"
        return text


@dataclass(frozen=True)
class Recordings(RecordingSource):
    """A folder of ttczoo recordings (or one recording folder).

    Args:
        path: The folder.
        val_fraction: Share of recordings for validation.
        test_fraction: Share of recordings for test.
        split_seed: Seed of the split.
    """

    path: str

    def check(self) -> None:
        self.recordings()

    def recording_paths(self) -> list[Path]:
        paths = find_recordings(self.path)
        if not paths:
            raise RecordingError(f"no finished recordings under {self.path}", hint=_NONE_HINT)
        return paths

    def describe(self) -> str:
        return f"{self.path}: {super().describe()}" if "recordings" in self._cache else self.path


@dataclass(frozen=True)
class Videos(RecordingSource):
    """Videos or image folders with optional label CSVs, ingested once into the cache.

    A video file, an image folder, or a folder of videos / image folders, each with an optional
    label CSV (``<stem>.csv`` beside a video, ``labels.csv`` inside an image folder; see
    :mod:`ttczoo.data.video`). Unlabelled sources serve predict only.

    Args:
        path: The video, image folder, or folder of them.
        fps: Rate the frames are resampled to; the data module's ``fps`` must be the same.
        source_fps: The sources' frame rate; default the container's (videos) or 10 (images).
        store_size: Side of the square frames stored.
        allow_truncated: Keep the decoded prefix of a truncated video, warning, instead of failing.
        val_fraction: Share of recordings for validation.
        test_fraction: Share of recordings for test.
        split_seed: Seed of the split.
    """

    path: str
    fps: float = FPS
    source_fps: float | None = None
    store_size: int = 112
    allow_truncated: bool = False

    def check(self) -> None:
        check_video_sources(self.path)

    def prepare(self) -> None:
        self.recording_paths()

    def recording_paths(self) -> list[Path]:
        return ingest_videos(
            self.path,
            fps=self.fps,
            store_size=self.store_size,
            source_fps=self.source_fps,
            allow_truncated=self.allow_truncated,
        )


@dataclass(frozen=True)
class H5Windows(ClipSource):
    """The paper's preprocessed window files (``.h5``: ``rgb``, ``labels``, ``Mean``, ``Variance``).

    Args:
        files: Split (train, val, test) -> file; ``{test: ...}`` is enough for ``test``. Without
            a val file, ``val_fraction`` of the training windows are held out, by window.
        channel_order: Channel order of the stored frames (undocumented by the paper).
        target_mean_from_file: Take the target mean (std) from the training file's ``Mean``
            (``Variance``), or the only file's; without a training file the file's Mean is used
            anyway (it is the training labels' mean).
        val_fraction: Share of the training windows held out when there is no val file.
        split_seed: Seed of that hold-out.
    """

    files: dict[str, str] = field(default_factory=dict, hash=False)  # a dict does not hash
    channel_order: Literal["rgb", "bgr"] = "rgb"
    target_mean_from_file: bool = False
    val_fraction: float = 0.15
    split_seed: int = 0
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.files) - set(SPLITS))
        if unknown or not self.files:
            raise ValueError(
                f"H5Windows.files maps split names {list(SPLITS)} to files; got "
                f"{sorted(self.files)}"
            )
        if self.channel_order not in ("rgb", "bgr"):
            raise ValueError(f"channel_order must be 'rgb' or 'bgr', got {self.channel_order!r}")
        if not 0 <= self.val_fraction < 1:
            raise ValueError(
                f"val_fraction (the training windows held out without a val file) must be in "
                f"[0, 1), got {self.val_fraction}"
            )

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_cache"] = {}
        return state

    @property
    def paths(self) -> dict[str, Path]:
        return {s: Path(self.files[s]) for s in SPLITS if s in self.files}

    def check(self) -> None:
        for split in self.files:
            self.info(split)

    def info(self, split: str) -> H5Info:
        path = self.paths[self._file_split(split)]
        infos = self._cache.setdefault("info", {})
        if path not in infos:
            infos[path] = read_h5_info(path)
        return infos[path]

    def _file_split(self, split: str) -> str:
        if split == "all":
            raise ValueError("predict_split='all' needs recordings; with .h5 files pick a split")
        if split == "val" and "val" not in self.files and "train" in self.files:
            return "train"
        if split not in self.files:
            raise ValueError(
                f"no .h5 file for the {split} split: files has {sorted(self.files)}; "
                f"add files.{split}"
            )
        return split

    def _has(self, split: str) -> bool:
        return split in self.files or (split == "val" and "train" in self.files)

    def recording_names(self) -> list[str]:
        return [p.stem for p in self.paths.values()]

    def split_names(self) -> dict[str, list[str]]:
        out = {}
        for split in SPLITS:
            if not self._has(split):
                out[split] = []
            elif split == "val" and "val" not in self.files:
                out[split] = [f"{self.paths['train'].stem} ({self.val_fraction:.0%} of windows)"]
            else:
                out[split] = [self.paths[split].stem]
        return out

    def _indices(self, split: str) -> np.ndarray:
        """Window numbers of `split` in its file."""
        indices = self._cache.setdefault("indices", {})
        if split not in indices:
            n = self.info(split).num_windows
            carve = "train" in self.files and "val" not in self.files and split in ("train", "val")
            if not carve:
                indices[split] = np.arange(n, dtype=np.int64)
            else:
                order = np.random.default_rng(self.split_seed).permutation(n)
                n_val = int(round(self.val_fraction * n))
                if self.val_fraction > 0 and n_val == 0 and n >= 2:
                    n_val = 1
                indices["val"] = np.sort(order[:n_val])
                indices["train"] = np.sort(order[n_val:])
        return indices[split]

    def windows(self, split: Split, rule: WindowRule, *, with_targets_only: bool) -> WindowIndex:
        if rule.frame_stride != 1:
            raise ValueError(
                f"the .h5 windows hold consecutive frames; frame_stride must be 1, "
                f"got {rule.frame_stride}"
            )
        info = self.info(split)
        if not 1 <= rule.num_frames <= info.frames_per_window:
            raise ValueError(
                f"{info.path}: num_frames={rule.num_frames} but the file stores "
                f"{info.frames_per_window} frame(s) per window; choose 1..{info.frames_per_window}"
            )
        index = self._indices(split)[:: rule.window_step]
        # A target beyond the horizon is no target within it (as the recordings' rule says).
        ttc = info.labels[index].astype(np.float32)
        ttc[~(ttc <= rule.horizon_s + 1e-6)] = np.nan
        if with_targets_only:
            keep = np.isfinite(ttc)
            index, ttc = index[keep], ttc[keep]
        file_index = list(self.paths).index(self._file_split(split))
        # A stored window's label is its whole future: every window sees the full horizon.
        return WindowIndex(
            np.full(len(index), file_index, dtype=np.int64),
            index,
            ttc,
            rule.num_frames,
            1,
            horizon_s=rule.horizon_s,
        )

    def frames(self) -> FrameReader:
        return H5Frames(list(self.paths.values()), channel_order=self.channel_order)

    def _stats_file(self) -> H5Info:
        if "train" in self.files:
            return self.info("train")
        if len(self.files) == 1:
            return self.info(next(iter(self.files)))
        with_mean = [s for s in self.files if self.info(s).mean is not None]
        if not with_mean:
            raise H5FormatError(
                f"no training file and no Mean in {[str(p) for p in self.paths.values()]}: "
                "give files.train"
            )
        return self.info(with_mean[0])

    def target_stats(self, rule: WindowRule) -> tuple[float, float]:
        """The training labels' mean and std; the file's Mean / Variance when asked, or when
        there is no training file."""
        if not (self.target_mean_from_file or "train" not in self.files):
            return super().target_stats(rule)
        info = self._stats_file()
        if info.mean is None:
            raise H5FormatError(
                f"{info.path}: no Mean scalar to take the target mean from"
                + ("" if self.target_mean_from_file else "; give files.train")
            )
        std = float(np.sqrt(info.variance)) if info.variance is not None else float("nan")
        return info.mean, std

    def describe(self) -> str:
        return ".h5 windows (" + ", ".join(f"{k}: {v}" for k, v in self.files.items()) + ")"
