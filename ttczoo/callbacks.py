"""Callbacks the CLI adds: writing predictions to a CSV in the run folder."""

from __future__ import annotations

import csv
from pathlib import Path

import lightning as L
import torch
from lightning.pytorch.callbacks import BasePredictionWriter
from lightning.pytorch.utilities import rank_zero_info

__all__ = ["OPTIONAL_COLUMNS", "PredictionCSVWriter"]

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
