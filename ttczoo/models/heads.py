"""Heads: a fused feature vector -> a prediction, with its loss and its reading in seconds.

    (B, D) -> prediction (B, K),  K = ``num_outputs``

Targets and ``seconds`` are *centred* seconds (``ttc_s`` minus the training mean); TTCNet adds
the mean back. ``regression`` is the head of Manglik et al. (IROS 2019): ReLU -> Linear(D, 2048)
-> ReLU -> Dropout(0.5) -> Linear(2048, 1), trained with MSE; its ``layers.1`` / ``layers.4``
mirror the paper checkpoint's ``final_layer.1`` / ``final_layer.4``. The other heads keep that
layout and change the output and the loss:

- ``gaussian``: ``(mean, log-variance)``, Gaussian negative log-likelihood; the paper's proposed
  future work, a forecast that says how sure it is (``variance``, ``interval``).
- ``bins``: logits over ``num_bins`` TTC bins of ``bin_width_s`` (the paper's discussed
  classification alternative), cross-entropy; ``seconds`` is the expected value.
- ``hazard``: logits of a discrete-time hazard per 0.1 s step (time-to-event survival), trained
  by the censored likelihood, so windows without a near collision train it too; it also says how
  likely a near collision within the horizon is (``event_probability``).

Each head is a class registered under its name; the four share :class:`MLPHead`'s layers, and
``bins`` and ``hazard`` :class:`StepDistributionHead`'s readings of a distribution over steps.
Heads with ``has_variance = True`` also implement ``variance``, ``interval`` and
``interval_score``; heads with ``has_event = True`` implement ``event_probability``, and heads
with ``censored = True`` take ``loss(prediction, target, observed_s)`` with NaN targets.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import ClassVar, Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ttczoo.models.parts import HEADS
from ttczoo.task import HORIZON_S

__all__ = [
    "BinsHead",
    "GaussianHead",
    "HazardHead",
    "Head",
    "MLPHead",
    "RegressionHead",
    "StepDistributionHead",
]

# A TTC within this fraction of a bin width above a bin's upper edge still counts as that edge
# (float noise: 0.30000001 s is 0.3 s, bin 2).
_EDGE_TOLERANCE = 1e-3


def _bin_index(ttc_s: Tensor, width_s: float, num_bins: int) -> Tensor:
    """Index (long, same shape) of the bin ``(k w, (k+1) w]`` holding each TTC in seconds.

    Values outside ``(0, num_bins w]`` clamp to the first/last bin; a TTC within
    ``_EDGE_TOLERANCE`` of a width above an upper edge counts as that edge.
    """
    scaled = ttc_s.double() / width_s - _EDGE_TOLERANCE
    return (scaled.ceil().long() - 1).clamp(0, num_bins - 1)


def _quantile_index(cdf: Tensor, probs: Tensor) -> Tensor:
    """Index ``(B, Q)`` of the first bin whose ``cdf (B, K)`` reaches each of ``probs (Q,)``."""
    idx = torch.searchsorted(cdf, probs.expand(cdf.shape[0], probs.numel()).contiguous())
    return idx.clamp(max=cdf.shape[1] - 1)  # float noise: a cdf ending just under 1


def _central_quantile_index(cdf: Tensor, level: float) -> Tensor:
    """Indices ``(B, 2)`` at the ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles."""
    _check_level(level)
    q = torch.tensor([(1.0 - level) / 2.0, (1.0 + level) / 2.0], dtype=cdf.dtype, device=cdf.device)
    return _quantile_index(cdf, q)


def _discrete_interval_score(cdf: Tensor, index: Tensor) -> Tensor:
    """Smallest level whose quantile interval (see ``_central_quantile_index``) holds ``index``.

    Args:
        cdf: ``(B, K)`` cumulative probabilities over the bins.
        index: ``(B,)`` long, the bin of each target.

    The interval at level ``l`` holds bin ``b`` iff ``cdf[b] >= (1 - l) / 2`` (its lower end is
    the first bin reaching that) and ``cdf[b-1] < (1 + l) / 2`` (no earlier bin reaches the
    upper quantile; ``cdf[-1] = 0``). The score is the infimum of those levels,
    ``max(1 - 2 cdf[b], 2 cdf[b-1] - 1)`` clamped to ``[0, 1]``: every level above it holds the
    target. Tie convention: the lower-end rule is inclusive and the upper-end rule strict, so the
    level equal to the score holds the target too unless the score comes from the upper end
    (``2 cdf[b-1] - 1 >= 1 - 2 cdf[b]``, a target above the predicted mass).
    """
    previous = torch.cat((torch.zeros_like(cdf[:, :1]), cdf[:, :-1]), dim=1)
    at = cdf.gather(1, index[:, None])[:, 0]
    before = previous.gather(1, index[:, None])[:, 0]
    return torch.maximum(1.0 - 2.0 * at, 2.0 * before - 1.0).clamp(0.0, 1.0)


class Head(nn.Module, ABC):
    """Base class for heads.

    Args:
        in_features: Width ``D`` of the fused features.
        num_outputs: Width ``K`` of the prediction.

    Attributes:
        has_variance: True for heads that implement :meth:`variance`, :meth:`interval` and
            :meth:`interval_score`.
        has_event: True for heads that give P(near collision within the horizon),
            :meth:`event_probability`.
        censored: True for heads also trained on windows without a near collision in their
            horizon (event-free or censored windows: NaN targets, ``loss(..., observed_s)``).
    """

    has_variance: ClassVar[bool] = False
    has_event: ClassVar[bool] = False
    censored: ClassVar[bool] = False

    def __init__(self, in_features: int, *, num_outputs: int) -> None:
        super().__init__()
        self.in_features = in_features
        self.num_outputs = num_outputs

    @abstractmethod
    def forward(self, features: Tensor) -> Tensor:
        """``(B, D) -> (B, K)``."""

    @abstractmethod
    def loss(self, prediction: Tensor, target: Tensor) -> Tensor:
        """Scalar training loss for ``prediction (B, K)`` and centred ``target (B,)`` seconds."""

    @abstractmethod
    def seconds(self, prediction: Tensor) -> Tensor:
        """Point estimate ``(B,)`` in centred seconds."""

    # A capability, not a stub: heads without a variance refuse these calls (has_variance False).

    def variance(self, prediction: Tensor) -> Tensor:
        """Predictive variance ``(B,)`` in seconds², for heads with ``has_variance``."""
        raise NotImplementedError(
            f"{type(self).__name__} predicts no variance (has_variance is False); "
            "use a head such as 'gaussian' or 'bins'"
        )

    def interval(self, prediction: Tensor, level: float = 0.9) -> tuple[Tensor, Tensor]:
        """Central ``level`` interval ``(lo, hi)``, each ``(B,)`` in centred seconds."""
        raise NotImplementedError(
            f"{type(self).__name__} predicts no interval (has_variance is False); "
            "use a head such as 'gaussian' or 'bins'"
        )

    def interval_score(self, prediction: Tensor, target: Tensor) -> Tensor:
        """Smallest level ``(B,)`` in [0, 1] whose :meth:`interval` holds the centred ``target``.

        A conformity score: a level calibrated on validation data is a quantile of these.

        Args:
            prediction: ``(B, K)``.
            target: ``(B,)`` centred seconds.
        """
        raise NotImplementedError(
            f"{type(self).__name__} predicts no interval (has_variance is False); "
            "use a head such as 'gaussian' or 'bins'"
        )

    def event_probability(self, prediction: Tensor) -> Tensor:
        """P(near collision within the horizon) ``(B,)``, for heads with ``has_event``."""
        raise NotImplementedError(
            f"{type(self).__name__} predicts no event probability (has_event is False); "
            "use the 'hazard' head"
        )

    def readings(
        self, prediction: Tensor, level: float | None = None
    ) -> tuple[Tensor, Tensor | None, Tensor | None, Tensor | None]:
        """Every reading of ``prediction`` at once: ``(seconds, lo, hi, p_event)``, each ``(B,)``.

        The point estimate and interval (``level``; None, or a head without a variance: no
        interval) in centred seconds, and P(event) for heads with ``has_event`` (else None):
        the values of :meth:`seconds`, :meth:`interval` and :meth:`event_probability`. A head
        may read them in one pass (a stream decodes one per frame).
        """
        lo = hi = None
        if self.has_variance and level is not None:
            lo, hi = self.interval(prediction, level)
        p_event = self.event_probability(prediction) if self.has_event else None
        return self.seconds(prediction), lo, hi, p_event

    def check_input(self, features: Tensor) -> None:
        """Raise a readable error unless ``features`` is ``(B, in_features)``."""
        if features.ndim != 2 or features.shape[1] != self.in_features:
            raise ValueError(
                f"{type(self).__name__} expects features (B, {self.in_features}), got shape "
                f"{tuple(features.shape)}"
            )

    @staticmethod
    def check_target(prediction: Tensor, target: Tensor) -> Tensor:
        """``target`` as ``(B,)`` in the prediction's dtype; raises unless one per sample."""
        if target.numel() != prediction.shape[0]:
            raise ValueError(
                f"expected one target per sample ({prediction.shape[0]}), got shape "
                f"{tuple(target.shape)}"
            )
        return target.reshape(-1).to(prediction.dtype)


class MLPHead(Head):
    """A head on the paper's layout, ``layers``: ReLU -> Linear -> ReLU -> Dropout -> Linear.

    ``forward`` maps ``(B, in_features)`` through ``layers`` to ``(B, num_outputs)``.

    Args:
        in_features: Width ``D`` of the fused features.
        num_outputs: Width ``K`` of the prediction.
        hidden_features: Width of the hidden layer.
        dropout: Dropout probability before the output layer.
    """

    def __init__(
        self, in_features: int, *, num_outputs: int, hidden_features: int, dropout: float
    ) -> None:
        super().__init__(in_features, num_outputs=num_outputs)
        self.layers = nn.Sequential(
            nn.ReLU(),  # the concat fuser's conv output is not activated
            nn.Linear(in_features, hidden_features),
            nn.ReLU(),
            nn.Dropout(dropout),
            nn.Linear(hidden_features, num_outputs),
        )

    def forward(self, features: Tensor) -> Tensor:
        """``(B, D) -> (B, K)``."""
        self.check_input(features)
        return self.layers(features)


def _check_level(level: float) -> None:
    if not 0.0 < level < 1.0:
        raise ValueError(f"interval level must be in (0, 1), got {level}")


@HEADS.register("regression")
class RegressionHead(MLPHead):
    """Direct regression of centred seconds with an MSE loss: Manglik et al.'s head.

    Args:
        in_features: Width of the fused features (4704 for the paper's fuser).
        hidden_features: Width of the hidden layer.
        dropout: Dropout probability before the output layer.
    """

    def __init__(self, in_features: int, *, hidden_features: int = 2048, dropout: float = 0.5):
        super().__init__(
            in_features, num_outputs=1, hidden_features=hidden_features, dropout=dropout
        )

    def loss(self, prediction: Tensor, target: Tensor) -> Tensor:
        return F.mse_loss(prediction[:, 0], self.check_target(prediction, target))

    def seconds(self, prediction: Tensor) -> Tensor:
        return prediction[:, 0]


@HEADS.register("gaussian")
class GaussianHead(MLPHead):
    """A normal distribution (mean and variance) over centred seconds, trained by Gaussian NLL.

    The prediction is ``(B, 2)`` = ``(mean, log-variance)``; the log-variance is clamped to
    ``[min_log_variance, max_log_variance]`` (std 0.007 s .. 20 s) in ``forward`` and in every
    reading, which keeps the NLL finite early in training.

    Args:
        in_features: Width of the fused features.
        hidden_features: Width of the hidden layer.
        dropout: Dropout probability before the output layer.
    """

    has_variance: ClassVar[bool] = True
    min_log_variance: ClassVar[float] = -10.0
    max_log_variance: ClassVar[float] = 6.0

    def __init__(self, in_features: int, *, hidden_features: int = 2048, dropout: float = 0.5):
        super().__init__(
            in_features, num_outputs=2, hidden_features=hidden_features, dropout=dropout
        )

    def forward(self, features: Tensor) -> Tensor:
        """``(B, D) -> (B, 2)``: mean and clamped log-variance."""
        out = super().forward(features)
        return torch.stack((out[:, 0], self.log_variance(out)), dim=1)

    def log_variance(self, prediction: Tensor) -> Tensor:
        """Clamped log-variance ``(B,)``."""
        return prediction[:, 1].clamp(self.min_log_variance, self.max_log_variance)

    def loss(self, prediction: Tensor, target: Tensor) -> Tensor:
        """Mean of ``0.5 * (log var + (target - mean)² / var + log 2π)`` over the batch."""
        target = self.check_target(prediction, target)
        variance = self.log_variance(prediction).exp()
        return F.gaussian_nll_loss(prediction[:, 0], target, variance, full=True)

    def seconds(self, prediction: Tensor) -> Tensor:
        return prediction[:, 0]

    def variance(self, prediction: Tensor) -> Tensor:
        return self.log_variance(prediction).exp()

    def interval(self, prediction: Tensor, level: float = 0.9) -> tuple[Tensor, Tensor]:
        """``mean ± z σ`` with ``z`` the normal ``(1 + level) / 2`` quantile."""
        _check_level(level)
        # ndtri has no half-precision CPU kernel: the quantile in float32 at least (a 0-d
        # tensor, so the product keeps the prediction's dtype).
        dtype = torch.promote_types(prediction.dtype, torch.float32)
        q = torch.tensor((1.0 + level) / 2.0, dtype=dtype, device=prediction.device)
        half = torch.special.ndtri(q) * (0.5 * self.log_variance(prediction)).exp()
        mean = prediction[:, 0]
        return mean - half, mean + half

    def interval_score(self, prediction: Tensor, target: Tensor) -> Tensor:
        """``2 Φ(|target - mean| / σ) - 1 = erf(|target - mean| / (σ √2))``."""
        target = self.check_target(prediction, target)
        sigma = (0.5 * self.log_variance(prediction)).exp()
        return torch.erf((target - prediction[:, 0]).abs() / (sigma * math.sqrt(2.0)))


class StepDistributionHead(MLPHead):
    """A head whose reading is a distribution over step values ``centres`` (seconds, the
    upper edge of each step): ``bins`` and ``hazard`` share its variance, interval and interval
    score; a subclass says which distribution (:meth:`step_probabilities`) and which step a TTC
    falls in (:meth:`step_of`)."""

    has_variance: ClassVar[bool] = True
    target_mean: Tensor
    centres: Tensor

    @abstractmethod
    def step_probabilities(self, prediction: Tensor) -> Tensor:
        """``(B, K)`` probabilities over the steps, rows summing to 1, that the readings use."""

    @abstractmethod
    def step_of(self, ttc_s: Tensor) -> Tensor:
        """0-based step (long, same shape) of TTCs in absolute seconds."""

    def variance(self, prediction: Tensor) -> Tensor:
        """``Σ p_k (centres[k] - E)²`` in seconds²."""
        p = self.step_probabilities(prediction)
        centres = self.centres.to(prediction.dtype)
        mean = p @ centres
        return (p * (centres - mean[:, None]).square()).sum(dim=1)

    def interval(self, prediction: Tensor, level: float = 0.9) -> tuple[Tensor, Tensor]:
        """Step values at the ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles (the first
        step whose cdf reaches each); the closed interval holds at least ``level``."""
        idx = _central_quantile_index(self.step_probabilities(prediction).cumsum(dim=1), level)
        values = self.centres.to(prediction.dtype)[idx]
        values = values - self.target_mean.to(prediction.dtype)
        return values[:, 0], values[:, 1]

    def interval_score(self, prediction: Tensor, target: Tensor) -> Tensor:
        """The smallest level whose :meth:`interval` holds the target's step; NaN for NaN targets.

        From the cdf at the target's step ``b``: ``max(1 - 2 cdf[b], 2 cdf[b-1] - 1)`` in [0, 1];
        every level above it holds the target, the level equal to it does unless the target
        lies above the predicted mass (the interval's upper end is the first step reaching
        ``(1 + level) / 2``).
        """
        target = self.check_target(prediction, target)
        known = ~target.isnan()
        ttc = torch.where(known, target, 0.0).double() + self.target_mean.double()
        cdf = self.step_probabilities(prediction).cumsum(dim=1)
        score = _discrete_interval_score(cdf, self.step_of(ttc))
        return torch.where(known, score, torch.nan)


@HEADS.register("bins")
class BinsHead(StepDistributionHead):
    """Classification of TTC into ``num_bins`` bins of ``bin_width_s`` seconds.

    Bin ``k`` holds ``ttc_s`` in ``(k w, (k+1) w]`` (TTC = 0.1 s -> bin 0, 6.0 s -> bin 59 by
    default; values outside clamp to the first/last bin). TTCs are exact multiples of ``w``, so a
    bin's value is its upper edge, ``centres[k] = (k+1) w``: a one-hot distribution reads as the
    TTC itself. ``forward`` gives ``(B, num_bins)`` logits; ``seconds`` reads them as an expected
    value, ``Σ p_k centres[k]`` minus ``target_mean``.

    Targets arrive centred, so the head needs the training mean: ``create_model`` wires its own
    ``target_mean`` here. It is a persistent buffer, like TTCNet's ``target_mean``, so one
    ``TTCNet.load_state_dict`` restores both (``target_mean`` and ``head.target_mean``).

    Args:
        in_features: Width of the fused features.
        num_bins: Number of bins (``num_bins * bin_width_s`` is the horizon); None: enough to
            cover ``horizon_s``.
        bin_width_s: Bin width in seconds (1 / fps).
        horizon_s: The longest TTC (wired by ``create_model`` from the data's horizon).
        label_smoothing: Cross-entropy label smoothing.
        hidden_features: Width of the hidden layer.
        dropout: Dropout probability before the output layer.
        target_mean: Training mean of ``ttc_s`` (wired by ``create_model``).
    """

    def __init__(
        self,
        in_features: int,
        *,
        num_bins: int | None = None,
        bin_width_s: float = 0.1,
        label_smoothing: float = 0.0,
        hidden_features: int = 2048,
        dropout: float = 0.5,
        target_mean: float = 0.0,
        horizon_s: float = HORIZON_S,
    ) -> None:
        if num_bins is None and bin_width_s > 0:
            num_bins = max(2, round(float(horizon_s) / bin_width_s))
        if num_bins is None or num_bins < 2 or not bin_width_s > 0:
            raise ValueError(
                f"BinsHead needs num_bins >= 2 and bin_width_s > 0, got num_bins={num_bins}, "
                f"bin_width_s={bin_width_s}"
            )
        if not 0.0 <= label_smoothing < 1.0:
            raise ValueError(f"label_smoothing must be in [0, 1), got {label_smoothing}")
        super().__init__(
            in_features, num_outputs=num_bins, hidden_features=hidden_features, dropout=dropout
        )
        self.num_bins = num_bins
        self.bin_width_s = float(bin_width_s)
        self.label_smoothing = float(label_smoothing)
        self.register_buffer(
            "target_mean", torch.tensor(float(target_mean), dtype=torch.float32), persistent=True
        )
        centres = (torch.arange(num_bins, dtype=torch.float64) + 1) * self.bin_width_s
        self.register_buffer("centres", centres.float(), persistent=False)

    def bin_of(self, ttc_s: Tensor) -> Tensor:
        """Bin index (long, same shape) of TTCs in absolute seconds."""
        return _bin_index(ttc_s, self.bin_width_s, self.num_bins)

    def loss(self, prediction: Tensor, target: Tensor) -> Tensor:
        """Cross-entropy against the bin of ``target + target_mean``."""
        target = self.check_target(prediction, target)
        labels = self.bin_of(target.double() + self.target_mean.double())
        return F.cross_entropy(prediction, labels, label_smoothing=self.label_smoothing)

    def probabilities(self, prediction: Tensor) -> Tensor:
        """Bin probabilities ``(B, num_bins)`` (softmax of the logits)."""
        return prediction.softmax(dim=1)

    def seconds(self, prediction: Tensor) -> Tensor:
        """Expected TTC ``Σ p_k centres[k]`` in centred seconds."""
        expected = self.probabilities(prediction) @ self.centres.to(prediction.dtype)
        return expected - self.target_mean.to(prediction.dtype)

    def step_probabilities(self, prediction: Tensor) -> Tensor:
        return self.probabilities(prediction)

    def step_of(self, ttc_s: Tensor) -> Tensor:
        return self.bin_of(ttc_s)


@HEADS.register("hazard")
class HazardHead(StepDistributionHead):
    """Discrete-time survival: a hazard per step of ``step_s``, trained by censored likelihood.

    Step ``k`` (1-based) is TTC ``k w`` (``w = step_s``; a TTC in ``((k-1) w, k w]`` is step
    ``k``, by :class:`BinsHead`'s rule). ``forward`` gives ``(B, num_steps)`` logits ``z_k`` of
    the hazard ``h_k = sigmoid(z_k) = P(event at k | none before k)``; survival
    ``S_k = Π_{j<=k} (1 - h_j)``, ``P(T = k) = h_k S_{k-1}``, and ``S_K`` is the probability of
    no near collision within the horizon ("beyond the horizon"). The loss is the negative
    log-likelihood of censored data: an event at ``k`` scores ``h_k S_{k-1}``, a window whose
    labels cover ``m`` steps without an event ``S_m`` (``m = K``: an event-free window). So it
    trains on windows without a near collision too (``censored``), and it says how likely one is
    (``event_probability = 1 - S_K``).

    ``seconds``, ``variance``, ``interval`` and ``interval_score`` read the distribution of TTC
    *given* an event within the horizon, ``P(T = k) / (1 - S_K)``, in centred seconds: the
    conditional median (MAE-optimal) or mean. ``restricted_mean_s`` is ``E[min(T, horizon)]``,
    one risk score for all windows (smaller: sooner). Like :class:`BinsHead` it works in
    absolute seconds and holds its own ``target_mean`` buffer, wired by ``create_model``.

    Args:
        in_features: Width of the fused features.
        num_steps: Number of steps ``K``; None: ``round(horizon_s / step_s)``.
        step_s: Step width in seconds (1 / fps).
        horizon_s: The longest TTC (wired by ``create_model`` from the data's horizon).
        point: The reading of ``seconds``: the conditional ``"median"`` or ``"mean"``.
        hidden_features: Width of the hidden layer.
        dropout: Dropout probability before the output layer.
        target_mean: Training mean of ``ttc_s`` (wired by ``create_model``).
    """

    has_event: ClassVar[bool] = True
    censored: ClassVar[bool] = True
    points: ClassVar[tuple[str, ...]] = ("median", "mean")

    def __init__(
        self,
        in_features: int,
        *,
        num_steps: int | None = None,
        step_s: float = 0.1,
        horizon_s: float = HORIZON_S,
        point: Literal["median", "mean"] = "median",
        hidden_features: int = 2048,
        dropout: float = 0.5,
        target_mean: float = 0.0,
    ) -> None:
        if num_steps is None and step_s > 0:
            num_steps = round(float(horizon_s) / step_s)
        if num_steps is None or num_steps < 1 or not step_s > 0:
            raise ValueError(
                f"HazardHead needs num_steps >= 1 and step_s > 0, got num_steps={num_steps}, "
                f"step_s={step_s} (horizon_s={horizon_s})"
            )
        if point not in self.points:
            raise ValueError(f"point must be one of {self.points}, got {point!r}")
        super().__init__(
            in_features, num_outputs=num_steps, hidden_features=hidden_features, dropout=dropout
        )
        self.num_steps = num_steps
        self.step_s = float(step_s)
        self.point = point
        self.register_buffer(
            "target_mean", torch.tensor(float(target_mean), dtype=torch.float32), persistent=True
        )
        centres = (torch.arange(num_steps, dtype=torch.float64) + 1) * self.step_s
        self.register_buffer("centres", centres.float(), persistent=False)

    @property
    def horizon_s(self) -> float:
        """The seconds the steps cover, ``num_steps * step_s``."""
        return self.num_steps * self.step_s

    def step_index(self, ttc_s: Tensor) -> Tensor:
        """0-based step index (long, same shape; step ``k`` is index ``k - 1``) of absolute TTCs."""
        return _bin_index(ttc_s, self.step_s, self.num_steps)

    @staticmethod
    def _logits(prediction: Tensor) -> Tensor:
        # Products of many (1 - h) are cumulative sums of logs: no half precision there.
        return prediction.to(torch.promote_types(prediction.dtype, torch.float32))

    def loss(self, prediction: Tensor, target: Tensor, observed_s: Tensor | None = None) -> Tensor:
        """Mean negative log-likelihood of censored TTCs.

        Args:
            prediction: ``(B, K)`` hazard logits.
            target: ``(B,)`` centred seconds, NaN for a window without a near collision within
                the seconds its labels cover.
            observed_s: ``(B,)`` absolute seconds of future each window's labels cover (at most
                the horizon; fewer near the end of a recording), read for NaN targets only:
                ``floor(observed_s / step_s)`` whole steps, clamped to ``[0, K]``, without an event.
                None: every target must be an event.
        """
        target = self.check_target(prediction, target)
        z = self._logits(prediction)
        event = ~target.isnan()
        if observed_s is None:
            missing = int((~event).sum())
            if missing:
                raise ValueError(
                    f"{missing} of {target.numel()} targets are NaN (no near collision observed); "
                    "the hazard head needs observed_s, the seconds of future each window's "
                    "labels cover, to score them"
                )
            survived = torch.zeros_like(target, dtype=torch.long)
        else:
            if observed_s.numel() != prediction.shape[0]:
                raise ValueError(
                    f"expected one observed_s per sample ({prediction.shape[0]}), got shape "
                    f"{tuple(observed_s.shape)}"
                )
            observed = observed_s.reshape(-1).to(device=z.device, dtype=torch.float64)
            if bool((~event & observed.isnan()).any()):
                raise ValueError("observed_s is NaN for a window whose target is NaN")
            # Whole steps seen only (to 1 % of a step: float noise): survival past a step the
            # labels do not reach is unknown.
            seen = (observed / self.step_s + 1e-2).floor().nan_to_num(0.0).clamp(0, self.num_steps)
            survived = seen.long()
        index = self.step_index(torch.where(event, target, 0.0).double() + self.target_mean)
        # Steps survived: those before the event's step, or all the observed ones.
        survived = torch.where(event, index, survived)
        steps = torch.arange(self.num_steps, device=z.device)
        log_survive = torch.where(steps < survived[:, None], F.logsigmoid(-z), 0.0).sum(dim=1)
        log_event = F.logsigmoid(z).gather(1, index[:, None])[:, 0]
        return -(log_survive + torch.where(event, log_event, 0.0)).mean()

    def _log_survival(self, prediction: Tensor) -> tuple[Tensor, Tensor]:
        """``(log S_{k-1}, log S_k)`` for ``k = 1..K``, each ``(B, K)``."""
        log_s = F.logsigmoid(-self._logits(prediction)).cumsum(dim=1)
        before = torch.cat((torch.zeros_like(log_s[:, :1]), log_s[:, :-1]), dim=1)
        return before, log_s

    def _log_pmf(self, prediction: Tensor) -> tuple[Tensor, Tensor]:
        """``log P(T = k) = log h_k + log S_{k-1}`` and ``log S_k``, each ``(B, K)``."""
        before, log_s = self._log_survival(prediction)
        return F.logsigmoid(self._logits(prediction)) + before, log_s

    def probabilities(self, prediction: Tensor) -> Tensor:
        """``P(T = k) = h_k S_{k-1}``, ``(B, K)``; the rows sum to ``1 - S_K``."""
        return self._log_pmf(prediction)[0].exp().to(prediction.dtype)

    def survival(self, prediction: Tensor) -> Tensor:
        """``S_k = P(T > k)`` for ``k = 1..K``, ``(B, K)``."""
        return self._log_survival(prediction)[1].exp().to(prediction.dtype)

    def event_probability(self, prediction: Tensor) -> Tensor:
        """``1 - S_K``: P(near collision within the horizon), ``(B,)``."""
        return -torch.expm1(self._log_survival(prediction)[1][:, -1]).to(prediction.dtype)

    def conditional_probabilities(self, prediction: Tensor) -> Tensor:
        """``P(T = k | T <= K) = P(T = k) / (1 - S_K)``, ``(B, K)``, rows summing to 1.

        A softmax of ``log P(T = k)``, so never NaN: as ``1 - S_K -> 0`` it tends to the
        hazards' proportions (uniform for equal ones), not to 0 / 0.
        """
        return self._conditional_and_survival(prediction)[0]

    def _conditional_and_survival(self, prediction: Tensor) -> tuple[Tensor, Tensor]:
        """:meth:`conditional_probabilities` and ``log S_k`` ``(B, K)``, from one pass."""
        log_pmf, log_s = self._log_pmf(prediction)
        log_pmf = log_pmf.clamp_min(torch.finfo(log_pmf.dtype).min)  # all -inf: uniform
        return log_pmf.softmax(dim=1).to(prediction.dtype), log_s

    def seconds(self, prediction: Tensor) -> Tensor:
        """Conditional median (the first step whose cdf reaches 0.5) or mean, centred seconds."""
        return self.readings(prediction)[0]

    def readings(
        self, prediction: Tensor, level: float | None = None
    ) -> tuple[Tensor, Tensor | None, Tensor | None, Tensor]:
        """:meth:`seconds`, :meth:`interval` (None without a ``level``) and
        :meth:`event_probability` from one pass over the hazards: the conditional distribution,
        its cdf and one search for the median and both interval ends."""
        p, log_s = self._conditional_and_survival(prediction)
        centres = self.centres.to(prediction.dtype)
        target_mean = self.target_mean.to(prediction.dtype)
        quantiles = [0.5] if self.point == "median" else []
        if level is not None:
            _check_level(level)
            quantiles += [(1.0 - level) / 2.0, (1.0 + level) / 2.0]
        values = None
        if quantiles:
            q = torch.tensor(quantiles, dtype=p.dtype, device=p.device)
            values = centres[_quantile_index(p.cumsum(dim=1), q)] - target_mean
        point = values[:, 0] if self.point == "median" else p @ centres - target_mean
        lo = hi = None
        if level is not None:
            lo, hi = values[:, -2], values[:, -1]
        p_event = -torch.expm1(log_s[:, -1]).to(prediction.dtype)
        return point, lo, hi, p_event

    def step_probabilities(self, prediction: Tensor) -> Tensor:
        """The distribution given an event within the horizon (:meth:`conditional_probabilities`):
        the variance, interval and interval score read it; event-free windows have no TTC."""
        return self.conditional_probabilities(prediction)

    def step_of(self, ttc_s: Tensor) -> Tensor:
        return self.step_index(ttc_s)

    def restricted_mean_s(self, prediction: Tensor) -> Tensor:
        """``E[min(T, horizon)] = Σ_{k=0}^{K-1} S_k w`` (``S_0 = 1``), ``(B,)`` absolute seconds.

        A risk score over all windows, event-free ones included (smaller: sooner).
        """
        before, _ = self._log_survival(prediction)
        return (before.exp().sum(dim=1) * self.step_s).to(prediction.dtype)
