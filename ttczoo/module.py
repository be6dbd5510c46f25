"""TTCModule: trains and evaluates a TTCNet built from registry names.

batch["clip"] uint8 (B,T,3,H,W) ──net.preprocess (on device)──► TTCNet ──► prediction
loss = head.loss(prediction, ttc_s − target_mean);   seconds = clamp(net.seconds(pred), 0, horizon)

The net's input (image size, channels, normalisation) is its backbone's; the data module serves
windows of ``num_frames`` frames over ``horizon_s`` (the command line links both from here). The
target mean comes from the weights (``init_weights``, a checkpoint) or, when there are none, from
the training data at ``setup``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import lightning as L
import torch
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable
from torchmetrics import MeanMetric

from ttczoo.metrics import HorizonMAE, format_bucket_table, whole_second_edges
from ttczoo.models import TTCNet, create_model
from ttczoo.task import HORIZON_S

__all__ = ["TTCModule", "without_weight_files"]


def without_weight_files(config: dict[str, Any]) -> dict[str, Any]:
    """``config``'s architecture with the weights files it started from removed (``init_weights``
    and a backbone's ``pretrained``): for a net whose weights travel with it."""
    args = dict(config.get("backbone_args") or {})
    args.pop("pretrained", None)
    return {**config, "init_weights": None, "backbone_args": args}


class TTCModule(L.LightningModule):
    """Lightning wrapper around TTCNet.

    Args:
        backbone: registry name of the backbone (``ttczoo.list_models()``).
        backbone_args: keyword arguments of the backbone, its ``image_size`` and ``pretrained``
            weights among them.
        fuser: registry name of the temporal fuser.
        fuser_args: keyword arguments of the fuser.
        head: registry name of the head.
        head_args: keyword arguments of the head.
        num_frames: frames per window (the data serves windows of this length).
        horizon_s: the task's horizon; predictions are clamped to [0, horizon_s] (the data's
            targets use it).
        target_mean: training-target mean, seconds; None: the weights' (``init_weights``, a
            checkpoint), else the training data's, read at ``setup``.
        init_weights: weights of the whole net to start from: a TTCNet file (safetensors or
            state dict), a TTCModule checkpoint, or ``zoo:NAME``; the file must fit the
            architecture exactly. Fine-tune it with ``fit`` or evaluate it with ``test``.
        bucket_edges: horizon buckets of the reported MAE, seconds (default: whole seconds up to
            the horizon).
        optimizer: optimiser factory; the paper's SGD with lr 0.001 by default.
        lr_scheduler: optional scheduler factory (stepped per epoch, monitoring val/mae).
    """

    def __init__(
        self,
        backbone: str = "resnet8",
        backbone_args: dict[str, Any] | None = None,
        fuser: str = "concat",
        fuser_args: dict[str, Any] | None = None,
        head: str = "regression",
        head_args: dict[str, Any] | None = None,
        num_frames: int = 6,
        horizon_s: float = HORIZON_S,
        target_mean: float | None = None,
        init_weights: str | None = None,
        bucket_edges: Sequence[float] | None = None,
        optimizer: OptimizerCallable = torch.optim.SGD,
        lr_scheduler: LRSchedulerCallable | None = None,
    ) -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["optimizer", "lr_scheduler"])
        self.net: TTCNet = create_model(
            backbone,
            fuser,
            head,
            num_frames=num_frames,
            backbone_args=backbone_args,
            fuser_args=fuser_args,
            head_args=head_args,
            target_mean=target_mean or 0.0,
            horizon_s=horizon_s,
        )
        # Whether the net's target mean is settled (given, or from weights) before setup.
        self._target_mean_set = target_mean is not None
        if init_weights is not None:
            self.net.load_weights(init_weights)
            if target_mean is not None:
                self.net.set_target_mean(target_mean)  # an explicit mean wins over the file's
            self._target_mean_set = True
        self.horizon_s = horizon_s
        if bucket_edges is None:
            bucket_edges = whole_second_edges(horizon_s)
        self.bucket_edges = [float(e) for e in bucket_edges]
        self.optimizer_factory = optimizer
        self.scheduler_factory = lr_scheduler
        self.train_metric = HorizonMAE(self.bucket_edges)
        self.val_metric = HorizonMAE(self.bucket_edges)
        self.test_metric = HorizonMAE(self.bucket_edges)
        self.test_baseline = HorizonMAE(self.bucket_edges)
        # Heads that say how sure they are (gaussian, bins) also get NLL and interval coverage.
        self.interval_level = 0.9
        if self.net.head.has_variance:
            self.val_nll, self.test_nll = MeanMetric(), MeanMetric()
            self.val_coverage, self.test_coverage = MeanMetric(), MeanMetric()

    def setup(self, stage: str) -> None:
        # After prepare_data, so the data exists; a checkpoint restored after this overrides it.
        datamodule = getattr(self.trainer, "datamodule", None) if self._trainer else None
        if not self._target_mean_set and datamodule is not None:
            self.net.set_target_mean(datamodule.target_mean)
            self._target_mean_set = True

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        # The weights are in the checkpoint: rebuilding it needs neither the files they started
        # from (the net's, the backbone's) nor the data's mean.
        hparams = checkpoint.get("hyper_parameters")
        if isinstance(hparams, dict):
            hparams.update(without_weight_files(hparams))
            hparams["target_mean"] = self.target_mean

    @property
    def target_mean(self) -> float:
        return float(self.net.target_mean)

    def forward(self, clip: torch.Tensor) -> torch.Tensor:
        """Predicted TTC in seconds, (B,), for uint8 or normalised float clips (B,T,C,H,W)."""
        return self.seconds(self.net(clip))

    def seconds(self, prediction: torch.Tensor) -> torch.Tensor:
        return self.net.seconds(prediction).clamp(0.0, self.horizon_s)

    def _step(self, batch: dict, stage: str, metric: HorizonMAE) -> torch.Tensor:
        prediction = self.net(batch["clip"])
        target = batch["ttc_s"]
        loss = self.net.head.loss(prediction, target - self.net.target_mean)
        metric.update(self.seconds(prediction), target)
        batch_size = len(target)
        if stage != "train" and self.net.head.has_variance:
            self._update_uncertainty(stage, prediction, target - self.net.target_mean)
        self.log(
            f"{stage}/loss",
            loss,
            prog_bar=stage == "train",
            batch_size=batch_size,
            on_step=stage == "train",
            on_epoch=True,
        )
        return loss

    def _update_uncertainty(
        self, stage: str, prediction: torch.Tensor, centred: torch.Tensor
    ) -> None:
        head = self.net.head
        mean, variance = head.seconds(prediction), head.variance(prediction).clamp_min(1e-6)
        nll = 0.5 * (torch.log(2 * math.pi * variance) + (centred - mean) ** 2 / variance)
        lo, hi = head.interval(prediction, self.interval_level)
        covered = ((centred >= lo) & (centred <= hi)).float()
        getattr(self, f"{stage}_nll").update(nll)
        getattr(self, f"{stage}_coverage").update(covered)

    def _log_uncertainty(self, stage: str) -> dict[str, float]:
        if not self.net.head.has_variance:
            return {}
        out = {}
        for name in ("nll", "coverage"):
            metric = getattr(self, f"{stage}_{name}")
            if metric.update_count == 0:
                return {}
            out[name] = float(metric.compute())
            metric.reset()
        level = round(100 * self.interval_level)
        self.log(f"{stage}/nll", out["nll"])
        self.log(f"{stage}/coverage{level}", out["coverage"])
        return out

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        return self._step(batch, "train", self.train_metric)

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        self._step(batch, "val", self.val_metric)

    def test_step(self, batch: dict, batch_idx: int) -> None:
        self._step(batch, "test", self.test_metric)
        constant = torch.full_like(batch["ttc_s"], self.target_mean).clamp(0.0, self.horizon_s)
        self.test_baseline.update(constant, batch["ttc_s"])

    def predict_step(self, batch: dict, batch_idx: int) -> dict[str, torch.Tensor]:
        prediction = self.net(batch["clip"])
        out = {
            "ttc_s_pred": self.seconds(prediction),
            "ttc_s": batch["ttc_s"],
            "recording": batch["recording"],
            "end_frame": batch["end_frame"],
        }
        if self.net.head.has_variance:
            out["ttc_s_var"] = self.net.head.variance(prediction)
        return out

    def _log_metric(self, stage: str, metric: HorizonMAE) -> dict[str, float]:
        results = metric.compute()
        metric.reset()
        if results["count"] == 0:
            return results
        self.log(f"{stage}/mae", results["mae"], prog_bar=stage == "val", sync_dist=False)
        self.log(f"{stage}/std", results["std"])
        if stage != "train":
            for key, value in results.items():
                if key.startswith("mae_") and value == value:  # skip NaN (empty bucket)
                    self.log(f"{stage}/{key}", value)
        return results

    def on_train_epoch_end(self) -> None:
        self._log_metric("train", self.train_metric)

    def on_validation_epoch_end(self) -> None:
        self._log_metric("val", self.val_metric)
        self._log_uncertainty("val")

    def on_test_epoch_end(self) -> None:
        results = self._log_metric("test", self.test_metric)
        uncertainty = self._log_uncertainty("test")
        baseline = self.test_baseline.compute()
        self.test_baseline.reset()
        if results["count"] == 0:
            return
        self.log("test/baseline_mae", baseline["mae"])
        self.log("test/baseline_std", baseline["std"])
        self.test_results = {"model": results, "constant_baseline": baseline, **uncertainty}
        table = format_bucket_table(results, self.bucket_edges, baseline)
        if uncertainty:
            table += (
                f"\nuncertainty: NLL {uncertainty['nll']:.3f}, "
                f"{self.interval_level:.0%} interval covers "
                f"{uncertainty['coverage']:.1%} of targets"
            )
        self.print(
            "\nTime to near-collision, test split (MAE by horizon bucket of the true TTC)\n" + table
        )

    def configure_optimizers(self):
        optimizer = self.optimizer_factory(self.parameters())
        if self.scheduler_factory is None:
            return optimizer
        scheduler = self.scheduler_factory(optimizer)
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "monitor": "val/mae", "interval": "epoch"},
        }
