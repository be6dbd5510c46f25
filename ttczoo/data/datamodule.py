"""ClipDataModule: a data source → splits → windows → clip loaders.

Sources (give one; none means the default synthetic world):

    world / recordings   ttczoo recordings (generated, or a folder)
    videos               videos or image folders, ingested into recordings in the cache
    h5_files             the paper's preprocessed window files, one per split

Recording sources are split over recordings, never windows, so the frames of one recording (and
its right camera, used as stereo augmentation for training only) always stay in one split. The
``.h5`` files carry no recording ids: see :mod:`ttczoo.data.sources` for their splits.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Literal

import lightning as L
import numpy as np
from torch.utils.data import DataLoader

from ttczoo.data.benchmark import get_benchmark
from ttczoo.data.dataset import ClipDataset
from ttczoo.data.h5 import H5ClipDataset
from ttczoo.data.recordings import Recording, RecordingError, find_recordings
from ttczoo.data.sources import H5Splits, split_recordings
from ttczoo.data.transforms import train_transform
from ttczoo.data.video import ingest_videos, is_labelled
from ttczoo.data.windows import WindowIndex, build_windows
from ttczoo.data.world import SyntheticWorld

__all__ = ["ClipDataModule", "split_recordings"]

Split = Literal["train", "val", "test"]
PredictSplit = Literal["train", "val", "test", "all"]
SOURCES = ("recordings", "world", "benchmark", "h5_files", "videos")


class ClipDataModule(L.LightningDataModule):
    """Windowed clips from recordings, the synthetic world, videos or the paper's ``.h5`` files.

    Args:
        recordings: folder of ttczoo recordings.
        world: synthetic world parameters (the default world when no source is given);
            generated into the cache on first use.
        benchmark: a named data benchmark (``ttc-synth``, see :mod:`ttczoo.data.benchmark`):
            its world and split by recording, every test window scored. The split arguments
            keep their defaults then (the benchmark fixes them).
        h5_files: split (train, val, test) → the paper's ``.h5`` window file; ``{"test": …}``
            is enough for ``test``. Without a val file, ``val_fraction`` of the training windows
            are held out, by window (the files hold no recording ids).
        videos: a video file, an image folder, or a folder of videos / image folders, each with
            an optional label CSV (``<stem>.csv`` beside a video, ``labels.csv`` inside an
            image folder; see :mod:`ttczoo.data.video`). Unlabelled sources serve predict only.
        video_fps: the sources' frame rate; default the container's (videos) or 10 (images).
        video_store_size: side of the square frames stored from videos; default `image_size`.
        allow_truncated: keep the decoded prefix of a truncated video, warning, instead of
            failing.
        h5_channel_order: channel order of the ``.h5`` frames (undocumented by the paper).
        target_mean_from_file: take the target mean (std) from the ``.h5`` training file's
            ``Mean`` (``Variance``), or the only file's. Without a training file the file's Mean
            is used anyway (it is the training labels' mean).
        num_frames: frames per window (N); for ``.h5`` the last N of the stored frames.
        frame_stride: gap between window frames, in recorded frames (1 for ``.h5``).
        horizon_s: look-ahead horizon, seconds.
        fps: frame rate the recordings must have (videos are resampled to it).
        image_size: side of the square frames handed to the model (resized with area averaging).
        batch_size: clips per batch.
        num_workers: loader worker processes.
        flip_p: probability of flipping a training clip horizontally (all frames alike).
        stereo: add the right camera's clips as training samples (when there is one).
        val_fraction: share of recordings (``.h5``: training windows) for validation.
        test_fraction: share of recordings for test (not used by ``.h5``).
        split_seed: seed of the split.
        window_step: take every k-th end frame (``.h5``: window) for training windows.
        eval_window_step: the same for val/test/predict windows.
        predict_split: which split `predict` runs over (all its windows, with or without
            target); ``all`` is every recording. Unlabelled data always predicts on all.
    """

    def __init__(
        self,
        recordings: str | None = None,
        world: SyntheticWorld | None = None,
        *,
        benchmark: str | None = None,
        h5_files: dict[str, str] | None = None,
        videos: str | None = None,
        video_fps: float | None = None,
        video_store_size: int | None = None,
        allow_truncated: bool = False,
        h5_channel_order: Literal["rgb", "bgr"] = "rgb",
        target_mean_from_file: bool = False,
        num_frames: int = 6,
        frame_stride: int = 1,
        horizon_s: float = 6.0,
        fps: float = 10.0,
        image_size: int = 112,
        batch_size: int = 16,
        num_workers: int = 0,
        flip_p: float = 0.5,
        stereo: bool = True,
        val_fraction: float = 0.15,
        test_fraction: float = 0.15,
        split_seed: int = 0,
        window_step: int = 1,
        eval_window_step: int = 1,
        predict_split: PredictSplit = "test",
    ) -> None:
        super().__init__()
        given = {
            "recordings": recordings,
            "world": world,
            "benchmark": benchmark,
            "h5_files": h5_files,
            "videos": videos,
        }
        given = [k for k, v in given.items() if v is not None]
        if len(given) > 1:
            listed = " and ".join(given) if len(given) == 2 else ", ".join(given)
            raise ValueError(
                f"give one data source ({', '.join(SOURCES)}), not "
                f"{'both' if len(given) == 2 else 'all of'} {listed}"
            )
        if target_mean_from_file and h5_files is None:
            raise ValueError("target_mean_from_file applies to h5_files only")
        if h5_files is not None and frame_stride != 1:
            raise ValueError(
                f"the .h5 windows hold consecutive frames; frame_stride must be 1, "
                f"got {frame_stride}"
            )
        self.benchmark = get_benchmark(benchmark) if benchmark is not None else None
        if self.benchmark is not None:
            self.benchmark.check_world_version()
            defaults = inspect.signature(ClipDataModule.__init__).parameters
            fixed = {"val_fraction": val_fraction, "test_fraction": test_fraction}
            fixed["split_seed"] = split_seed
            changed = [k for k, v in fixed.items() if v != defaults[k].default]
            if changed:
                raise ValueError(
                    f"benchmark {self.benchmark.label} fixes the split; do not set "
                    f"{', '.join(changed)}"
                )
        self.save_hyperparameters()  # before the benchmark's values: its name says it all
        if self.benchmark is not None:
            world = self.benchmark.world
            val_fraction = self.benchmark.val_fraction
            test_fraction = self.benchmark.test_fraction
            split_seed = self.benchmark.split_seed
        self.recordings_root = recordings
        self.videos, self.video_fps = videos, video_fps
        self.video_store_size, self.allow_truncated = video_store_size, allow_truncated
        self.h5_files = dict(h5_files) if h5_files is not None else None
        self.h5 = (
            H5Splits(
                self.h5_files,
                val_fraction=val_fraction,
                seed=split_seed,
                channel_order=h5_channel_order,
                mean_from_file=target_mean_from_file,
            )
            if self.h5_files is not None
            else None
        )
        self.world = world if given else SyntheticWorld()
        self.num_frames, self.frame_stride = num_frames, frame_stride
        self.horizon_s, self.fps, self.image_size = horizon_s, fps, image_size
        self.batch_size, self.num_workers = batch_size, num_workers
        self.flip_p, self.stereo = flip_p, stereo
        self.val_fraction, self.test_fraction, self.split_seed = (
            val_fraction,
            test_fraction,
            split_seed,
        )
        self.window_step, self.eval_window_step = window_step, eval_window_step
        self.predict_split = predict_split
        self._recordings: list[Recording] | None = None
        self._splits: dict[str, list[int]] = {}
        self._datasets: dict[str, ClipDataset | H5ClipDataset] = {}

    # -- data on disk ---------------------------------------------------------------------
    def prepare_data(self) -> None:
        if self.world is not None:
            self.world.generate()
        elif self.videos is not None:
            self._recording_paths()

    def _recording_paths(self) -> list[Path]:
        if self.videos is not None:
            return ingest_videos(
                self.videos,
                fps=self.fps,
                store_size=self.video_store_size or self.image_size,
                source_fps=self.video_fps,
                allow_truncated=self.allow_truncated,
            )
        if self.world is not None:
            root = self.world.generate()  # returns at once when the cache is complete
        else:
            root = Path(self.recordings_root)
        paths = find_recordings(root)
        if not paths:
            raise RecordingError(f"no finished recordings under {root}")
        return paths

    def _open(self) -> list[Recording]:
        if self.h5 is not None:
            return []  # windows come from the .h5 files, not from recordings
        if self._recordings is None:
            recordings = [Recording(p) for p in self._recording_paths()]
            for r in recordings:
                if abs(r.fps - self.fps) > 1e-6:
                    raise RecordingError(
                        f"recording {r.name} is at {r.fps:g} fps but the data module expects "
                        f"fps={self.fps:g}"
                    )
            names = [r.name for r in recordings]
            split = split_recordings(
                names,
                val_fraction=self.val_fraction,
                test_fraction=self.test_fraction,
                seed=self.split_seed,
            )
            position = {n: i for i, n in enumerate(names)}
            self._splits = {k: [position[n] for n in v] for k, v in split.items()}
            self._splits["all"] = list(range(len(recordings)))
            self._recordings = recordings
        return self._recordings

    def unlabelled(self) -> list[str]:
        """Names of the recordings without labels (videos without a label CSV)."""
        return [r.name for r in self._open() if not is_labelled(r)]

    def _require_labels(self, what: str) -> None:
        missing = self.unlabelled()
        if missing:
            shown = ", ".join(missing[:5]) + (", …" if len(missing) > 5 else "")
            raise ValueError(
                f"cannot {what}: {len(missing)} recording(s) have no labels ({shown}); "
                "videos without a label CSV serve predict only. Add <stem>.csv "
                "(frame,near_collision) next to each video, or labels.csv in each image folder"
            )

    def split_names(self) -> dict[str, list[str]]:
        """Recording (``.h5``: file) names of each split."""
        if self.h5 is not None:
            return self.h5.split_names()
        recordings = self._open()
        return {k: [recordings[i].name for i in v] for k, v in self._splits.items() if k != "all"}

    def windows(
        self, split: Split | Literal["all"], *, with_targets_only: bool = True
    ) -> WindowIndex:
        """The window index of one split (recording numbers refer to all recordings)."""
        step = self.window_step if split == "train" else self.eval_window_step
        if split == "test" and self.benchmark is not None:
            step = self.benchmark.test_window_step
        if self.h5 is not None:
            if split == "all":
                raise ValueError("predict_split='all' needs recordings; with h5_files pick a split")
            return self.h5.windows(
                split,
                num_frames=self.num_frames,
                window_step=step,
                with_targets_only=with_targets_only,
            )
        recordings = self._open()
        members = set(self._splits[split])
        labels = [r.labels if i in members else r.labels[:0] for i, r in enumerate(recordings)]
        return build_windows(
            labels,
            num_frames=self.num_frames,
            frame_stride=self.frame_stride,
            horizon_s=self.horizon_s,
            fps=self.fps,
            window_step=step,
            with_targets_only=with_targets_only,
        )

    def _predict_source(self) -> str:
        if self.h5 is None and self._open() and len(self.unlabelled()) == len(self._open()):
            return "all"  # no labels, no splits: predict on everything
        return self.predict_split

    def dataset(self, split: Split | Literal["predict"]) -> ClipDataset | H5ClipDataset:
        """The dataset of a split; fails clearly when it is empty or unlabelled."""
        if split in self._datasets:
            return self._datasets[split]
        training = split == "train"
        transform = train_transform(self.flip_p) if training else None
        source = self._predict_source() if split == "predict" else split
        if split != "predict":
            self._require_labels(f"use the {split} split")
        if self.h5 is not None:
            windows = self.windows(source, with_targets_only=split != "predict")
            if len(windows) == 0:
                raise ValueError(f"the {source} split of h5_files has no window with a target")
            dataset = self.h5.dataset(
                source, windows, image_size=self.image_size, transform=transform
            )
            self._datasets[split] = dataset
            return dataset
        recordings = self._open()
        if not self._splits[source]:
            raise ValueError(
                f"the {source} split is empty: {len(recordings)} recording(s) with "
                f"val_fraction={self.val_fraction}, test_fraction={self.test_fraction}; "
                "add recordings or change the fractions"
            )
        windows = self.windows(source, with_targets_only=split != "predict")
        if len(windows) == 0:
            raise ValueError(
                f"the {source} split ({len(self._splits[source])} recording(s)) has no window "
                f"with a near collision within {self.horizon_s:g} s; nothing to train or score"
            )
        dataset = ClipDataset(
            recordings,
            windows,
            cameras=("left", "right") if training and self.stereo else ("left",),
            image_size=self.image_size,
            transform=transform,
        )
        self._datasets[split] = dataset
        return dataset

    # -- what the model needs from the data -------------------------------------------------
    @property
    def target_mean(self) -> float:
        """Mean training target, seconds (the model trains on ttc_s − target_mean).

        ``.h5``: from the training labels, or the file's Mean (see `target_mean_from_file`).
        Unlabelled data: 0.0 (a checkpoint brings its own).
        """
        if self.h5 is not None:
            return self.h5.target_mean()
        if self._open() and len(self.unlabelled()) == len(self._open()):
            return 0.0
        return float(np.mean(self.windows("train").ttc_s))

    @property
    def target_std(self) -> float:
        """Std of the training targets, seconds (unlabelled data: 0.0)."""
        if self.h5 is not None:
            return self.h5.target_std()
        if self._open() and len(self.unlabelled()) == len(self._open()):
            return 0.0
        return float(np.std(self.windows("train").ttc_s))

    # -- Lightning hooks ------------------------------------------------------------------
    def setup(self, stage: str | None = None) -> None:
        stage = getattr(stage, "value", stage)  # Lightning passes a TrainerFn enum
        if self.h5 is not None:
            if stage in ("fit", "validate", "test"):
                self.h5.info("test" if stage == "test" else "train" if stage == "fit" else "val")
            return
        self._open()
        if stage in ("fit", "validate", "test"):
            self._require_labels(stage)

    def _loader(self, split: str, *, shuffle: bool, drop_last: bool = False) -> DataLoader:
        return DataLoader(
            self.dataset(split),
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            drop_last=drop_last,
        )

    def train_dataloader(self) -> DataLoader:
        # A last training batch of one sample breaks BatchNorm on 1x1 maps (ResNet-8 at 32 px,
        # I3D): drop it then, and only then (one window an epoch, a new one each epoch).
        size = len(self.dataset("train"))
        lone_last = size > 1 and size % self.batch_size == 1
        return self._loader("train", shuffle=True, drop_last=lone_last)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader("predict", shuffle=False)

    def recording_names(self) -> list[str]:
        """Names of all recordings (``.h5``: files), by position (the batch's `recording`)."""
        if self.h5 is not None:
            return self.h5.names()
        return [r.name for r in self._open()]
