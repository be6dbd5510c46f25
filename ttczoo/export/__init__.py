"""Export: a trained model as ONNX graphs (or TorchScript), and a runtime that runs them.

    export_onnx(load_model("zoo:NAME"), "out/")   # encoder.onnx, fuser_head.onnx, net.onnx,
                                                  # head.safetensors, export.json
    OnnxRuntime.from_dir("out/")                  # encode / fuse / whole, decode

Imported lazily: ``import ttczoo.export`` loads neither onnx nor onnxruntime.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "ExportError": "ttczoo.export.common",
    "read_metadata": "ttczoo.export.common",
    "export_onnx": "ttczoo.export.onnx",
    "cached_export": "ttczoo.export.onnx",
    "export_torchscript": "ttczoo.export.torchscript",
    "OnnxRuntime": "ttczoo.export.runtime",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'ttczoo.export' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
