"""TTCModule: trains and evaluates a TTCNet built from registry names.

batch["clip"] uint8 (B,T,3,H,W) ──net.preprocess (on device)──► TTCNet ──► prediction
loss = head.loss(prediction, ttc_s − target_mean);   seconds = clamp(net.seconds(pred), 0, horizon)

Batches may hold windows without a near collision (``data.event_free_windows``): a time-to-event
head (``censored``) trains on all of them with their ``observed_s``; other heads train on the
event windows of the batch only. The MAE is always scored on event windows. Heads with an event
output are also scored as detectors (AUROC, AP, false alarms per minute at the threshold chosen
on validation), every head by a concordance index, and heads with an interval by its coverage
before and after the calibration fitted on validation.

The net's input (image size, channels, normalisation) is its backbone's; the data module serves
windows of ``num_frames`` frames over ``horizon_s`` (the command line links both from here). The
target mean comes from the weights (``init_weights``, a checkpoint) or, when there are none, from
the training data at ``setup``.

Resuming: the net's randomness in a training step (dropout) is drawn from a seed of the run's
seed, the epoch, the batch and the rank, saved in every checkpoint, so a run resumed from a
checkpoint draws what the uninterrupted run drew (the data's order and augmentation are the data
module's). A loss that is NaN or infinite stops training with :class:`NonFiniteLossError`, naming
the epoch, the step and the batch's windows.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Sequence
from typing import Any

import lightning as L
import torch
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable
from torchmetrics import MeanMetric

from ttczoo.event_metrics import (
    ConcordanceIndex,
    EventDetection,
    IntervalScores,
    format_event_table,
)
from ttczoo.metrics import HorizonMAE, format_bucket_table, whole_second_edges
from ttczoo.models import TTCNet, create_model, set_channels_last
from ttczoo.models.forecast import Forecast, decode_forecast, seconds_in_horizon
from ttczoo.task import HORIZON_S

__all__ = ["NonFiniteLossError", "TTCModule", "without_weight_files"]

#: Where a checkpoint keeps the seed of the net's training-step randomness.
STEP_SEED_KEY = "ttczoo_step_seed"


class NonFiniteLossError(FloatingPointError):
    """The training loss became NaN or infinite; the message names the epoch, step and windows."""


def step_seed(seed: int, *counters: int) -> int:
    """A 63-bit seed of ``seed`` and ``counters`` (epoch, batch, rank): neighbours unrelated."""
    text = "/".join(str(int(v)) for v in (seed, *counters)).encode()
    return int.from_bytes(hashlib.blake2b(text, digest_size=8).digest(), "little") >> 1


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
        interval_level: level of the predicted central interval (heads with ``has_variance``).
        calibrated_level: the nominal level whose intervals cover ``interval_level`` of the
            validation targets (split-conformal). Every validation pass (``fit``,
            ``validate``) refits it and the checkpoint saves it; ``test`` and ``predict`` use
            it (None: the nominal ``interval_level``). A zoo entry brings its own.
        event_threshold: P(near collision) at or above which a window raises an alarm (heads
            with ``has_event``): the highest threshold that still catches ``target_recall`` of
            the validation near collisions, refitted and saved like ``calibrated_level``.
        target_recall: share of validation near collisions the chosen threshold must catch.
        optimizer: optimiser factory; the paper's SGD with lr 0.001 by default.
        lr_scheduler: optional scheduler factory (stepped per epoch, monitoring val/mae).
        channels_last: keep the net's convolution weights channels-last (NHWC), so that its
            convolutions run in that layout: oneDNN's own on a CPU (ResNet-8 trains 1.3-1.6x
            as fast there) and what tensor cores want under AMP; results are equal up to float
            rounding. False keeps PyTorch's default NCHW.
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
        interval_level: float = 0.9,
        calibrated_level: float | None = None,
        event_threshold: float | None = None,
        target_recall: float = 0.95,
        optimizer: OptimizerCallable = torch.optim.SGD,
        lr_scheduler: LRSchedulerCallable | None = None,
        channels_last: bool = True,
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
        set_channels_last(self.net, channels_last)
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
        for name, value in (("interval_level", interval_level), ("target_recall", target_recall)):
            if not 0.0 < value < 1.0:
                raise ValueError(f"model.{name} must be in (0, 1), got {value}")
        if calibrated_level is not None and not 0.0 < calibrated_level <= 1.0:
            raise ValueError(f"model.calibrated_level must be in (0, 1], got {calibrated_level}")
        if event_threshold is not None and not 0.0 <= event_threshold <= 1.0:
            raise ValueError(f"model.event_threshold must be in [0, 1], got {event_threshold}")
        # Heads that say how sure they are (gaussian, bins) also get NLL and interval coverage.
        self.interval_level = float(interval_level)
        # Fitted on validation; given values serve test and predict until a validation refits.
        self.calibrated_level = calibrated_level
        self.event_threshold = event_threshold
        self._threshold_given = event_threshold is not None  # for the test printout
        head = self.net.head
        if head.has_variance:
            self.val_nll, self.test_nll = MeanMetric(), MeanMetric()
            self.val_coverage, self.test_coverage = MeanMetric(), MeanMetric()
            self.val_scores = IntervalScores(level=self.interval_level)
            self.test_scores = IntervalScores(level=self.interval_level)
        if head.has_event:
            self.val_events = EventDetection(horizon_s=horizon_s, target_recall=target_recall)
            self.test_events = EventDetection(horizon_s=horizon_s, target_recall=target_recall)
        self.val_concordance, self.test_concordance = ConcordanceIndex(), ConcordanceIndex()
        self._step_seed: int | None = None  # fixed at the first training step or by a checkpoint

    def setup(self, stage: str) -> None:
        # After prepare_data, so the data exists; a checkpoint restored after this overrides it.
        datamodule = getattr(self.trainer, "datamodule", None) if self._trainer else None
        if not self._target_mean_set and datamodule is not None:
            self.net.set_target_mean(datamodule.target_mean)
            self._target_mean_set = True
        fps = getattr(datamodule, "fps", None)
        if fps is not None and self.net.head.has_event:  # false alarms per minute need it
            self.val_events.fps = self.test_events.fps = float(fps)

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        # The weights are in the checkpoint: rebuilding it needs neither the files they started
        # from (the net's, the backbone's) nor the data's mean.
        hparams = checkpoint.get("hyper_parameters")
        if isinstance(hparams, dict):
            hparams.update(without_weight_files(hparams))
            hparams["target_mean"] = self.target_mean
            # What validation fitted travels with the weights it was fitted for.
            hparams["calibrated_level"] = self.calibrated_level
            hparams["event_threshold"] = self.event_threshold
        if self._step_seed is not None:
            checkpoint[STEP_SEED_KEY] = self._step_seed

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        if STEP_SEED_KEY in checkpoint:
            self._step_seed = int(checkpoint[STEP_SEED_KEY])
        # `test --ckpt_path best` restores the best epoch's fitted values, not the last epoch's.
        hparams = checkpoint.get("hyper_parameters") or {}
        for key in ("calibrated_level", "event_threshold"):
            if key in hparams:  # None too: that epoch's validation fitted none
                value = hparams[key]
                setattr(self, key, None if value is None else float(value))
        self._threshold_given = False

    @property
    def target_mean(self) -> float:
        return float(self.net.target_mean)

    def log(self, name: str, value: Any, **kwargs: Any) -> None:
        # Under DDP every logged figure is the whole data's: the metrics' compute syncs their
        # states (so every rank holds the same value), and losses are averaged over the ranks.
        kwargs.setdefault("sync_dist", True)
        super().log(name, value, **kwargs)

    def forward(self, clip: torch.Tensor) -> torch.Tensor:
        """Predicted TTC in seconds, (B,), for uint8 or normalised float clips (B,T,C,H,W)."""
        return self.seconds(self.net(clip))

    def seconds(self, prediction: torch.Tensor) -> torch.Tensor:
        return seconds_in_horizon(self.net.head, prediction, self.net.target_mean, self.horizon_s)

    def _loss(self, prediction: torch.Tensor, batch: dict) -> torch.Tensor:
        head, target = self.net.head, batch["ttc_s"]
        centred = target - self.net.target_mean
        if head.censored:
            return head.loss(prediction, centred, observed_s=batch.get("observed_s"))
        event = ~torch.isnan(target)
        if bool(event.all()):
            return head.loss(prediction, centred)
        if not bool(event.any()):
            return prediction.sum() * 0.0  # no event in this batch: nothing to regress on
        return head.loss(prediction[event], centred[event])

    def _step(
        self, batch: dict, stage: str, metric: HorizonMAE
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The loss and the forecast seconds of ``batch``."""
        prediction = self.net(batch["clip"])
        target = batch["ttc_s"]
        loss = self._loss(prediction, batch)
        seconds = self.seconds(prediction)
        metric.update(seconds, target)
        batch_size = len(target)
        if stage != "train":
            self._update_event_metrics(stage, prediction, seconds, batch)
        self.log(
            f"{stage}/loss",
            loss,
            prog_bar=stage == "train",
            batch_size=batch_size,
            on_step=stage == "train",
            on_epoch=True,
        )
        return loss, seconds

    def _update_event_metrics(
        self, stage: str, prediction: torch.Tensor, seconds: torch.Tensor, batch: dict
    ) -> None:
        head, target = self.net.head, batch["ttc_s"]
        if not bool(torch.isfinite(prediction).all()):
            return  # a diverged net: its MAE says so (NaN); these scores would only crash
        event = ~torch.isnan(target)
        observed = batch.get("observed_s", torch.full_like(target, self.horizon_s))
        # Concordance: the predicted time (a time-to-event head's E[min(T, horizon)]) against
        # the true one, censored at what the labels show.
        risk = head.restricted_mean_s(prediction) if head.has_event else seconds
        time_s = torch.where(event, target, observed)
        getattr(self, f"{stage}_concordance").update(risk, time_s, event)
        if head.has_event:
            getattr(self, f"{stage}_events").update(
                head.event_probability(prediction),
                target,
                observed,
                batch["recording"],
                batch["end_frame"],
            )
        if head.has_variance:
            centred = target[event] - self.net.target_mean
            if bool(event.any()):
                self._update_uncertainty(stage, prediction[event], centred)
            # every batch, empty or not, so every DDP rank computes (and syncs) alike
            getattr(self, f"{stage}_scores").update(head.interval_score(prediction[event], centred))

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

    def on_train_batch_start(self, batch: dict, batch_idx: int) -> None:
        # The step's draws depend on where it is in the run, not on what drew before it (the
        # loaders, the sanity check, a restart): a resumed run repeats the uninterrupted one.
        if self._step_seed is None:
            seed = os.environ.get("PL_GLOBAL_SEED")  # seed_everything's; the CLI always sets it
            self._step_seed = int(seed) if seed is not None else int(torch.randint(2**31, ()))
        torch.manual_seed(
            step_seed(self._step_seed, self.current_epoch, batch_idx, self.global_rank)
        )

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        loss = self._step(batch, "train", self.train_metric)[0]
        finite = bool(torch.isfinite(loss))
        if self._trainer is not None and self.trainer.world_size > 1:
            # Every process stops at the same step: one that went on alone would wait for the
            # others in its gradient all-reduce until the process group's timeout.
            everywhere = self.trainer.strategy.reduce_boolean_decision(finite, all=True)
            if finite and not everywhere:
                raise NonFiniteLossError(
                    f"training stopped: the loss is not finite in another process at epoch "
                    f"{self.current_epoch}, step {self.global_step} (this is process "
                    f"{self.global_rank}; the one whose loss it is names its windows)"
                )
        if not finite:
            raise NonFiniteLossError(self._non_finite_message(loss, batch, batch_idx))
        return loss

    def _non_finite_message(self, loss: torch.Tensor, batch: dict, batch_idx: int) -> str:
        datamodule = getattr(self.trainer, "datamodule", None) if self._trainer else None
        names = datamodule.recording_names() if hasattr(datamodule, "recording_names") else None
        windows = [
            f"{names[r] if names is not None else r}@{e}"
            for r, e in zip(batch["recording"].tolist(), batch["end_frame"].tolist())
        ]
        shown = ", ".join(windows[:8]) + (
            f", … ({len(windows)} in all)" if len(windows) > 8 else ""
        )
        return (
            f"training stopped: the loss is {float(loss.detach())} at epoch {self.current_epoch}, "
            f"step {self.global_step} (batch {batch_idx} of the epoch); the batch's windows "
            f"(recording@end frame): {shown}"
        )

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        self._step(batch, "val", self.val_metric)

    def test_step(self, batch: dict, batch_idx: int) -> dict[str, torch.Tensor]:
        _, seconds = self._step(batch, "test", self.test_metric)
        constant = torch.full_like(batch["ttc_s"], self.target_mean).clamp(0.0, self.horizon_s)
        self.test_baseline.update(constant, batch["ttc_s"])
        # Per-window results for callbacks (the test plots); Lightning keeps none of them.
        return {
            "ttc_s_pred": seconds.detach(),
            "ttc_s": batch["ttc_s"],
            "recording": batch["recording"],
            "end_frame": batch["end_frame"],
        }

    @property
    def predict_level(self) -> float:
        """Nominal level of the intervals ``predict`` writes: the calibrated one when fitted."""
        return self.calibrated_level if self.calibrated_level is not None else self.interval_level

    def interval_seconds(self, prediction: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The (calibrated) ``interval_level`` interval in seconds, clamped to the horizon."""
        f = self.forecast(prediction)
        return f.ttc_lo, f.ttc_hi

    def forecast(self, prediction: torch.Tensor) -> Forecast:
        """Seconds, the (calibrated) interval and P(event) of ``prediction``: what predict writes
        and what ``stream`` shows."""
        level = self.predict_level if self.net.head.has_variance else None
        return decode_forecast(
            self.net.head, prediction, self.net.target_mean, level=level, horizon_s=self.horizon_s
        )

    def predict_step(self, batch: dict, batch_idx: int) -> dict[str, torch.Tensor]:
        prediction = self.net(batch["clip"])
        head, forecast = self.net.head, self.forecast(prediction)
        out = {
            "ttc_s_pred": forecast.ttc_s,
            "ttc_s": batch["ttc_s"],
            "recording": batch["recording"],
            "end_frame": batch["end_frame"],
        }
        if "observed_s" in batch:
            out["observed_s"] = batch["observed_s"]
        if head.has_variance:
            out["ttc_s_var"] = head.variance(prediction)
            out["ttc_lo"], out["ttc_hi"] = forecast.ttc_lo, forecast.ttc_hi
        if forecast.p_event is not None:
            out["p_event"] = forecast.p_event
        return out

    def _log_metric(self, stage: str, metric: HorizonMAE) -> dict[str, float]:
        if metric.update_count == 0:  # an epoch without batches: one resumed at its end
            return {"count": 0}
        results = metric.compute()
        metric.reset()
        if results["count"] == 0:
            return results
        self.log(f"{stage}/mae", results["mae"], prog_bar=stage == "val")
        self.log(f"{stage}/std", results["std"])
        if stage != "train":
            for key, value in results.items():
                if key.startswith("mae_") and value == value:  # skip NaN (empty bucket)
                    self.log(f"{stage}/{key}", value)
        return results

    def on_train_epoch_end(self) -> None:
        self._log_metric("train", self.train_metric)

    def _log_event_metrics(self, stage: str) -> dict[str, float]:
        """Concordance, detection and interval calibration of ``stage`` (keys as
        :func:`format_event_table` reads them); validation refits the calibrated level and the
        alarm threshold (not Lightning's two-batch sanity check, nor from non-finite results)."""
        head, out = self.net.head, {}
        metrics = [getattr(self, f"{stage}_concordance")]
        metrics += [getattr(self, f"{stage}_scores")] if head.has_variance else []
        metrics += [getattr(self, f"{stage}_events")] if head.has_event else []
        if self._trainer is not None and self.trainer.sanity_checking:
            for metric in metrics:
                metric.reset()
            return out
        refit = stage == "val"
        concordance = metrics[0]
        if concordance.update_count:
            out["c_index"] = float(concordance.compute())
            self.log(f"{stage}/concordance", out["c_index"])
        if head.has_variance:
            scores = getattr(self, f"{stage}_scores")
            # Validation fits the level (its own coverage there is the target by construction);
            # test reports the coverage at the level validation fitted.
            scores.calibrated_level = None if refit else self.calibrated_level
            if scores.update_count:
                results = scores.compute()
                level = results["calibrated_level"]
                if refit:
                    # No validation targets: no level, rather than another epoch's.
                    self.calibrated_level = float(level) if level == level else None
                    if self.calibrated_level is not None:
                        self.log("val/calibrated_level", self.calibrated_level)
                results["calibrated_level"] = self.calibrated_level  # the one applied
                out.update({f"interval_{k}": v for k, v in results.items() if v is not None})
                if "coverage_calibrated" in results:
                    self.log(f"{stage}/calibrated_coverage", results["coverage_calibrated"])
        if head.has_event:
            events = getattr(self, f"{stage}_events")
            events.threshold = None if refit else self.event_threshold
            if events.update_count:
                results = events.compute()
                if refit:
                    # No validation positives: no threshold, rather than another epoch's.
                    fitted = results["threshold"]
                    self.event_threshold = float(fitted) if fitted == fitted else None
                    self._threshold_given = False
                    if self.event_threshold is not None:
                        self.log("val/event_threshold", self.event_threshold)
                out.update(results)
                for key in ("auroc", "average_precision", "false_alarms_per_min", "recall"):
                    if results[key] == results[key]:  # NaN: a class is missing
                        self.log(f"{stage}/{key}", results[key])
        for metric in metrics:
            metric.reset()
        return out

    def on_validation_epoch_end(self) -> None:
        self._log_metric("val", self.val_metric)
        self._log_uncertainty("val")
        self._log_event_metrics("val")

    def on_test_epoch_end(self) -> None:
        results = self._log_metric("test", self.test_metric)
        uncertainty = self._log_uncertainty("test")
        events = self._log_event_metrics("test")
        baseline = self.test_baseline.compute()
        self.test_baseline.reset()
        if results["count"] == 0:
            return
        self.log("test/baseline_mae", baseline["mae"])
        self.log("test/baseline_std", baseline["std"])
        self.test_results = {
            "model": results,
            "constant_baseline": baseline,
            **uncertainty,
            "events": events,
        }
        table = format_bucket_table(results, self.bucket_edges, baseline)
        if uncertainty:
            table += (
                f"\nuncertainty: NLL {uncertainty['nll']:.3f}, "
                f"{self.interval_level:.0%} interval covers "
                f"{uncertainty['coverage']:.1%} of targets"
            )
        if events:
            recall = f"{self.hparams.target_recall:.0%} recall"
            if self.event_threshold is None:  # nothing validated it: say where it came from
                note = f"no validation threshold saved: chosen on this split for {recall}"
            else:
                note = (
                    "the model's own, model.event_threshold"
                    if self._threshold_given
                    else f"chosen on validation for {recall}"
                )
            table += "\n" + format_event_table(
                events, horizon_s=self.horizon_s, threshold_note=note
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
