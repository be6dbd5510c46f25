"""What every export format shares: the three graphs, the metadata, the head that decodes.

    encoder     frames (n, C, H, W) normalised float     -> features (n, C', h, w)  frame-wise only
    fuser_head  features (B, T', C', h, w) cached maps   -> prediction (B, K)
    net         clip (B, T, C, H, W) normalised float    -> prediction (B, K)

and, on request (``reduced``: the stream cache's exports), the same split with the fuser's
per-frame step (the concat fuser's conv) in the encoder, run once per frame by a stream:

    encoder_reduced     frames (n, C, H, W)             -> reduced (n, R, h, w)
    fuser_head_reduced  reduced (B, T', R, h, w)        -> prediction (B, K)

Decoding (seconds, interval, P(event)) stays in PyTorch: the head's readings use operators
(``searchsorted``, ``ndtri``) the graphs need not carry, and the level is chosen at run time. So
an export folder holds the head's weights (``head.safetensors``) and enough of its arguments
(``export.json``) to rebuild it from the registry.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from ttczoo.files import staged_into
from ttczoo.models import TTCNet
from ttczoo.models.heads import Head, MLPHead
from ttczoo.models.parts import BACKBONES, FUSERS, HEADS
from ttczoo.models.spec import InputSpec
from ttczoo.registry import Registry
from ttczoo.stream.model import LoadedModel

__all__ = [
    "EXPORT_FORMAT",
    "FORMAT_VERSION",
    "GRAPH_NAMES",
    "HEAD_WEIGHTS",
    "METADATA_FILE",
    "ExportError",
    "FrameEncoder",
    "FuserHead",
    "ReducedEncoder",
    "ReducedFuserHead",
    "Graph",
    "as_loaded",
    "build_head",
    "check_close",
    "export_metadata",
    "graph_entry",
    "graphs_of",
    "head_config",
    "input_spec_of",
    "part_label",
    "read_metadata",
    "registered_name",
    "staged_folder",
    "write_head",
    "write_metadata",
]

EXPORT_FORMAT = "ttczoo-export"
FORMAT_VERSION = 1
METADATA_FILE = "export.json"
HEAD_WEIGHTS = "head.safetensors"
# Head keywords the other parts and the data wire (create_model): never read off the head.
_WIRED_HEAD_KWARGS = ("in_features", "target_mean", "horizon_s")
# A graph's output may differ from PyTorch's by float reordering only.
_RTOL, _ATOL = 1e-5, 1e-4


class ExportError(ValueError):
    """A model that cannot be exported or an export folder that cannot be read; the message
    names the part and why."""


class FrameEncoder(nn.Module):
    """A frame-wise backbone's ``forward_frames``: ``(n, C, H, W) -> (n, C', h, w)``."""

    def __init__(self, backbone: nn.Module) -> None:
        super().__init__()
        self.backbone = backbone

    def forward(self, frames: Tensor) -> Tensor:
        return self.backbone.forward_frames(frames)


class FuserHead(nn.Module):
    """Fuser then head: ``(B, T', C', h, w) -> (B, K)``."""

    def __init__(self, fuser: nn.Module, head: nn.Module) -> None:
        super().__init__()
        self.fuser = fuser
        self.head = head

    def forward(self, features: Tensor) -> Tensor:
        return self.head(self.fuser(features))


class ReducedEncoder(nn.Module):
    """Backbone then the fuser's per-frame step: ``(n, C, H, W) -> (n, R, h, w)``."""

    def __init__(self, backbone: nn.Module, fuser: nn.Module) -> None:
        super().__init__()
        self.backbone = backbone
        self.fuser = fuser

    def forward(self, frames: Tensor) -> Tensor:
        return self.fuser.reduce_frames(self.backbone.forward_frames(frames))


class ReducedFuserHead(nn.Module):
    """The rest of the fuser, then the head: ``(B, T', R, h, w) -> (B, K)``."""

    def __init__(self, fuser: nn.Module, head: nn.Module) -> None:
        super().__init__()
        self.fuser = fuser
        self.head = head

    def forward(self, reduced: Tensor) -> Tensor:
        return self.head(self.fuser.fuse_reduced(reduced))


@dataclass(frozen=True)
class Graph:
    """One graph to export.

    Attributes:
        name: ``encoder``, ``fuser_head`` or ``net`` (the file's stem).
        module: What it runs, in eval mode.
        input_name: Name of its one input.
        output_name: Name of its one output.
        batch_axis: Name of the dynamic first axis (``n`` frames or ``batch`` windows).
        example: The input it is traced with.
        check: A second input, of another batch size, its output is checked on.
        expected: PyTorch's output for ``check``.
        parts: The parts it holds, ``(kind, module)``, for naming what failed.
    """

    name: str
    module: nn.Module
    input_name: str
    output_name: str
    batch_axis: str
    example: Tensor
    check: Tensor
    expected: Tensor
    parts: tuple[tuple[str, nn.Module], ...]


def as_loaded(model: LoadedModel | TTCNet, name: str | None = None) -> LoadedModel:
    """``model`` as a :class:`LoadedModel` (a bare net gets the defaults: level 0.9, 10 fps)."""
    if isinstance(model, LoadedModel):
        return model
    if not isinstance(model, TTCNet):
        raise TypeError(f"expected a LoadedModel or a TTCNet, got {type(model).__name__}")
    return LoadedModel(net=model, name=name or "ttcnet")


def registered_name(registry: Registry, module: nn.Module) -> str | None:
    """The name ``type(module)`` is registered under in ``registry``; None if it is not."""
    return next((n for n in registry.names() if registry.get(n) is type(module)), None)


def part_label(kind: str, module: nn.Module) -> str:
    """``backbone 'resnet8' (ResNet8)``, or ``backbone MyNet`` for an unregistered class."""
    registry = {"backbone": BACKBONES, "fuser": FUSERS, "head": HEADS}[kind]
    name = registered_name(registry, module)
    cls = type(module).__name__
    return f"{kind} {name!r} ({cls})" if name else f"{kind} {cls} (not registered)"


def graphs_of(net: TTCNet, seed: int = 0, *, reduced: bool = False) -> list[Graph]:
    """The graphs of ``net``: ``encoder`` (frame-wise backbones only), ``fuser_head``, ``net``;
    with ``reduced`` also ``encoder_reduced`` and ``fuser_head_reduced`` where the backbone is
    frame-wise and the fuser has a per-frame step (:meth:`Fuser.splits_frames`).

    Traced with batch 2 and checked with batch 1, so a batch size baked into a shape shows.
    """
    net.eval()
    spec, t = net.input_spec, net.num_frames
    generator = torch.Generator().manual_seed(seed)
    clip = torch.randn(3, t, spec.channels, *spec.image_size, generator=generator)
    example, check = clip[:2], clip[2:]
    with torch.no_grad():
        features, check_features = net.backbone(example), net.backbone(check)
        prediction = net.head(net.fuser(check_features))
    backbone = (("backbone", net.backbone),)
    fuser_head = (("fuser", net.fuser), ("head", net.head))
    graphs = []
    if net.backbone.frame_wise:
        graphs.append(
            Graph(
                "encoder",
                FrameEncoder(net.backbone).eval(),
                "frames",
                "features",
                "n",
                example.flatten(0, 1),
                check.flatten(0, 1),
                check_features.flatten(0, 1),
                backbone,
            )
        )
    graphs.append(
        Graph(
            "fuser_head",
            FuserHead(net.fuser, net.head).eval(),
            "features",
            "prediction",
            "batch",
            features,
            check_features,
            prediction,
            fuser_head,
        )
    )
    graphs.append(
        Graph("net", net, "clip", "prediction", "batch", example, check, prediction, backbone)
    )
    splits = getattr(net.fuser, "splits_frames", None)  # a Fuser's; any other module has none
    if reduced and net.backbone.frame_wise and callable(splits) and splits():
        graphs += _reduced_graphs(net, (example, check), (features, check_features), prediction)
    return graphs


def _reduced_graphs(
    net: TTCNet, clips: tuple[Tensor, Tensor], features: tuple[Tensor, Tensor], prediction: Tensor
) -> list[Graph]:
    """``encoder_reduced`` and ``fuser_head_reduced``, on the example and check windows (and
    their backbone features) of :func:`graphs_of`."""

    def reduce(maps: Tensor) -> Tensor:
        with torch.no_grad():
            return net.fuser.reduce_frames(maps.flatten(0, 1)).unflatten(0, maps.shape[:2])

    example, check = reduce(features[0]), reduce(features[1])
    return [
        Graph(
            "encoder_reduced",
            ReducedEncoder(net.backbone, net.fuser).eval(),
            "frames",
            "reduced",
            "n",
            clips[0].flatten(0, 1),
            clips[1].flatten(0, 1),
            check.flatten(0, 1),
            (("backbone", net.backbone), ("fuser", net.fuser)),
        ),
        Graph(
            "fuser_head_reduced",
            ReducedFuserHead(net.fuser, net.head).eval(),
            "reduced",
            "prediction",
            "batch",
            example,
            check,
            prediction,
            (("fuser", net.fuser), ("head", net.head)),
        ),
    ]


def check_close(graph: Graph, file: str, run: Callable[[Tensor], Tensor]) -> float:
    """Run the exported ``graph`` on its check input; its largest difference from PyTorch.

    Raises:
        ExportError: Beyond float noise: the graph followed the example's values or batch size.
    """
    expected = graph.expected
    got = run(graph.check)
    if got.shape != expected.shape or not torch.allclose(got, expected, rtol=_RTOL, atol=_ATOL):
        diff = (got - expected).abs().max().item() if got.shape == expected.shape else None
        parts = " / ".join(part_label(kind, m) for kind, m in graph.parts)
        what = f"differs by {diff:.3g}" if diff is not None else f"has shape {tuple(got.shape)}"
        raise ExportError(
            f"{file} {what} from PyTorch on a batch of {len(graph.check)} (traced on "
            f"{len(graph.example)}; shape {tuple(expected.shape)}): {parts} probably branches on "
            "values or bakes the batch size into a shape, which tracing cannot follow"
        )
    return (got - expected).abs().max().item()


def graph_entry(graph: Graph, suffix: str) -> dict[str, Any]:
    """``export.json``'s description of a graph: its file, input and output names and shapes."""
    return {
        "file": f"{graph.name}{suffix}",
        "input": {"name": graph.input_name, "shape": [graph.batch_axis, *graph.check.shape[1:]]},
        "output": {
            "name": graph.output_name,
            "shape": [graph.batch_axis, *graph.expected.shape[1:]],
        },
    }


# --- the head -------------------------------------------------------------------------------


def _head_attribute(head: Head, key: str) -> Any:
    """The value of the head's constructor argument ``key`` read off the built head; raises
    AttributeError where the head does not keep it."""
    value = getattr(head, key, None)
    if isinstance(value, (bool, int, float, str)):
        return value
    # MLPHead keeps its layer sizes in its layers, not as attributes.
    if isinstance(head, MLPHead) and key == "hidden_features":
        return head.layers[1].out_features
    if isinstance(head, MLPHead) and key == "dropout":
        return head.layers[3].p
    raise AttributeError(key)


def head_config(head: Head) -> tuple[str, dict[str, Any]]:
    """The head's registered name and the constructor arguments it was built with.

    Arguments the head does not keep are left out (their defaults); :func:`build_head` and the
    check in the exporters find out whether that rebuilds the same head.

    Raises:
        ExportError: The head's class is not registered, so nothing could rebuild it.
    """
    name = registered_name(HEADS, head)
    if name is None:
        raise ExportError(
            f"head {type(head).__name__} is not a registered head (ttczoo.models.parts.HEADS), "
            "so an export could not rebuild it to decode predictions"
        )
    args = {}
    for key in HEADS.accepted_kwargs(name):
        if key in _WIRED_HEAD_KWARGS:
            continue
        try:
            args[key] = _head_attribute(head, key)
        except AttributeError:
            continue
    return name, args


def build_head(head_meta: Mapping[str, Any], state: Mapping[str, Tensor], horizon_s: float) -> Head:
    """The head an export's metadata describes, with its weights, in eval mode.

    Args:
        head_meta: ``export.json``'s ``head`` section (``name``, ``args``, ``in_features``).
        state: The head's state dict (``head.safetensors``).
        horizon_s: The model's horizon (wired into heads that size themselves by it).

    Raises:
        ExportError: The head cannot be built from the metadata or its weights do not fit.
    """
    name = head_meta["name"]
    try:
        head = HEADS.build(
            name,
            int(head_meta["in_features"]),
            _wired={"target_mean": float(head_meta["target_mean"]), "horizon_s": horizon_s},
            **dict(head_meta.get("args") or {}),
        )
        head.load_state_dict(dict(state), strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise ExportError(f"head {name!r} cannot be rebuilt from its export metadata: {e}") from e
    return head.eval()


def _check_rebuilt_head(head: Head, rebuilt: Head) -> None:
    """Raise unless ``rebuilt`` reads predictions as ``head`` does (seconds, interval, event)."""
    generator = torch.Generator().manual_seed(0)
    probe = torch.randn(4, head.in_features, generator=generator)
    with torch.no_grad():
        prediction = head(probe)
        pairs = [
            (rebuilt(probe), prediction),
            (rebuilt.seconds(prediction), head.seconds(prediction)),
        ]
        if head.has_variance:
            pairs += list(zip(rebuilt.interval(prediction, 0.8), head.interval(prediction, 0.8)))
        if head.has_event:
            pairs.append(
                (rebuilt.event_probability(prediction), head.event_probability(prediction))
            )
    if not all(torch.allclose(a, b, rtol=1e-5, atol=1e-6) for a, b in pairs):
        raise ExportError(
            f"{part_label('head', head)} rebuilt from the arguments it keeps "
            f"{head_config(head)[1]} reads predictions differently: it has a constructor argument "
            "it does not keep as an attribute of the same name"
        )


def write_head(head: Head, folder: Path, horizon_s: float, target_mean: float) -> dict[str, Any]:
    """Write the head's weights to ``folder / head.safetensors``; its metadata section.

    Raises:
        ExportError: The head cannot be rebuilt from what the metadata says of it.
    """
    from safetensors.torch import save

    name, args = head_config(head)
    meta = {
        "name": name,
        "args": args,
        "in_features": int(head.in_features),
        "num_outputs": int(head.num_outputs),
        "target_mean": float(getattr(head, "target_mean", target_mean)),
        "has_variance": bool(head.has_variance),
        "has_event": bool(head.has_event),
        "weights": HEAD_WEIGHTS,
    }
    state = {k: v.detach().cpu().clone().contiguous() for k, v in head.state_dict().items()}
    _check_rebuilt_head(head, build_head(meta, state, horizon_s))
    # Bytes written here, not save_file's private temporary file: the folder's usual permissions.
    (folder / HEAD_WEIGHTS).write_bytes(save(state))
    return meta


# --- metadata -------------------------------------------------------------------------------


def _architecture(net: TTCNet, given: Mapping[str, Any] | None) -> dict[str, Any]:
    """``create_model``'s arguments: ``given``, else the zoo manifest's, else the names only."""
    source = dict(given or getattr(getattr(net, "zoo_manifest", None), "model", None) or {})
    names = {
        "backbone": registered_name(BACKBONES, net.backbone) or type(net.backbone).__name__,
        "fuser": registered_name(FUSERS, net.fuser) or type(net.fuser).__name__,
        "head": registered_name(HEADS, net.head) or type(net.head).__name__,
    }
    keys = ("backbone_args", "fuser_args", "head_args")
    architecture: dict[str, Any] = {**names, **{k: source.get(k) for k in keys}}
    if architecture["head_args"] is None and registered_name(HEADS, net.head):
        architecture["head_args"] = head_config(net.head)[1]
    architecture["num_frames"] = int(net.num_frames)
    return architecture


def export_metadata(
    loaded: LoadedModel,
    *,
    fmt: str,
    opset: int | None,
    architecture: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Everything a runtime needs besides the graphs (``graphs`` and ``head`` filled in later)."""
    import ttczoo

    net = loaded.net
    spec = net.input_spec
    t_out, h, w = net.backbone.feature_shape(net.num_frames)
    metadata = {
        "format": EXPORT_FORMAT,
        "format_version": FORMAT_VERSION,
        "graph_format": fmt,
        "name": loaded.name,
        "ttczoo_version": ttczoo.__version__,
        "torch_version": torch.__version__,
        "opset": opset,
        "input": {
            "image_size": list(spec.image_size),
            "channels": spec.channels,
            # Gray nets take BT.601 luma of RGB frames (InputSpec.normalize).
            "channel_order": "rgb" if spec.channels == 3 else "gray",
            "mean": list(spec.mean),
            "std": list(spec.std),
            "dtype": "float32",
            "normalised": True,
            "fps": float(loaded.fps),
            "frame_stride": int(loaded.frame_stride),
            # Frames were area-resized to this square side before the net's own resize.
            "store_size": loaded.store_size,
        },
        "num_frames": int(net.num_frames),
        "frame_wise": bool(net.backbone.frame_wise),
        "feature_shape": [t_out, int(net.backbone.out_channels), h, w],
        "horizon_s": float(loaded.horizon_s),
        "target_mean": float(net.target_mean),
        "level": float(loaded.level),
        "coverage": float(loaded.coverage),
        "event_threshold": loaded.event_threshold,
        "model": _architecture(net, architecture),
    }
    if not net.backbone.frame_wise:
        metadata["skipped"] = {
            "encoder": f"{part_label('backbone', net.backbone)} is not frame-wise: its features "
            "depend on the whole window, so there is no per-frame encoder; run the whole net"
        }
    return metadata


def input_spec_of(metadata: Mapping[str, Any]) -> InputSpec:
    """The net's input spec from ``export.json``'s ``input`` section."""
    spec = metadata["input"]
    return InputSpec(tuple(spec["image_size"]), spec["channels"], spec["mean"], spec["std"])


#: Every graph an export may hold (the stream cache's reduced pair too).
GRAPH_NAMES = ("encoder", "fuser_head", "net", "encoder_reduced", "fuser_head_reduced")


def staged_folder(out_dir: str | Path, suffix: str) -> AbstractContextManager[Path]:
    """A hidden folder inside ``out_dir`` to write an export into (``files.staged_into``): its
    files replace the earlier export's there when the block ends well, ``export.json`` last
    (until it is there the folder does not read as an export); otherwise ``out_dir`` is left as
    it was (its other files kept).

    Args:
        out_dir: The export folder (made when missing).
        suffix: The graphs' suffix (``.onnx``, ``.pt``): an earlier export's graphs of that
            suffix that this one does not write are removed (another model's encoder).
    """
    stale = [f"{name}{suffix}" for name in GRAPH_NAMES]
    return staged_into(out_dir, prefix=".export-", last=METADATA_FILE, stale=stale)


def write_metadata(folder: Path, metadata: Mapping[str, Any]) -> Path:
    """Write ``export.json``, last: its presence says the export is complete."""
    path = folder / METADATA_FILE
    path.write_text(json.dumps(metadata, indent=2) + "\n")
    return path


def read_metadata(folder: str | Path, graph_format: str | None = None) -> dict[str, Any]:
    """``export.json`` of an export folder.

    Raises:
        ExportError: No such folder or file, not a ttczoo export, a newer format, or graphs of
            another format than ``graph_format``.
    """
    path = Path(folder) / METADATA_FILE
    if not path.is_file():
        raise ExportError(
            f"{folder}: not an export folder (no {METADATA_FILE}; write one with "
            "python -m ttczoo export MODEL --out DIR)"
        )
    try:
        metadata = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ExportError(f"{path}: unreadable ({e})") from e
    if not isinstance(metadata, dict) or metadata.get("format") != EXPORT_FORMAT:
        raise ExportError(f"{path}: not a ttczoo export (format is not {EXPORT_FORMAT!r})")
    if int(metadata.get("format_version", 0)) > FORMAT_VERSION:
        raise ExportError(
            f"{path}: export format {metadata['format_version']} is newer than this ttczoo "
            f"reads ({FORMAT_VERSION}); upgrade ttczoo"
        )
    if graph_format is not None and metadata.get("graph_format") != graph_format:
        raise ExportError(
            f"{path}: holds {metadata.get('graph_format')} graphs, not {graph_format}"
        )
    return metadata
