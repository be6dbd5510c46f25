"""Callbacks the CLI adds: the checkpoints (``last.ckpt`` the last step), predictions to a CSV,
the test plots and the test results (the files ``report`` reads), in the run folder."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import BasePredictionWriter, ModelCheckpoint
from lightning.pytorch.loggers import WandbLogger
from lightning.pytorch.utilities import rank_zero_info

from ttczoo.metrics import HorizonMAE, whole_second_edges
from ttczoo.results import METRICS_FILE, test_record, write_run_results
from ttczoo.task import FPS, HORIZON_S

__all__ = [
    "OPTIONAL_COLUMNS",
    "RUN_RECORD_KEY",
    "CheckpointWriteError",
    "PredictionCSVWriter",
    "TTCCheckpoint",
    "TestPlots",
    "TestResults",
    "test_metrics_record",
]

#: Columns every predictions.csv has, empty for a model without that output, and their format.
OPTIONAL_COLUMNS = {"p_event": ".6f", "ttc_lo": ".3f", "ttc_hi": ".3f", "observed_s": ".4f"}
#: Where a checkpoint records its run: the seed, the run folder and the wandb run's id.
RUN_RECORD_KEY = "ttczoo_run"


class CheckpointWriteError(OSError):
    """A checkpoint could not be written (a full disk, say); the previous file is kept."""


class TTCCheckpoint(ModelCheckpoint):
    """Lightning's ``ModelCheckpoint`` (the top-k on ``monitor``) whose ``last.ckpt`` is the last
    step, written atomically, with what a resumed run needs to continue its run.

    ``last.ckpt`` (``save_last``) is written after every validation or training epoch end,
    every ``last_every_n_steps`` training steps in between, and when training ends (Lightning's
    own writes it only when a top-k checkpoint is written, so it was a copy of the best). Every
    file is written to a hidden partial file beside it and renamed, so a kill or a full disk
    leaves the previous file whole; a failed write raises :class:`CheckpointWriteError` naming
    the file and the one kept. After each write the loggers flush (``metrics.csv`` holds what the
    checkpoint holds), and each checkpoint records its run (seed, run folder, wandb id).

    Args:
        last_every_n_steps: Training steps between mid-epoch writes of ``last.ckpt`` (None or
            0: only at epoch ends and at the end).
        **kwargs: ``ModelCheckpoint``'s.
    """

    def __init__(self, *, last_every_n_steps: int | None = 500, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if last_every_n_steps is not None and last_every_n_steps < 0:
            raise ValueError(
                f"checkpoint.last_every_n_steps must be >= 0, got {last_every_n_steps}"
            )
        self.last_every_n_steps = last_every_n_steps or 0
        self._last_written_at: int | None = None  # the global step last.ckpt holds

    # -- when last.ckpt is written ----------------------------------------------------------
    def _skip_last(self, trainer: L.Trainer) -> bool:
        from lightning.pytorch.trainer.states import TrainerFn

        return (
            not self.save_last
            or bool(trainer.fast_dev_run)
            or trainer.state.fn != TrainerFn.FITTING
            or trainer.sanity_checking
            or self._last_written_at == trainer.global_step
        )

    def _write_last(self, trainer: L.Trainer) -> None:
        if not self._skip_last(trainer):
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        super().on_train_batch_end(trainer, pl_module, outputs, batch, batch_idx)
        n, accumulate = self.last_every_n_steps, trainer.accumulate_grad_batches
        if n and trainer.global_step % n == 0 and (batch_idx + 1) % accumulate == 0:
            self._write_last(trainer)

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        super().on_validation_end(trainer, pl_module)  # the top-k first: last.ckpt records it
        self._write_last(trainer)

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        super().on_train_epoch_end(trainer, pl_module)
        self._write_last(trainer)  # unless validation end wrote it at this step

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        super().on_train_end(trainer, pl_module)
        self._write_last(trainer)  # max_steps can end training mid-epoch

    def _save_last_checkpoint(self, trainer: L.Trainer, monitor_candidates: dict) -> None:
        if self._last_written_at == trainer.global_step or not self.save_last:
            return
        # The base class counts any write as a top-k one (it then skips the top-k at this step):
        # last.ckpt must not hold back the best.
        top_k_step = self._last_global_step_saved
        super()._save_last_checkpoint(trainer, monitor_candidates)
        self._last_global_step_saved = top_k_step
        self._last_written_at = trainer.global_step

    # -- how a file is written --------------------------------------------------------------
    def _save_checkpoint(self, trainer: L.Trainer, filepath: str) -> None:
        path = Path(filepath)
        partial = path.with_name(f".{path.name}.partial")
        try:
            trainer.save_checkpoint(partial, self.save_weights_only)
            if trainer.is_global_zero:
                os.replace(partial, path)
        except OSError as e:
            if trainer.is_global_zero:
                partial.unlink(missing_ok=True)
            kept = f"{path} is kept as it was" if path.exists() else f"no {path.name} was written"
            raise CheckpointWriteError(
                e.errno, f"could not write checkpoint {path}: {e.strerror or e}; {kept}"
            ) from e
        self._last_global_step_saved = trainer.global_step
        self._last_checkpoint_saved = filepath
        if trainer.is_global_zero:
            from weakref import proxy

            for logger in trainer.loggers:
                logger.save()  # the logs on disk reach as far as the checkpoint
                logger.after_save_checkpoint(proxy(self))

    def on_save_checkpoint(
        self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint
    ) -> None:
        seed = os.environ.get("PL_GLOBAL_SEED")
        wandb_id = next((lg.version for lg in trainer.loggers if isinstance(lg, WandbLogger)), None)
        checkpoint[RUN_RECORD_KEY] = {
            "seed": None if seed is None else int(seed),
            "log_dir": trainer.log_dir,
            "wandb_id": wandb_id,
        }


class PredictionCSVWriter(BasePredictionWriter):
    """After `predict`, writes ``predictions.csv``.

    Columns: recording, end_frame, ttc_s_pred, ttc_s (the true TTC, empty without target); for
    heads that give one, ttc_s_var (the predicted variance, s²); then always p_event (P(near
    collision within the horizon), empty for heads without an event output) and ttc_lo, ttc_hi
    (the calibrated central interval, seconds, empty for heads without one) and observed_s (the
    seconds of labels the window's horizon covers: with ttc_s empty, 6 means event-free and less
    means censored by the end of the recording).

    Args:
        output: file to write; default ``<run folder>/predictions.csv``.
    """

    def __init__(self, output: str | None = None) -> None:
        super().__init__(write_interval="epoch")
        self.output = output

    def write_on_epoch_end(
        self, trainer: L.Trainer, pl_module: L.LightningModule, predictions, batch_indices
    ) -> None:
        batches = (
            predictions[0] if predictions and isinstance(predictions[0], list) else predictions
        )
        keys = sorted(batches[0]) if batches else []
        # Under DDP each rank predicted its share of the windows: gather them (collective, as
        # is the run folder's look-up, so every rank comes here) and write them in order.
        path = (
            Path(self.output) if self.output else Path(trainer.log_dir or ".") / "predictions.csv"
        )
        cols = {
            k: _gather(trainer, [torch.as_tensor(b[k]).reshape(-1).cpu() for b in batches], k)
            for k in keys
        }
        if not keys or not trainer.is_global_zero:
            return
        cols = {k: v.tolist() for k, v in cols.items()}
        rows = range(len(cols["recording"]))
        if trainer.world_size > 1:
            rows = sorted(rows, key=lambda i: (cols["recording"][i], cols["end_frame"][i]))
        names = _recording_names(trainer.datamodule)
        path.parent.mkdir(parents=True, exist_ok=True)
        with_var = "ttc_s_var" in cols
        with open(path, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(
                ["recording", "end_frame", "ttc_s_pred", "ttc_s"]
                + (["ttc_s_var"] if with_var else [])
                + list(OPTIONAL_COLUMNS)
            )
            for i in rows:
                rec, true = int(cols["recording"][i]), cols["ttc_s"][i]
                row = [
                    names[rec] if names is not None else rec,
                    int(cols["end_frame"][i]),
                    f"{cols['ttc_s_pred'][i]:.3f}",
                    "" if true != true else f"{true:.4f}",  # exact at any fps
                ]
                if with_var:
                    row.append(f"{cols['ttc_s_var'][i]:.4f}")
                row += [
                    f"{cols[k][i]:{fmt}}" if k in cols else ""
                    for k, fmt in OPTIONAL_COLUMNS.items()
                ]
                writer.writerow(row)
        rank_zero_info(f"predictions written to {path}")


class _TestWindows(L.Callback):
    """Collects what ``TTCModule.test_step`` returns per window (``ttc_s_pred``, ``ttc_s``,
    ``recording``, ``end_frame``) and gathers every rank's at the end of the test epoch (under
    DDP with the few windows the distributed sampler repeats to even out the ranks)."""

    KEYS = ("ttc_s_pred", "ttc_s", "recording", "end_frame")

    def __init__(self, enabled: bool = True) -> None:
        super().__init__()
        self.enabled = enabled
        self._batches: list[dict[str, torch.Tensor]] = []

    def on_test_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._batches = []

    def on_test_batch_end(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        outputs: Any,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        if self.enabled and isinstance(outputs, dict) and all(k in outputs for k in self.KEYS):
            # On the CPU now: a test set's worth of windows must not pile up on the GPU.
            self._batches.append({k: outputs[k].detach().reshape(-1).cpu() for k in self.KEYS})

    def gathered(self, trainer: L.Trainer) -> dict[str, torch.Tensor]:
        """Every rank's windows, column by column (collective: every rank must call it)."""
        batches, self._batches = self._batches, []
        return {k: _gather(trainer, [b[k] for b in batches], k) for k in self.KEYS}


class TestPlots(_TestWindows):
    """After `test`, writes ``bucket_mae.png``, ``ttc_over_time.png`` and ``error_hist.png``
    (:func:`ttczoo.plots.write_test_plots`) and logs them to a ``WandbLogger`` when there is one.

    The constant baseline is the module's clamped training mean, the buckets its
    ``bucket_edges``.

    Args:
        enabled: False: no plots (``--test_plots.enabled false``).
        output: folder to write; default the run folder (``trainer.log_dir``).
        recordings: how many test recordings the TTC-over-time plot shows (those with the most
            windows with a target).
    """

    def __init__(
        self, enabled: bool = True, output: str | None = None, recordings: int = 4
    ) -> None:
        super().__init__(enabled)
        if recordings < 1:
            raise ValueError(f"test_plots.recordings must be >= 1, got {recordings}")
        self.output, self.recordings = output, recordings

    def on_test_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not self.enabled:
            return
        # Every rank takes part: the folder and the gather are collective.
        folder = Path(self.output) if self.output else Path(trainer.log_dir or ".")
        cols = self.gathered(trainer)
        if not trainer.is_global_zero or not len(cols["ttc_s"]):
            return
        from ttczoo.plots import write_test_plots  # matplotlib: only when plotting

        datamodule = trainer.datamodule
        horizon_s = float(getattr(pl_module, "horizon_s", HORIZON_S))
        mean = getattr(pl_module, "target_mean", None)
        paths = write_test_plots(
            folder,
            cols["ttc_s_pred"].double().numpy(),
            cols["ttc_s"].double().numpy(),
            cols["recording"].long().numpy(),
            cols["end_frame"].long().numpy(),
            fps=float(getattr(datamodule, "fps", None) or FPS),
            edges=getattr(pl_module, "bucket_edges", whole_second_edges(horizon_s)),
            baseline_s=None if mean is None else min(max(float(mean), 0.0), horizon_s),
            horizon_s=horizon_s,
            names=_recording_names(datamodule),
            num_recordings=self.recordings,
        )
        for logger in trainer.loggers:
            if isinstance(logger, WandbLogger):
                import wandb

                # One log call: the three images share a step (log_image would take one each).
                images = {f"test/{path.stem}": wandb.Image(str(path)) for path in paths}
                logger.log_metrics(images, step=trainer.global_step)
        rank_zero_info(f"test plots written to {folder}: {', '.join(p.name for p in paths)}")


class TestResults(_TestWindows):
    """After `test`, writes ``test_predictions.csv`` and then ``test_metrics.json`` into the
    run folder: what ``python -m ttczoo report`` and ``sweep`` read.

    ``test_predictions.csv``: ``recording, end_frame, ttc_s_pred, ttc_s``, one row per test
    window with a target (a window the distributed sampler repeated appears once).
    ``test_metrics.json`` (format ``ttczoo.test_metrics/1``): the method, its architecture,
    ``num_frames``, the seed, the data, ``horizon_s``, ``bucket_edges``, the model's and the
    constant baseline's :class:`ttczoo.metrics.HorizonMAE` results (NaN as null) and the
    checkpoint tested. Both are written through a temporary file and renamed, the JSON last, so
    a run folder with ``test_metrics.json`` holds a finished test.

    Args:
        enabled: False: neither file (``--test_results.enabled false``).
        output: folder to write; default the run folder (``trainer.log_dir``).
    """

    def __init__(self, enabled: bool = True, output: str | None = None) -> None:
        super().__init__(enabled)
        self.output = output
        self._windows: dict[str, torch.Tensor] | None = None
        self._folder: Path | None = None

    def on_test_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.enabled:
            # Both collective under DDP (trainer.log_dir broadcasts): every rank, here.
            self._folder = Path(self.output) if self.output else Path(trainer.log_dir or ".")
            self._windows = self.gathered(trainer)

    def on_test_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # After the module's own epoch end, which computes test_results.
        windows, self._windows = self._windows, None
        results = getattr(pl_module, "test_results", None)
        if not self.enabled or windows is None or not trainer.is_global_zero or not results:
            return
        names = _recording_names(trainer.datamodule)
        rows: dict[tuple[Any, int], tuple[float, float]] = {}
        for pred, true, rec, end in zip(*(windows[k].tolist() for k in self.KEYS)):
            if true == true:  # windows with a target only
                rec = names[int(rec)] if names is not None else int(rec)
                rows[(rec, int(end))] = (pred, true)
        # In window order, whatever rank scored which: the sums (and so the figures) are then
        # those of one process to the last digit.
        rows = dict(sorted(rows.items(), key=lambda item: (str(item[0][0]), item[0][1])))
        metrics = test_metrics_record(trainer, pl_module, rows)
        write_run_results(self._folder, metrics, [(r, e, p, t) for (r, e), (p, t) in rows.items()])
        rank_zero_info(f"test results written to {self._folder / METRICS_FILE}")


# The zoo's ARCHITECTURE_KEYS but the horizon; repeated, not imported: callbacks sit below the
# zoo in the package's layers (tests/test_architecture.py).
_ARCHITECTURE_KEYS = (
    "backbone",
    "backbone_args",
    "fuser",
    "fuser_args",
    "head",
    "head_args",
    "num_frames",
)


def test_metrics_record(
    trainer: L.Trainer, pl_module: L.LightningModule, rows: dict[tuple[Any, int], tuple]
) -> dict:
    """The ``test_metrics.json`` record of a finished test of ``rows`` ((recording, end frame)
    -> (predicted s, true s), each window once).

    The model's and the constant baseline's figures are scored here, on exactly these rows: under
    DDP the module's own sum the windows the distributed sampler repeats to even out the ranks.
    The seed is the one training ran with, when it ran in this process (``fit
    --test_after_fit``); a test of a checkpoint alone records none.
    """
    hparams = dict(getattr(pl_module, "hparams", {}) or {})
    architecture = {k: hparams[k] for k in _ARCHITECTURE_KEYS if k in hparams} or None
    method = (
        f"{hparams['backbone']}+{hparams['fuser']}+{hparams['head']}, "
        f"{hparams.get('num_frames')} frames"
        if architecture and all(k in hparams for k in ("backbone", "fuser", "head"))
        else type(pl_module).__name__
    )
    horizon_s = float(getattr(pl_module, "horizon_s", HORIZON_S))
    edges = list(getattr(pl_module, "bucket_edges", whole_second_edges(horizon_s)))
    pred = torch.tensor([p for p, _ in rows.values()], dtype=torch.float64)
    true = torch.tensor([t for _, t in rows.values()], dtype=torch.float64)
    # Rank 0 alone scores the gathered rows: no sync at compute (a collective would hang DDP).
    model, constant = (
        HorizonMAE(edges, sync_on_compute=False),
        HorizonMAE(edges, sync_on_compute=False),
    )
    model.update(pred, true)
    mean = float(getattr(pl_module, "target_mean", float("nan")))
    constant.update(torch.full_like(true, min(max(mean, 0.0), horizon_s)), true)
    seed = os.environ.get("PL_GLOBAL_SEED")  # seed_everything's (the CLI's too)
    # Lightning restores the step count for fit only: > 0 means this process trained.
    trained_here = trainer.global_step > 0
    return test_record(
        trainer.datamodule,
        method=method,
        architecture=architecture,
        seed=int(seed) if seed is not None and trained_here else None,
        bucket_edges=edges,
        model=model.compute(),
        constant=constant.compute() if mean == mean else None,
        checkpoint=trainer.ckpt_path,
    )


def _recording_names(datamodule) -> list[str] | None:
    return datamodule.recording_names() if hasattr(datamodule, "recording_names") else None


def _gather(trainer: L.Trainer, parts: list[torch.Tensor], key: str) -> torch.Tensor:
    """This rank's ``parts`` concatenated, or under DDP every rank's (padded to one length for
    the collective, then cut back)."""
    local = torch.cat(parts) if parts else torch.zeros(0)
    if trainer.world_size <= 1:
        return local
    dtype = torch.int64 if key in ("recording", "end_frame") else torch.float64
    local = local.to(dtype)
    strategy = trainer.strategy
    sizes = strategy.all_gather(torch.tensor([len(local)], device=strategy.root_device))
    sizes = sizes.reshape(-1).tolist()
    padded = torch.zeros(max(sizes), dtype=dtype)
    padded[: len(local)] = local
    gathered = strategy.all_gather(padded.to(strategy.root_device)).cpu()
    return torch.cat([gathered[r, :n] for r, n in enumerate(sizes)])
