"""Time-to-collision error by horizon bucket, as in the paper's Table III.

Sums (count, Σ|e|, Σe²) per bucket are the state, so the metric is exact under DDP (sum-reduced)
and its memory does not grow with the test set.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torchmetrics import Metric

__all__ = ["HorizonMAE", "bucket_label", "format_bucket_table", "whole_second_edges"]


def bucket_label(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g}"


class HorizonMAE(Metric):
    """Mean absolute error of TTC overall and per bucket of the true TTC.

    Args:
        edges: bucket edges in seconds; buckets are ``[e0, e1), …, [e_{k-1}, e_k]`` (last closed).

    ``compute()`` returns ``mae``, ``std`` (of the absolute error), ``count`` and, per bucket,
    ``mae_<lo>-<hi>`` and ``count_<lo>-<hi>``; an empty bucket's MAE is NaN, never 0.
    """

    full_state_update = False
    higher_is_better = False
    is_differentiable = False

    def __init__(self, edges: Sequence[float] = (0, 1, 2, 3, 4, 5, 6), **kwargs) -> None:
        super().__init__(**kwargs)
        edges_t = torch.as_tensor(edges, dtype=torch.float64)
        if edges_t.ndim != 1 or len(edges_t) < 2 or not bool((edges_t[1:] > edges_t[:-1]).all()):
            raise ValueError(f"bucket edges must be increasing, at least two, got {list(edges)}")
        self.edges = [float(e) for e in edges]
        self.register_buffer("_edges", edges_t, persistent=False)
        k = len(self.edges) - 1
        for name, size in (("count", 1), ("abs_sum", 1), ("sq_sum", 1)):
            self.add_state(name, torch.zeros(size, dtype=torch.float64), dist_reduce_fx="sum")
        for name in ("bucket_count", "bucket_abs_sum", "bucket_sq_sum"):
            self.add_state(name, torch.zeros(k, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, pred_s: torch.Tensor, target_s: torch.Tensor) -> None:
        """Add predictions and true TTCs (seconds, same shape; NaN targets are skipped)."""
        pred_s, target_s = pred_s.detach().reshape(-1), target_s.detach().reshape(-1)
        if pred_s.shape != target_s.shape:
            raise ValueError(f"{pred_s.numel()} predictions for {target_s.numel()} targets")
        keep = ~torch.isnan(target_s)
        pred, target = pred_s[keep].double(), target_s[keep].double()
        err = (pred - target).abs()
        self.count += err.numel()
        self.abs_sum += err.sum()
        self.sq_sum += (err**2).sum()
        edges = self._edges.to(target.device)
        bucket = torch.bucketize(target, edges, right=True) - 1
        bucket[target == edges[-1]] = len(self.edges) - 2  # last bucket is closed
        inside = (bucket >= 0) & (bucket < len(self.edges) - 1)
        bucket, err = bucket[inside], err[inside]
        self.bucket_count.index_add_(0, bucket, torch.ones_like(err))
        self.bucket_abs_sum.index_add_(0, bucket, err)
        self.bucket_sq_sum.index_add_(0, bucket, err**2)

    @staticmethod
    def _mean_std(n: torch.Tensor, s: torch.Tensor, s2: torch.Tensor) -> tuple[float, float]:
        if n.item() == 0:
            return float("nan"), float("nan")
        mean = s / n
        var = (s2 / n - mean**2).clamp_min(0)
        return float(mean), float(var.sqrt())

    def compute(self) -> dict[str, float]:
        mae, std = self._mean_std(self.count[0], self.abs_sum[0], self.sq_sum[0])
        out = {"mae": mae, "std": std, "count": float(self.count[0])}
        for k, (lo, hi) in enumerate(zip(self.edges[:-1], self.edges[1:])):
            b_mae, _ = self._mean_std(
                self.bucket_count[k], self.bucket_abs_sum[k], self.bucket_sq_sum[k]
            )
            out[f"mae_{bucket_label(lo, hi)}"] = b_mae
            out[f"count_{bucket_label(lo, hi)}"] = float(self.bucket_count[k])
        return out


def format_bucket_table(
    results: dict[str, float], edges: Sequence[float], baseline: dict[str, float] | None = None
) -> str:
    """A plain-text table like the paper's Table III (bucket, samples, MAE [, baseline MAE])."""
    header = f"{'bucket (s)':>10}  {'samples':>7}  {'MAE (s)':>8}"
    if baseline is not None:
        header += f"  {'const. MAE (s)':>14}"
    lines = [header, "-" * len(header)]
    for lo, hi in zip(edges[:-1], edges[1:]):
        label = bucket_label(lo, hi)
        row = f"{label:>10}  {int(results['count_' + label]):>7}  {results['mae_' + label]:>8.3f}"
        if baseline is not None:
            row += f"  {baseline['mae_' + label]:>14.3f}"
        lines.append(row)
    lines.append("-" * len(header))
    total = f"{'all':>10}  {int(results['count']):>7}  {results['mae']:>8.3f}"
    if baseline is not None:
        total += f"  {baseline['mae']:>14.3f}"
    lines.append(total)
    lines.append(f"MAE ± std: {results['mae']:.3f} ± {results['std']:.3f} s")
    if baseline is not None:
        ratio = results["mae"] / baseline["mae"] if baseline["mae"] > 0 else float("nan")
        lines.append(
            f"constant baseline (training mean): {baseline['mae']:.3f} ± {baseline['std']:.3f} s"
            f"   model / baseline = {ratio:.2f}"
        )
    return "\n".join(lines)


def whole_second_edges(horizon_s: float) -> list[float]:
    """Bucket edges at whole seconds up to the horizon: 0, 1, ..., 6 for 6 s (the paper's)."""
    return [float(e) for e in range(0, math.ceil(horizon_s) + 1)]
