"""Callbacks the CLI adds: predictions to a CSV, the test plots and the test results (the files
``report`` reads), in the run folder."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import BasePredictionWriter
from lightning.pytorch.loggers import WandbLogger
from lightning.pytorch.utilities import rank_zero_info

from ttczoo.metrics import whole_second_edges
from ttczoo.results import METRICS_FILE, METRICS_FORMAT, PREDICTIONS_FILE, write_run_results
from ttczoo.task import FPS, HORIZON_S

__all__ = [
    "OPTIONAL_COLUMNS",
    "PredictionCSVWriter",
    "TestPlots",
    "TestResults",
    "test_metrics_record",
]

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

    def on_test_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.enabled:
            self._windows = self.gathered(trainer)  # collective: every rank

    def on_test_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # After the module's own epoch end, which computes test_results.
        windows, self._windows = self._windows, None
        results = getattr(pl_module, "test_results", None)
        if not self.enabled or windows is None or not trainer.is_global_zero or not results:
            return
        folder = Path(self.output) if self.output else Path(trainer.log_dir or ".")
        folder.mkdir(parents=True, exist_ok=True)
        names = _recording_names(trainer.datamodule)
        rows: dict[tuple[Any, int], tuple[float, float]] = {}
        for pred, true, rec, end in zip(*(windows[k].tolist() for k in self.KEYS)):
            if true == true:  # windows with a target only
                rec = names[int(rec)] if names is not None else int(rec)
                rows[(rec, int(end))] = (pred, true)
        metrics = test_metrics_record(trainer, pl_module, results)
        write_run_results(folder, metrics, [(r, e, p, t) for (r, e), (p, t) in rows.items()])
        rank_zero_info(f"test results written to {folder / METRICS_FILE}")


_ARCHITECTURE_KEYS = (
    "backbone",
    "backbone_args",
    "fuser",
    "fuser_args",
    "head",
    "head_args",
    "num_frames",
)


def test_metrics_record(trainer: L.Trainer, pl_module: L.LightningModule, results: dict) -> dict:
    """The ``test_metrics.json`` record of a finished test."""
    hparams = dict(getattr(pl_module, "hparams", {}) or {})
    architecture = {k: hparams[k] for k in _ARCHITECTURE_KEYS if k in hparams} or None
    num_frames = hparams.get("num_frames", getattr(trainer.datamodule, "num_frames", None))
    method = (
        f"{hparams['backbone']}+{hparams['fuser']}+{hparams['head']}, {num_frames} frames"
        if architecture and all(k in hparams for k in ("backbone", "fuser", "head"))
        else type(pl_module).__name__
    )
    source = getattr(trainer.datamodule, "source", None)
    seed = os.environ.get("PL_GLOBAL_SEED")  # set by seed_everything (the CLI's too)
    horizon_s = float(getattr(pl_module, "horizon_s", HORIZON_S))
    return {
        "format": METRICS_FORMAT,
        "method": method,
        "architecture": architecture,
        "num_frames": num_frames,
        "seed": None if seed is None else int(seed),
        "data": source.describe() if source is not None else None,
        "split": "test",
        "horizon_s": horizon_s,
        "bucket_edges": list(getattr(pl_module, "bucket_edges", whole_second_edges(horizon_s))),
        "model": results["model"],
        "constant": results.get("constant_baseline"),
        "checkpoint": trainer.ckpt_path,
        "predictions": PREDICTIONS_FILE,
    }


def _recording_names(datamodule) -> list[str] | None:
    return datamodule.recording_names() if hasattr(datamodule, "recording_names") else None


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
