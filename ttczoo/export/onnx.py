"""A trained model as ONNX graphs: per-frame encoder, fuser + head, whole net.

    OUT/encoder.onnx      frames (n, C, H, W)         -> features (n, C', h, w)   frame-wise only
    OUT/fuser_head.onnx   features (B, T', C', h, w)  -> prediction (B, K)
    OUT/net.onnx          clip (B, T, C, H, W)        -> prediction (B, K)
    OUT/head.safetensors  the head's weights, to decode predictions in PyTorch
    OUT/export.json       input spec, frames, stride, fps, horizon, target mean, level, threshold,
                          architecture, head arguments, versions, opset (also each graph's
                          ``metadata_props``, every value JSON)

Inputs are float32, already normalised per the input spec (``InputSpec.normalize``); the first
axis is dynamic. Non-frame-wise backbones (``inception_i3d``: its features depend on the whole
window) have no per-frame encoder, so no ``encoder.onnx``. Every registered backbone, fuser and
head exports. What cannot: a part using an operator the exporter has no ONNX (opset 17) form of
(``torch.linalg.svd``, ``torch.fft``, ``torch.searchsorted``, ``torch.cummax``...) or one whose
trace does not generalise (branches on values, a batch size baked into a shape); each raises an
:class:`ExportError` naming the part and why, and every graph is checked against PyTorch on a
batch of another size before the export counts as done.

The exporter is ``torch.onnx.export(dynamo=False)``, the TorchScript-based one: it needs no
``onnxscript`` and traces a small net in about a second.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import shutil
import sys
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from ttczoo.cache import ttczoo_home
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

__all__ = [
    "DEFAULT_OPSET",
    "MAX_OPSET",
    "MIN_OPSET",
    "ExportError",
    "cached_export",
    "check_opset",
    "export_onnx",
]

#: The opset written: every built-in part has an ONNX form there.
DEFAULT_OPSET = 17
#: The oldest opset the built-in parts export at: torch's exporter writes from opset 7, but the
#: backbones' padding (Pad with computed sizes) has an ONNX form from opset 11 only.
MIN_OPSET = 11
try:  # private, but the one place torch says which opsets it writes (7 to 23 in torch 2.9)
    from torch.onnx._constants import ONNX_MAX_OPSET as MAX_OPSET
except ImportError:
    MAX_OPSET = 20  # what every torch >= 2.4 writes


def check_opset(opset: int) -> None:
    """Raise ExportError unless the exporter writes every built-in part at ``opset``."""
    if opset < MIN_OPSET:
        raise ExportError(
            f"opset must be >= {MIN_OPSET} (the backbones' padding has no ONNX form before it; "
            f"default {DEFAULT_OPSET})"
        )
    if opset > MAX_OPSET:
        raise ExportError(
            f"opset must be <= {MAX_OPSET} (the newest torch {torch.__version__} writes; "
            f"default {DEFAULT_OPSET})"
        )


@contextlib.contextmanager
def _quiet_native_stdout() -> Iterator[None]:
    """Drop what C++ writes to stdout meanwhile: the exporter dumps the whole TorchScript graph
    there when an operator has no ONNX form, before raising an error that names it."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no file descriptor 1 (an embedded interpreter): nothing to quiet
        yield
        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _to_onnx(module: nn.Module, graph: Graph, opset: int) -> bytes:
    """``module`` traced on ``graph.example``, as serialised ONNX with a dynamic first axis."""
    buffer = io.BytesIO()
    with warnings.catch_warnings(), _quiet_native_stdout(), torch.no_grad():
        # Tracer warnings come from the parts' shape checks (fixed per graph, by design) and the
        # legacy exporter's deprecation notice: neither is the user's to act on.
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module,
            (graph.example,),
            buffer,
            dynamo=False,
            opset_version=opset,
            input_names=[graph.input_name],
            output_names=[graph.output_name],
            dynamic_axes={
                graph.input_name: {0: graph.batch_axis},
                graph.output_name: {0: graph.batch_axis},
            },
        )
    return buffer.getvalue()


def _why(error: Exception) -> str:
    first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
    return f"{type(error).__name__}: {first}"


def _blame(graph: Graph, opset: int) -> str:
    """Which part of a graph that failed to export fails on its own (the fuser or the head)."""
    if graph.name != "fuser_head":
        return " / ".join(part_label(kind, m) for kind, m in graph.parts)
    fuser, head = graph.module.fuser, graph.module.head
    with torch.no_grad():
        fused = fuser(graph.example)
    try:
        _to_onnx(head, Graph("head", head, "x", "y", "batch", fused, fused, fused, ()), opset)
    except Exception:  # noqa: BLE001 - any failure of the head alone says it is the head
        return part_label("head", head)
    return part_label("fuser", fuser)


def _session(model_bytes: bytes):
    import onnxruntime as ort

    return ort.InferenceSession(model_bytes, providers=["CPUExecutionProvider"])


def _export_graph(graph: Graph, folder: Path, opset: int, props: Mapping[str, str]) -> None:
    """Write ``folder / {graph.name}.onnx`` with ``props`` as metadata, once it checks out."""
    import onnx

    file = f"{graph.name}.onnx"
    try:
        model_bytes = _to_onnx(graph.module, graph, opset)
    except Exception as e:  # noqa: BLE001 - the exporter raises many types; all mean "cannot"
        raise ExportError(f"cannot export {file}: {_blame(graph, opset)} fails: {_why(e)}") from e
    proto = onnx.load_from_string(model_bytes)
    onnx.helper.set_model_props(proto, dict(props))
    model_bytes = proto.SerializeToString()
    session = _session(model_bytes)

    def run(x: Tensor) -> Tensor:
        return torch.from_numpy(session.run(None, {graph.input_name: x.numpy()})[0])

    check_close(graph, file, run)
    (folder / file).write_bytes(model_bytes)


def export_onnx(
    model: LoadedModel | TTCNet,
    out_dir: str | Path,
    *,
    architecture: Mapping[str, Any] | None = None,
    opset: int = DEFAULT_OPSET,
    reduced: bool = False,
) -> dict[str, Path]:
    """Write a model's ONNX graphs, head weights and ``export.json`` into ``out_dir``.

    Args:
        model: A loaded zoo entry or checkpoint (:func:`ttczoo.stream.load_model`), or a bare
            net (level 0.9, 10 fps, stride 1).
        out_dir: The folder (created; files of an earlier export are replaced, its other files
            kept). Written into a hidden folder inside it first: a failed export leaves it as
            it was.
        architecture: ``create_model``'s arguments, recorded in the metadata (default: the zoo
            manifest's, else the part names).
        opset: ONNX opset, :data:`MIN_OPSET` to :data:`MAX_OPSET`.
        reduced: Also write ``encoder_reduced.onnx`` and ``fuser_head_reduced.onnx`` where the
            fuser has a per-frame step (the concat fuser's conv), so that a stream runs it once
            per frame (:func:`cached_export` does, for ``stream --runtime onnx``).

    Returns:
        ``{"encoder"?, "fuser_head", "net", "encoder_reduced"?, "fuser_head_reduced"?, "head",
        "metadata": path}`` (no ``encoder`` for a non-frame-wise backbone).

    Raises:
        ExportError: An opset out of range, a part that does not export (named, with why) or
            whose graph differs from PyTorch.
    """
    check_opset(opset)
    loaded = as_loaded(model)
    net = loaded.net.eval()
    metadata = export_metadata(loaded, fmt="onnx", opset=opset, architecture=architecture)
    graphs = graphs_of(net, reduced=reduced)
    folder = Path(out_dir)
    with staged_folder(folder, ".onnx") as staging:
        metadata["head"] = write_head(net.head, staging, loaded.horizon_s, float(net.target_mean))
        metadata["graphs"] = {g.name: graph_entry(g, ".onnx") for g in graphs}
        props = {k: json.dumps(v) for k, v in metadata.items()}
        for graph in graphs:
            _export_graph(graph, staging, opset, {**props, "graph": json.dumps(graph.name)})
        write_metadata(staging, metadata)
    paths = {graph.name: folder / f"{graph.name}.onnx" for graph in graphs}
    paths["head"] = folder / metadata["head"]["weights"]
    paths["metadata"] = folder / METADATA_FILE
    return paths


def _fingerprint(loaded: LoadedModel, opset: int) -> str:
    """A hash of the weights and of what the metadata records of ``loaded``."""
    import ttczoo

    digest = hashlib.sha256()
    described = [
        loaded.name,
        loaded.level,
        loaded.event_threshold,
        loaded.horizon_s,
        loaded.fps,
        loaded.frame_stride,
        opset,
        ttczoo.__version__,
        torch.__version__,
        # Cached exports hold the reduced graphs too: a folder from before them is not reused.
        "reduced",
    ]
    digest.update(json.dumps(described).encode())
    for key, value in sorted(loaded.net.state_dict().items()):
        digest.update(key.encode())
        digest.update(value.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def cached_export(loaded: LoadedModel, *, opset: int = DEFAULT_OPSET) -> Path:
    """The export folder of ``loaded`` in the cache, ``$TTCZOO_HOME/exports/NAME-HASH``;
    exported there first unless an export of the same weights and metadata is there."""
    safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in loaded.name)
    folder = ttczoo_home() / "exports" / f"{safe}-{_fingerprint(loaded, opset)[:12]}"
    if (folder / "export.json").is_file():
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    # Into a sibling first, renamed when complete: an interrupted export leaves no half folder.
    partial = Path(tempfile.mkdtemp(prefix=f".{safe}-", dir=folder.parent))
    try:
        export_onnx(loaded, partial, opset=opset, reduced=True)
        partial.rename(folder)
    except OSError:  # another process finished the same export first
        if not (folder / "export.json").is_file():
            raise
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return folder
