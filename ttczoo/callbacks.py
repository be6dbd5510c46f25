"""Callbacks the CLI adds: predictions to a CSV, and the test plots, in the run folder."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import BasePredictionWriter
from lightning.pytorch.loggers import WandbLogger
from lightning.pytorch.utilities import rank_zero_info

from ttczoo.metrics import whole_second_edges
from ttczoo.task import FPS, HORIZON_S

__all__ = ["OPTIONAL_COLUMNS", "PredictionCSVWriter", "TestPlots"]

#: Columns every predictions.csv has, empty for a model without that output, and their format.
OPTIONAL_COLUMNS = {"p_event": ".6f", "ttc_lo": ".3f", "ttc_hi": ".3f", "observed_s": ".4f"}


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
        if not predictions or not trainer.is_global_zero:
            return
        batches = predictions[0] if isinstance(predictions[0], list) else predictions
        names = None
        datamodule = trainer.datamodule
        if datamodule is not None and hasattr(datamodule, "recording_names"):
            names = datamodule.recording_names()
        path = (
            Path(self.output) if self.output else Path(trainer.log_dir or ".") / "predictions.csv"
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        with_var = "ttc_s_var" in batches[0]
        with open(path, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(
                ["recording", "end_frame", "ttc_s_pred", "ttc_s"]
                + (["ttc_s_var"] if with_var else [])
                + list(OPTIONAL_COLUMNS)
            )
            for batch in batches:
                cols = {k: torch.as_tensor(v).cpu().tolist() for k, v in batch.items()}
                for i, rec in enumerate(cols["recording"]):
                    true = cols["ttc_s"][i]
                    row = [
                        names[rec] if names is not None else rec,
                        cols["end_frame"][i],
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


class TestPlots(L.Callback):
    """After `test`, writes ``bucket_mae.png``, ``ttc_over_time.png`` and ``error_hist.png``
    (:func:`ttczoo.plots.write_test_plots`) and logs them to a ``WandbLogger`` when there is one.

    It reads what ``TTCModule.test_step`` returns per batch (``ttc_s_pred``, ``ttc_s``,
    ``recording``, ``end_frame``); the constant baseline is the module's clamped training mean,
    the buckets its ``bucket_edges``. Under DDP every rank's windows are gathered first (with
    the few windows the distributed sampler repeats to even out the ranks).

    Args:
        enabled: False: no plots (``--test_plots.enabled false``).
        output: folder to write; default the run folder (``trainer.log_dir``).
        recordings: how many test recordings the TTC-over-time plot shows (those with the most
            windows with a target).
    """

    KEYS = ("ttc_s_pred", "ttc_s", "recording", "end_frame")

    def __init__(
        self, enabled: bool = True, output: str | None = None, recordings: int = 4
    ) -> None:
        super().__init__()
        if recordings < 1:
            raise ValueError(f"test_plots.recordings must be >= 1, got {recordings}")
        self.enabled, self.output, self.recordings = enabled, output, recordings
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

    def on_test_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not self.enabled:
            return
        batches, self._batches = self._batches, []
        # Every rank takes part: the folder and the gather are collective.
        folder = Path(self.output) if self.output else Path(trainer.log_dir or ".")
        cols = {k: _gather(trainer, [b[k] for b in batches], k) for k in self.KEYS}
        if not trainer.is_global_zero or not len(cols["ttc_s"]):
            return
        from ttczoo.plots import write_test_plots  # matplotlib: only when plotting

        datamodule = trainer.datamodule
        names = datamodule.recording_names() if hasattr(datamodule, "recording_names") else None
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
            names=names,
            num_recordings=self.recordings,
        )
        for logger in trainer.loggers:
            if isinstance(logger, WandbLogger):
                import wandb

                # One log call: the three images share a step (log_image would take one each).
                images = {f"test/{path.stem}": wandb.Image(str(path)) for path in paths}
                logger.log_metrics(images, step=trainer.global_step)
        rank_zero_info(f"test plots written to {folder}: {', '.join(p.name for p in paths)}")


def _gather(trainer: L.Trainer, parts: list[torch.Tensor], key: str) -> torch.Tensor:
    """This rank's ``parts`` concatenated, or under DDP every rank's (padded to one length for
    the collective, then cut back)."""
    local = torch.cat(parts) if parts else torch.zeros(0)
    if trainer.world_size <= 1:
        return local
    dtype = torch.float64 if key in ("ttc_s_pred", "ttc_s") else torch.int64
    local = local.to(dtype)
    strategy = trainer.strategy
    sizes = strategy.all_gather(torch.tensor([len(local)], device=strategy.root_device))
    sizes = sizes.reshape(-1).tolist()
    padded = torch.zeros(max(sizes), dtype=dtype)
    padded[: len(local)] = local
    gathered = strategy.all_gather(padded.to(strategy.root_device)).cpu()
    return torch.cat([gathered[r, :n] for r, n in enumerate(sizes)])
