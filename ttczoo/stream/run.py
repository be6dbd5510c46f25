"""The stream loop: source frames in, a forecast per model tick, the CSV and overlay written.

Every source frame goes to the overlay (same count and rate as the source: a live source's rate
measured from its first frames' timestamps); the frames the
:class:`~ttczoo.stream.source.Resampler` keeps go to the forecaster. A frame that stands for
several ticks (a source slower than the model) is pushed as many times, up to a window's span;
the CSV gets one row per kept frame, the forecast after its last push.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from ttczoo.stream.overlay import OverlayStyle, draw_overlay
from ttczoo.stream.predictor import FrameForecast, StreamingForecaster
from ttczoo.stream.source import FrameSource, Resampler, SourceBroken
from ttczoo.stream.writers import ForecastCSV, LiveOverlayVideo, OverlayVideo, Window

__all__ = ["StreamSummary", "rate_note", "run_stream"]

# A source rate this far from the model's is worth a note (frames repeated, or most dropped).
_SLOW_RATIO, _FAST_RATIO = 0.9, 4.0


@dataclass
class StreamSummary:
    """What a stream did.

    Attributes:
        frames: Source frames read.
        forecasts: CSV rows written.
        latencies_ms: Latency of every forecast (preparation to decoded forecast).
        wall_s: Wall time of the loop (decoding, forecasting, drawing, writing).
        stopped: ``"end"``, ``"broken"`` (the source failed; ``error`` says where),
            ``"interrupted"`` (Ctrl-C) or ``"user"`` (``q`` in the window).
        error: The source's error message when it broke.
    """

    frames: int = 0
    forecasts: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    wall_s: float = 0.0
    stopped: str = "end"
    error: str | None = None

    def latency_percentile(self, q: float) -> float:
        return float(np.percentile(self.latencies_ms, q)) if self.latencies_ms else float("nan")

    @property
    def fps(self) -> float:
        """Source frames handled per second of wall time."""
        return self.frames / self.wall_s if self.wall_s > 0 else float("nan")


def rate_note(source_fps: float, model_fps: float) -> str | None:
    """A one-line note when the source's rate is far from the model's, else None."""
    if source_fps <= 0:
        return None
    ratio = source_fps / model_fps
    if ratio < _SLOW_RATIO:
        return (
            f"the source gives {source_fps:g} fps, fewer than the model's {model_fps:g}: frames "
            "are repeated so that the model's frames stay 1/fps apart"
        )
    if ratio > _FAST_RATIO:
        return (
            f"the source gives {source_fps:g} fps; the model sees {model_fps:g} fps, so it keeps "
            f"about 1 frame in {ratio:.0f}"
        )
    return None


def run_stream(
    source: FrameSource,
    forecaster: StreamingForecaster,
    *,
    model_fps: float,
    style: OverlayStyle,
    csv_path: Path | str | None = None,
    overlay_path: Path | str | None = None,
    show: bool = False,
    progress: bool = True,
    max_frames: int | None = None,
    log: Callable[[str], None] = lambda message: print(message, file=sys.stderr),
) -> StreamSummary:
    """Run ``forecaster`` over ``source``; the files are complete however the loop ends.

    Args:
        source: An opened source (:func:`~ttczoo.stream.source.open_source`).
        forecaster: The model's streaming forecaster.
        model_fps: The model's frame rate; the source is resampled to it by timestamp.
        style: Overlay text (model name, threshold, level).
        csv_path: Where to write the forecasts (None: nowhere).
        overlay_path: Where to write the overlay video (None: no video).
        show: Show the overlay in a window.
        progress: A progress bar (files) or a live fps figure (cameras, streams).
        max_frames: Stop after this many source frames.
        log: Where notes go (the rate note).
    """
    note = rate_note(source.fps, model_fps)
    if note:
        log(f"note: {source.name}: {note}")
    summary = StreamSummary()
    csv_out = video = window = None
    latest: FrameForecast | None = None
    resampler = Resampler(model_fps, source_fps=None if source.live else source.fps)
    total = source.frame_count if not source.live else None
    if max_frames is not None and total is not None:
        total = min(total, max_frames)
    bar = tqdm(total=total, desc=source.name, unit="frame", disable=not progress, leave=False)
    started = last_tick = time.perf_counter()
    fps_ema: float | None = None
    try:
        if overlay_path is not None:
            if source.live:
                video = LiveOverlayVideo(
                    overlay_path, size=source.size, fallback_fps=source.fps or model_fps
                )
            else:
                video = OverlayVideo(overlay_path, fps=source.fps or model_fps, size=source.size)
        if show:
            window = Window(f"ttczoo stream: {source.name}")
        # Last: a bad overlay path or a missing display leaves no empty CSV behind.
        csv_out = ForecastCSV(csv_path) if csv_path is not None else None
        for frame in source:
            summary.frames += 1
            repeats = min(resampler.ticks(frame.time_s), forecaster.span)
            forecast = None
            for _ in range(repeats):
                forecast = forecaster.push(frame.rgb) or forecast
            if forecast is not None:
                latest = forecast
                summary.forecasts += 1
                summary.latencies_ms.append(forecast.latency_ms)
                if csv_out is not None:
                    csv_out.write(frame.index, frame.time_s, forecast)
            now = time.perf_counter()
            rate = 1.0 / max(now - last_tick, 1e-6)
            fps_ema = rate if fps_ema is None else 0.9 * fps_ema + 0.1 * rate
            last_tick = now
            if video is not None or window is not None:
                drawn = draw_overlay(
                    cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR),
                    latest,
                    style,
                    fps=fps_ema,
                    held=(forecaster.held, forecaster.span),
                )
                if isinstance(video, LiveOverlayVideo):
                    video.write(drawn, frame.time_s)
                elif video is not None:
                    video.write(drawn)
                if window is not None and not window.show(drawn):
                    summary.stopped = "user"
                    break
            bar.update()
            if source.live:
                bar.set_postfix_str(f"{fps_ema:.1f} fps", refresh=False)
            if max_frames is not None and summary.frames >= max_frames:
                break
    except SourceBroken as e:
        summary.stopped, summary.error = "broken", str(e)
    except KeyboardInterrupt:
        summary.stopped = "interrupted"
    finally:
        summary.wall_s = time.perf_counter() - started
        bar.close()
        source.close()
        for out in (csv_out, video, window):
            if out is not None:
                out.close()
    return summary
