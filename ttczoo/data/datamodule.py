"""ClipDataModule: a data source → splits → windows → clip loaders.

    source ──prepare──► on disk ──split──► windows (WindowRule) ──ClipDataset──► loaders

The source decides where frames and labels come from and how they are split
(:mod:`ttczoo.data.sources`; the synthetic world and the benchmarks are sources too, in
:mod:`ttczoo.world`); this module decides how windows are cut and served: frames per window,
stride, horizon, batches, augmentation. Frames are served at their stored size unless
``image_size`` asks the loader to resize them; the model resizes to its own input size, so a
frame is resized once.

Training batches come in a seeded order with a seed per sample (:mod:`ttczoo.data.sampling`);
the module's ``state_dict`` (saved in every checkpoint) holds that seed and how far the epoch got,
so a run resumed from a checkpoint serves exactly the batches the uninterrupted run would have.
Under DDP every rank trains on its share; evaluation gives every window to exactly one rank.
"""

from __future__ import annotations

from typing import Any, Literal

import lightning as L
from torch.utils.data import DataLoader

from ttczoo.data.dataset import ClipDataset
from ttczoo.data.sampling import ResumableShuffle, SeededSamples, eval_sampler, run_seed
from ttczoo.data.sources import ClipSource, WindowRule
from ttczoo.data.transforms import train_transform
from ttczoo.data.windows import WindowIndex
from ttczoo.task import FPS, HORIZON_S

__all__ = ["ClipDataModule"]

Split = Literal["train", "val", "test"]
PredictSplit = Literal["train", "val", "test", "all"]


class ClipDataModule(L.LightningDataModule):
    """Windowed clips from a data source.

    Args:
        source: Where the recordings (or windows) come from and how they are split: a
            :class:`~ttczoo.data.sources.ClipSource` such as ``Recordings``, ``Videos``,
            ``H5Windows``, ``SyntheticWorld`` or ``Benchmark``.
        num_frames: Frames per window (N); for ``.h5`` the last N of the stored frames. The
            command line links it from ``model.num_frames``.
        frame_stride: Gap between window frames, in recorded frames (1 for ``.h5``).
        horizon_s: Look-ahead horizon, seconds (linked from ``model.horizon_s``).
        fps: Frame rate the recordings must have.
        image_size: Resize frames to this side in the loader (area averaging); None serves them
            as stored and the model resizes them to its input size.
        batch_size: Clips per batch.
        num_workers: Loader worker processes.
        flip_p: Probability of flipping a training clip horizontally (all frames alike).
        colour_jitter: Brightness, contrast and saturation jitter of training clips (0: off).
        crop_scale: Smallest area share of a random resized crop of training clips, one crop
            per clip (1: off).
        frame_jitter_p: Probability that a training clip repeats one inner frame (a dropped
            frame; the end frame and the target stay).
        stereo: Add the right camera's clips as training samples (when there is one).
        event_free_windows: Serve windows without a near collision in their horizon too
            (event-free ones, and those censored by the end of a recording) in train, val and
            test: what time-to-event heads (``hazard``) learn "nobody is coming" from. Off by
            default, as in the paper: other heads then see only event windows, and the MAE is
            scored on event windows either way.
        window_step: Take every k-th end frame (``.h5``: window) for training windows.
        eval_window_step: The same for val/test/predict windows.
        predict_split: Which split `predict` runs over (all its windows, with or without
            target); ``all`` is every recording. Unlabelled data always predicts on all.
    """

    def __init__(
        self,
        source: ClipSource,
        *,
        num_frames: int = 6,
        frame_stride: int = 1,
        horizon_s: float = HORIZON_S,
        fps: float = FPS,
        image_size: int | None = None,
        batch_size: int = 16,
        num_workers: int = 0,
        flip_p: float = 0.5,
        colour_jitter: float = 0.0,
        crop_scale: float = 1.0,
        frame_jitter_p: float = 0.0,
        stereo: bool = True,
        event_free_windows: bool = False,
        window_step: int = 1,
        eval_window_step: int = 1,
        predict_split: PredictSplit = "test",
    ) -> None:
        super().__init__()
        if not isinstance(source, ClipSource):
            raise TypeError(
                f"source must be a ClipSource (Recordings, Videos, H5Windows, SyntheticWorld, "
                f"Benchmark, ...), got {type(source).__name__}"
            )
        for name, value in (
            ("num_frames", num_frames),
            ("frame_stride", frame_stride),
            ("window_step", window_step),
            ("eval_window_step", eval_window_step),
            ("batch_size", batch_size),
        ):
            if value < 1:
                raise ValueError(f"data.{name} must be >= 1, got {value}")
        if image_size is not None and image_size < 1:
            raise ValueError(f"data.image_size must be a positive side or null, got {image_size}")
        if not fps > 0:
            raise ValueError(f"data.fps must be positive, got {fps}")
        if not horizon_s * fps >= 1:
            raise ValueError(
                f"data.horizon_s must span at least one frame (1/fps = {1 / fps:g} s), got "
                f"{horizon_s}"
            )
        if num_workers < 0:
            raise ValueError(f"data.num_workers must be >= 0, got {num_workers}")
        self.save_hyperparameters(ignore=["source"])
        self.hparams["source"] = source.config()  # a config, not a pickled object
        self.source = source
        self.num_frames, self.frame_stride = num_frames, frame_stride
        self.horizon_s, self.fps, self.image_size = horizon_s, fps, image_size
        self.batch_size, self.num_workers = batch_size, num_workers
        self.flip_p, self.stereo = flip_p, stereo
        self.event_free_windows = event_free_windows
        self.augment = dict(
            flip_p=flip_p,
            colour_jitter=colour_jitter,
            crop_scale=crop_scale,
            frame_jitter_p=frame_jitter_p,
        )
        train_transform(**self.augment)  # a bad value fails here, before any data is read
        self.window_step, self.eval_window_step = window_step, eval_window_step
        self.predict_split = predict_split
        self._datasets: dict[str, ClipDataset] = {}
        # The training order's seed (fixed at the first training loader, or by a checkpoint) and
        # where a restored checkpoint left its epoch: (epoch, batches done).
        self.train_seed: int | None = None
        self._resume_at: tuple[int, int] | None = None

    def rule(self, split: str) -> WindowRule:
        """How windows of ``split`` are cut (``predict``: as evaluation, whatever its split)."""
        step = self.window_step if split == "train" else self.eval_window_step
        return WindowRule(self.num_frames, self.frame_stride, self.horizon_s, self.fps, step)

    # -- data on disk ---------------------------------------------------------------------
    def prepare_data(self) -> None:
        self.source.prepare()

    def split_names(self) -> dict[str, list[str]]:
        """Recording (``.h5``: file) names of each split."""
        return self.source.split_names()

    def recording_names(self) -> list[str]:
        """Names of all recordings (``.h5``: files), by position (the batch's `recording`)."""
        return self.source.recording_names()

    def windows(
        self, split: Split | Literal["all"], *, with_targets_only: bool = True
    ) -> WindowIndex:
        """The window index of one split (recording numbers refer to all recordings)."""
        return self.source.windows(split, self.rule(split), with_targets_only=with_targets_only)

    def _predict_source(self) -> str:
        names = self.recording_names()
        if names and len(self.source.unlabelled()) == len(names):
            return "all"  # no labels, no splits: predict on everything
        return self.predict_split

    def _require_labels(self, what: str) -> None:
        missing = self.source.unlabelled()
        if missing:
            shown = ", ".join(missing[:5]) + (", …" if len(missing) > 5 else "")
            raise ValueError(
                f"cannot {what}: {len(missing)} recording(s) have no labels ({shown}); "
                "videos without a label CSV serve predict only. Add <stem>.csv "
                "(frame,near_collision) next to each video, or labels.csv in each image folder"
            )

    def dataset(self, split: Split | Literal["predict"]) -> ClipDataset:
        """The dataset of a split; fails clearly when it is empty or unlabelled."""
        if split in self._datasets:
            return self._datasets[split]
        training = split == "train"
        source = self._predict_source() if split == "predict" else split
        if split != "predict":
            self._require_labels(f"use the {split} split")
        if source != "all" and not self.split_names()[source]:
            raise ValueError(
                f"the {source} split of {self.source.describe()} is empty; add data or change "
                "how the source splits it (its val_fraction / test_fraction, or files)"
            )
        targets_only = split != "predict" and not self.event_free_windows
        windows = self.source.windows(source, self.rule(split), with_targets_only=targets_only)
        if len(windows) == 0:
            what = "window" if not targets_only else "window with a near collision"
            raise ValueError(
                f"the {source} split of {self.source.describe()} has no {what} within "
                f"{self.horizon_s:g} s ({self.num_frames} frames a window); nothing to "
                + ("predict" if split == "predict" else "train or score")
            )
        dataset = ClipDataset(
            self.source.frames(),
            windows,
            cameras=("left", "right") if training and self.stereo else ("left",),
            image_size=self.image_size,
            transform=train_transform(**self.augment) if training else None,
        )
        self._datasets[split] = dataset
        return dataset

    # -- what the model needs from the data -------------------------------------------------
    @property
    def target_mean(self) -> float:
        """Mean training target, seconds (the model trains on ttc_s − target_mean).

        ``.h5``: from the training labels, or the file's Mean (``target_mean_from_file``).
        Unlabelled data: 0.0 (a checkpoint brings its own).
        """
        return self.source.target_stats(self.rule("train"))[0]

    @property
    def target_std(self) -> float:
        """Std of the training targets, seconds (unlabelled data: 0.0)."""
        return self.source.target_stats(self.rule("train"))[1]

    # -- Lightning hooks ------------------------------------------------------------------
    def setup(self, stage: str | None = None) -> None:
        stage = getattr(stage, "value", stage)  # Lightning passes a TrainerFn enum
        self.recording_names()  # open the source: a missing folder fails here, named
        if stage in ("fit", "validate", "test"):
            self._require_labels(stage)

    def _ranks(self) -> tuple[int, int]:
        """(world size, this rank) of the trainer running this module; (1, 0) outside one."""
        trainer = self.trainer
        return (trainer.world_size, trainer.global_rank) if trainer is not None else (1, 0)

    def _loader(self, split: str) -> DataLoader:
        dataset = self.dataset(split)
        world, rank = self._ranks()
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            sampler=eval_sampler(dataset, num_replicas=world, rank=rank, batch_size=self.batch_size)
            if world > 1
            else None,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        dataset = self.dataset("train")
        if self.train_seed is None:
            self.train_seed = run_seed()
        world, rank = self._ranks()
        sampler = ResumableShuffle(dataset, seed=self.train_seed, num_replicas=world, rank=rank)
        if self._resume_at is not None:
            epoch, batches = self._resume_at
            sampler.resume_at(epoch, batches * self.batch_size)
            self._resume_at = None
        # A last training batch of one sample breaks BatchNorm on 1x1 maps (ResNet-8 at 32 px,
        # I3D): drop it then, and only then (one window an epoch, a new one each epoch).
        size = sampler.num_samples  # this rank's share
        return DataLoader(
            SeededSamples(dataset),
            batch_size=self.batch_size,
            sampler=sampler,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            drop_last=size > 1 and size % self.batch_size == 1,
        )

    def val_dataloader(self) -> DataLoader:
        return self._loader("val")

    def test_dataloader(self) -> DataLoader:
        return self._loader("test")

    def predict_dataloader(self) -> DataLoader:
        return self._loader("predict")

    # -- resuming -------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """The training order's seed and how far this epoch got (what a resumed run skips)."""
        if self.train_seed is None or self.trainer is None:
            return {}
        progress = self.trainer.fit_loop.epoch_loop.batch_progress.current
        return {
            "train_seed": self.train_seed,
            "epoch": self.trainer.current_epoch,
            "batches_done": progress.processed,
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        if "train_seed" in state_dict:
            self.train_seed = int(state_dict["train_seed"])
            self._resume_at = (int(state_dict["epoch"]), int(state_dict["batches_done"]))
