"""What a prediction says in the task's units: one decoding for predict, stream and export.

    prediction (B, K) --head--> ttc_s (B,) [+ interval (B,), (B,)] [+ p_event (B,)]

``ttc_s`` and the interval are in seconds, clamped to ``[0, horizon_s]`` (a forecast past the
horizon means "not within it"); the interval exists for heads with a variance, ``p_event`` for
heads that say whether anyone comes near at all.
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor

from ttczoo.models.heads import Head
from ttczoo.task import HORIZON_S

__all__ = ["Forecast", "decode_forecast", "seconds_in_horizon"]

# A level of 1 has no finite interval for the gaussian head; this is the widest finite one.
_MAX_LEVEL = 1.0 - 1e-6


@dataclass(frozen=True)
class Forecast:
    """Decoded forecasts of a batch, each ``(B,)`` (None where the head has no such output).

    Attributes:
        ttc_s: Time to near-collision, seconds in ``[0, horizon_s]``.
        ttc_lo: Lower end of the interval at ``level``, seconds.
        ttc_hi: Upper end, seconds.
        p_event: P(near collision within the horizon).
        level: Nominal level of the interval (None without one).
    """

    ttc_s: Tensor
    ttc_lo: Tensor | None = None
    ttc_hi: Tensor | None = None
    p_event: Tensor | None = None
    level: float | None = None


def seconds_in_horizon(
    head: Head, prediction: Tensor, target_mean: Tensor | float, horizon_s: float = HORIZON_S
) -> Tensor:
    """The head's point estimate in seconds ``(B,)``, clamped to ``[0, horizon_s]``."""
    return (head.seconds(prediction) + target_mean).clamp(0.0, horizon_s)


def decode_forecast(
    head: Head,
    prediction: Tensor,
    target_mean: Tensor | float,
    *,
    level: float | None = 0.9,
    horizon_s: float = HORIZON_S,
) -> Forecast:
    """Decode a net's ``prediction (B, K)`` into seconds, an interval and P(event).

    Args:
        head: The head that made ``prediction``.
        prediction: ``(B, K)``, the net's output.
        target_mean: The mean the targets were centred on (``TTCNet.target_mean``).
        level: Nominal level of the interval (a calibrated one when fitted); None for none.
        horizon_s: Clamp seconds to ``[0, horizon_s]``.
    """
    read_level = min(float(level), _MAX_LEVEL) if head.has_variance and level is not None else None
    seconds, lo, hi, p_event = head.readings(prediction, read_level)
    ttc_s = (seconds + target_mean).clamp(0.0, horizon_s)
    if lo is not None:
        lo = (lo + target_mean).clamp(0.0, horizon_s)
        hi = (hi + target_mean).clamp(0.0, horizon_s)
    return Forecast(ttc_s, lo, hi, p_event, level if lo is not None else None)
