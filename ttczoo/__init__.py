"""ttczoo: forecasting time to near-collision from monocular video.

Public API (imported lazily, so ``import ttczoo.models`` stays free of Lightning)::

    ttczoo.create_model("vgg16", "concat", "regression", num_frames=6)
    ttczoo.list_models()
    ttczoo.TTCNet, ttczoo.TTCModule, ttczoo.ClipDataModule
    ttczoo.Recordings, ttczoo.Videos, ttczoo.H5Windows, ttczoo.SyntheticWorld, ttczoo.Benchmark
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "create_model": "ttczoo.models",
    "list_models": "ttczoo.models",
    "TTCNet": "ttczoo.models",
    "TTCModule": "ttczoo.module",
    "ClipDataModule": "ttczoo.data.datamodule",
    "Recordings": "ttczoo.data.sources",
    "Videos": "ttczoo.data.sources",
    "H5Windows": "ttczoo.data.sources",
    "SyntheticWorld": "ttczoo.world",
    "Benchmark": "ttczoo.world",
    "HorizonMAE": "ttczoo.metrics",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'ttczoo' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
