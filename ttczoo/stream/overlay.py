"""The forecast drawn on the frame, like the paper's demo video.

    ┌──────────────────────────────┐
    │ TTC 2.3 s                     │   the number, coloured like the bar
    │ 90% 1.8-3.1 s   P(near) 0.72  │   the interval and P(near collision)
    │                               │
    │               model  41 fps   │
    │ ████████████░░░░░░░░░░░░░░░░░ │   the bar fills as the TTC shrinks:
    └──────────────────────────────┘   green, amber under 3 s, red under 1 s

"clear" replaces the number when P(near collision) is below the alarm threshold; frames before
the window is full say "warming up k/N".
"""

from __future__ import annotations

import cv2
import numpy as np

from ttczoo.stream.predictor import FrameForecast
from ttczoo.task import HORIZON_S

__all__ = ["AMBER_S", "RED_S", "OverlayStyle", "draw_overlay", "urgency_colour"]

#: Below these TTCs the bar turns amber, then red (seconds).
AMBER_S = 3.0
RED_S = 1.0
# BGR, as OpenCV draws.
_GREEN, _AMBER, _RED = (80, 200, 60), (0, 180, 255), (40, 40, 230)
_WHITE, _GREY = (255, 255, 255), (170, 170, 170)
_FONT = cv2.FONT_HERSHEY_SIMPLEX


class OverlayStyle:
    """What the overlay shows besides the forecast: the model's name, the alarm threshold."""

    def __init__(
        self,
        model_name: str,
        *,
        event_threshold: float | None = None,
        level: float | None = None,
        horizon_s: float = HORIZON_S,
    ) -> None:
        self.model_name, self.event_threshold = model_name, event_threshold
        self.level, self.horizon_s = level, horizon_s


def urgency_colour(ttc_s: float) -> tuple[int, int, int]:
    """BGR colour of a TTC: red under 1 s, amber under 3 s, green otherwise."""
    if ttc_s < RED_S:
        return _RED
    return _AMBER if ttc_s < AMBER_S else _GREEN


def is_clear(forecast: FrameForecast, threshold: float | None) -> bool:
    """True when the head says nobody is coming: P(near collision) below the threshold."""
    if forecast.p_event is None:
        return False
    return forecast.p_event < (threshold if threshold is not None else 0.5)


def _text(image, text, origin, scale, colour, thickness):
    # A dark outline keeps the text readable on any background.
    cv2.putText(image, text, origin, _FONT, scale, (0, 0, 0), thickness + 2, cv2.LINE_AA)
    cv2.putText(image, text, origin, _FONT, scale, colour, thickness, cv2.LINE_AA)


def draw_overlay(
    frame_bgr: np.ndarray,
    forecast: FrameForecast | None,
    style: OverlayStyle,
    *,
    fps: float | None = None,
    held: tuple[int, int] | None = None,
) -> np.ndarray:
    """A copy of ``frame_bgr`` ``(H, W, 3)`` with the forecast drawn on it.

    Args:
        frame_bgr: The source frame, BGR uint8.
        forecast: The latest forecast; None before the window is full.
        style: Model name, alarm threshold, the coverage the interval aims at, horizon.
        fps: Forecasts per second to show (None: not shown).
        held: ``(frames held, frames needed)`` while warming up.
    """
    image = frame_bgr.copy()
    h, w = image.shape[:2]
    scale = max(h, 240) / 480.0  # text and bar sizes follow the frame's height
    pad = int(10 * scale)
    big, small = 1.1 * scale, 0.55 * scale
    thick_big, thick_small = max(1, int(round(2 * scale))), max(1, int(round(scale)))
    panel_h = int(80 * scale)
    bar_h = max(4, int(16 * scale))

    # Darken the top band and the bar's track so the text and bar read on bright scenes.
    top = image[:panel_h]
    top[:] = (top * 0.45).astype(np.uint8)
    y_bar = h - pad - bar_h
    track = image[y_bar : y_bar + bar_h, pad : w - pad]
    track[:] = (track * 0.35).astype(np.uint8)

    # The model and rate sit above the bar, right-aligned, clear of the headline on any width.
    name = f"{style.model_name}" + (f"  {fps:.0f} fps" if fps is not None else "")
    (tw, th), _ = cv2.getTextSize(name, _FONT, small * 0.9, thick_small)
    y_name = y_bar - max(2, bar_h // 3) - pad // 2
    _text(image, name, (max(pad, w - pad - tw), y_name), small * 0.9, _GREY, thick_small)

    if forecast is None:
        label = "warming up" + (f" {held[0]}/{held[1]}" if held else "")
        _text(image, label, (pad, int(42 * scale)), big * 0.8, _GREY, thick_big)
        return image

    clear = is_clear(forecast, style.event_threshold)
    colour = _GREEN if clear else urgency_colour(forecast.ttc_s)
    headline = "clear" if clear else f"TTC {forecast.ttc_s:.1f} s"
    _text(image, headline, (pad, int(42 * scale)), big, colour, thick_big)
    details = []
    if forecast.ttc_lo is not None and forecast.ttc_hi is not None and not clear:
        level = f"{round(100 * style.level)}% " if style.level is not None else ""
        details.append(f"{level}{forecast.ttc_lo:.1f}-{forecast.ttc_hi:.1f} s")
    if forecast.p_event is not None:
        details.append(f"P(near) {forecast.p_event:.2f}")
    if details:
        _text(image, "   ".join(details), (pad, int(68 * scale)), small, _WHITE, thick_small)

    if not clear:
        # The bar fills as the time left shrinks; the interval is the thin band beneath it.
        span = w - 2 * pad
        urgency = 1.0 - min(max(forecast.ttc_s / style.horizon_s, 0.0), 1.0)
        x_end = pad + int(round(urgency * span))
        cv2.rectangle(image, (pad, y_bar), (max(pad + 1, x_end), y_bar + bar_h), colour, -1)
        if forecast.ttc_lo is not None and forecast.ttc_hi is not None:
            x_lo = pad + int(round((1 - min(forecast.ttc_hi / style.horizon_s, 1.0)) * span))
            x_hi = pad + int(round((1 - min(forecast.ttc_lo / style.horizon_s, 1.0)) * span))
            y = y_bar - max(2, bar_h // 3)
            cv2.rectangle(image, (x_lo, y), (max(x_lo + 1, x_hi), y_bar - 1), _WHITE, -1)
    return image
