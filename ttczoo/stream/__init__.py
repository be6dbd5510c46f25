"""Forecasting on a live camera or a video: sources, the feature cache, the overlay.

    SOURCE --frames + timestamps--> resampled to the model's fps --> prepared like training
      --> StreamingForecaster (one backbone pass per new frame, fuser + head over the cached
          last N feature maps) --> Forecast per frame --> CSV, overlay video, window

The predictor sits on top of :class:`~ttczoo.models.TTCNet` (or its ONNX graphs); nothing here
imports Lightning.
"""

from ttczoo.stream.model import LoadedModel, load_model
from ttczoo.stream.predictor import FrameForecast, StreamingForecaster, prepare_frame
from ttczoo.stream.runtime import Runtime, TorchRuntime

__all__ = [
    "FrameForecast",
    "LoadedModel",
    "Runtime",
    "StreamingForecaster",
    "TorchRuntime",
    "load_model",
    "prepare_frame",
]
