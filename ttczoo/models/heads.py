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

Each head is a class registered under its name; the three share :class:`MLPHead`'s layers.
Heads with ``has_variance = True`` also implement ``variance`` and ``interval``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ttczoo.models.parts import HEADS
from ttczoo.task import HORIZON_S

__all__ = ["BinsHead", "GaussianHead", "Head", "MLPHead", "RegressionHead"]

# A TTC within this fraction of a bin width above a bin's upper edge still counts as that edge
# (float noise: 0.30000001 s is 0.3 s, bin 2).
_EDGE_TOLERANCE = 1e-3


class Head(nn.Module, ABC):
    """Base class for heads.

    Args:
        in_features: Width ``D`` of the fused features.
        num_outputs: Width ``K`` of the prediction.

    Attributes:
        has_variance: True for heads that implement :meth:`variance` and :meth:`interval`.
    """

    has_variance: ClassVar[bool] = False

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
        q = torch.tensor((1.0 + level) / 2.0, dtype=prediction.dtype, device=prediction.device)
        half = torch.special.ndtri(q) * (0.5 * self.log_variance(prediction)).exp()
        mean = prediction[:, 0]
        return mean - half, mean + half


@HEADS.register("bins")
class BinsHead(MLPHead):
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

    has_variance: ClassVar[bool] = True
    target_mean: Tensor
    centres: Tensor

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
        scaled = ttc_s.double() / self.bin_width_s - _EDGE_TOLERANCE
        return (scaled.ceil().long() - 1).clamp(0, self.num_bins - 1)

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

    def variance(self, prediction: Tensor) -> Tensor:
        """``Σ p_k (centres[k] - E)²`` in seconds²."""
        p = self.probabilities(prediction)
        centres = self.centres.to(prediction.dtype)
        mean = p @ centres
        return (p * (centres - mean[:, None]).square()).sum(dim=1)

    def interval(self, prediction: Tensor, level: float = 0.9) -> tuple[Tensor, Tensor]:
        """Bin values at the ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles.

        The closed interval holds at least ``level`` of the predicted probability.
        """
        _check_level(level)
        cdf = self.probabilities(prediction).cumsum(dim=1)
        q = torch.tensor(
            [(1.0 - level) / 2.0, (1.0 + level) / 2.0], dtype=cdf.dtype, device=cdf.device
        )
        idx = torch.searchsorted(cdf, q.expand(cdf.shape[0], 2).contiguous())
        values = self.centres.to(prediction.dtype)[idx.clamp(max=self.num_bins - 1)]
        values = values - self.target_mean.to(prediction.dtype)
        return values[:, 0], values[:, 1]
