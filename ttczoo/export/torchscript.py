"""A trained model as TorchScript modules (``torch.jit.trace``): the ONNX export's three graphs.

    OUT/encoder.pt, OUT/fuser_head.pt, OUT/net.pt   (no encoder.pt for a non-frame-wise backbone)
    OUT/head.safetensors, OUT/export.json           as for ONNX (``export.json`` also rides in
                                                    each .pt as an extra file)

For C++ (libtorch) or Python without ttczoo: ``torch.jit.load("OUT/net.pt")``. Traced on a batch
of two and checked on a batch of one, like the ONNX graphs; PyTorch deprecates TorchScript, so
ONNX is the format to build on.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from ttczoo.export.common import (
    METADATA_FILE,
    ExportError,
    Graph,
    as_loaded,
    check_close,
    export_metadata,
    graph_entry,
    graphs_of,
    part_label,
    staged_folder,
    write_head,
    write_metadata,
)
from ttczoo.models import TTCNet
from ttczoo.stream.model import LoadedModel

__all__ = ["export_torchscript"]


def _export_graph(graph: Graph, folder: Path, metadata: Mapping[str, Any]) -> None:
    file = f"{graph.name}.pt"
    try:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")  # tracer warnings of shape checks; the deprecation
            traced = torch.jit.trace(graph.module, (graph.example,), check_trace=False)
    except Exception as e:  # noqa: BLE001 - the tracer raises many types; all mean "cannot"
        parts = " / ".join(part_label(kind, m) for kind, m in graph.parts)
        raise ExportError(f"cannot export {file}: {parts} fails: {type(e).__name__}: {e}") from e
    check_close(graph, file, lambda x: traced(x))
    extra = {METADATA_FILE: json.dumps({**metadata, "graph": graph.name})}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        torch.jit.save(traced, str(folder / file), _extra_files=extra)


def export_torchscript(
    model: LoadedModel | TTCNet,
    out_dir: str | Path,
    *,
    architecture: Mapping[str, Any] | None = None,
) -> dict[str, Path]:
    """Write a model's traced graphs, head weights and ``export.json`` into ``out_dir``.

    Args and returns as :func:`ttczoo.export.onnx.export_onnx` (``.pt`` files, no opset).
    """
    loaded = as_loaded(model)
    net = loaded.net.eval()
    metadata = export_metadata(loaded, fmt="torchscript", opset=None, architecture=architecture)
    graphs = graphs_of(net)
    folder = Path(out_dir)
    with staged_folder(folder, ".pt") as staging:
        metadata["head"] = write_head(net.head, staging, loaded.horizon_s, float(net.target_mean))
        metadata["graphs"] = {g.name: graph_entry(g, ".pt") for g in graphs}
        for graph in graphs:
            _export_graph(graph, staging, metadata)
        write_metadata(staging, metadata)
    paths = {graph.name: folder / f"{graph.name}.pt" for graph in graphs}
    paths["head"] = folder / metadata["head"]["weights"]
    paths["metadata"] = folder / METADATA_FILE
    return paths
