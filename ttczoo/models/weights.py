"""Weights files -> modules: the one loader that backbones, converters and the zoo share.

Every ``pretrained=`` of a backbone, every converter of published weights and every zoo entry
goes through here, so all of them read files the same way (no pickled modules:
``torch.load(weights_only=True)``, safetensors, or Keras 2 HDF5; nothing downloaded) and fail
the same way: a missing file names the path, a tensor of the wrong shape names the key, the
expected and the found shape, and keys that do not fit are listed by name.

    reference ──resolve_weights──► file ──read_weights──► {key: tensor}
        ──layout.convert (a published format) / prefix / ignore / drop──► module keys
        ──check_state──► module.load_state_dict

A module says how its published weights are laid out with a :class:`WeightLayout` (timm's
``pretrained_cfg`` + ``checkpoint_filter_fn``, in one record). A reference ``scheme:rest`` is
resolved by the weights source registered under ``scheme`` (the zoo registers ``zoo``), so this
package never imports what lies above it.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import torch
from torch import Tensor, nn

from ttczoo.registry import WEIGHT_SOURCES

__all__ = [
    "WEIGHT_SOURCES",
    "LoadReport",
    "WeightLayout",
    "check_state",
    "load_weights",
    "read_weights",
    "resolve_weights",
    "unwrap_state_dict",
]

# Wrappers that training scripts put around a state dict (timm's train.py, Lightning, ...).
_NESTED_KEYS = ("state_dict", "model")
# A counter, not a weight: files saved before PyTorch 0.4.1 (e.g. pytorch-i3d's) lack it.
_OPTIONAL_SUFFIXES = ("num_batches_tracked",)
_KERAS_SUFFIXES = (".h5", ".hdf5")
# Keys listed in a message before "and N more".
_SHOWN = 8


class LoadReport(NamedTuple):
    """What a load left out, by key (the module's names, with the file's prefix).

    Attributes:
        missing: The module's keys the file lacks (left at their initial values).
        unexpected: The file's keys the module has no place for (ignored).
        dropped: The file's keys dropped on purpose, e.g. a classifier the head replaces.
    """

    missing: list[str]
    unexpected: list[str]
    dropped: list[str]


@dataclass(frozen=True)
class WeightLayout:
    """How a published weights file maps onto a module's state dict.

    Attributes:
        what: The model, for messages (``"VGG-16"``).
        prefix: The prefix of the module's keys in the file (``"features."``).
        ignore: Key prefixes skipped silently (a classifier the format is known to carry).
        drop: ``(key prefix, reason)`` pairs skipped with a warning that gives the reason.
        strict: Every module key must be filled and every file key used.
        drop_unmatched: When set, file keys the module has no place for are dropped with a
            warning giving this reason (a classifier of a whole-model checkpoint), instead of
            counting as unexpected.
        convert: Turns a published format into the module's keys first (``(state, module) ->
            state``): Keras layouts, renamed modules, a gray stem for an RGB net.
    """

    what: str
    prefix: str = ""
    ignore: tuple[str, ...] = ()
    drop: tuple[tuple[str, str], ...] = ()
    strict: bool = False
    drop_unmatched: str | None = None
    convert: Callable[[dict[str, Tensor], nn.Module], dict[str, Tensor]] | None = None


def resolve_weights(reference: str | Path) -> Path:
    """The local file of a weights reference: a path, or ``scheme:rest`` (``zoo:dronet``).

    Raises:
        FileNotFoundError: No such file, and no registered scheme (the message lists them).
    """
    text = str(reference)
    path = Path(text).expanduser()
    if path.exists():
        return path
    scheme, sep, rest = text.partition(":")
    if sep and len(scheme) > 1 and scheme in WEIGHT_SOURCES:  # "C:\..." is a path
        return Path(WEIGHT_SOURCES.get(scheme)(rest))
    schemes = ", ".join(f"{s}:NAME" for s in WEIGHT_SOURCES.names())
    raise FileNotFoundError(
        f"weights not found: {text} (a local file" + (f", or {schemes}" if schemes else "") + ")"
    )


def read_weights(path: str | Path, *, what: str = "model") -> dict[str, Tensor]:
    """Read the tensors of a weights file by its suffix.

    ``.safetensors``: safetensors (never unpickled); ``.h5``/``.hdf5``: Keras 2 weights, keys
    ``layer/weight`` in Keras' own layout (a :class:`WeightLayout` ``convert`` maps them);
    anything else: a torch file read with ``weights_only=True``. A dict nested under
    ``"state_dict"`` or ``"model"`` (a training checkpoint) is unwrapped, and a ``module.`` prefix
    on every key (``nn.DataParallel``) removed.

    Raises:
        FileNotFoundError: If there is no such file.
        ValueError: If the file is not of its format or holds no mapping of names to tensors.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} weights not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".safetensors":
        state: object = _read_safetensors(path)
    elif suffix in _KERAS_SUFFIXES:
        state = _read_keras_h5(path)
    else:
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:  # noqa: BLE001 - a corrupt pickle or zip raises anything
            raise ValueError(
                f"{path}: cannot be read as {what} weights ({type(e).__name__}: {e})"
            ) from None
    return unwrap_state_dict(state, source=str(path))


def unwrap_state_dict(obj: object, *, source: str = "state dict") -> dict[str, Tensor]:
    """The tensors of a state dict, unwrapped from ``{"state_dict"|"model": ...}`` and with a
    DataParallel ``module.`` prefix removed.

    Raises:
        ValueError: If ``obj`` holds no mapping of names to tensors (the first offender named).
    """
    state = obj
    while isinstance(state, Mapping) and not any(isinstance(v, Tensor) for v in state.values()):
        inner = next((state[k] for k in _NESTED_KEYS if isinstance(state.get(k), Mapping)), None)
        if inner is None:
            break
        state = inner
    if not isinstance(state, Mapping):
        raise ValueError(f"{source}: expected a state dict, got {type(state).__name__}")
    bad = next((k for k, v in state.items() if not isinstance(v, Tensor)), None)
    if bad is not None:
        raise ValueError(
            f"{source}: expected a state dict of tensors, but {bad!r} holds a "
            f"{type(state[bad]).__name__}"
        )
    if state and all(str(k).startswith("module.") for k in state):
        state = {k.removeprefix("module."): v for k, v in state.items()}
    return {str(k): v for k, v in state.items()}


def _read_safetensors(path: Path) -> dict[str, Tensor]:
    from safetensors import SafetensorError, safe_open

    with open(path, "rb") as f:
        head = f.read(9)
    # safetensors: a little-endian u64 header length, then the JSON header's "{"; that length
    # may well start with 0x80 (pickle's PROTO opcode), so look at the header first.
    if head[8:9] != b"{" and (head.startswith(b"PK\x03\x04") or head[:1] == b"\x80"):
        raise ValueError(
            f"{path} is a pickled file (torch.save) named .safetensors; it is not unpickled"
        )
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            return {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 - safe_open API
    except (SafetensorError, OSError, ValueError) as e:
        raise ValueError(f"{path} is not a valid safetensors file: {e}") from e


def _read_keras_h5(path: Path) -> dict[str, Tensor]:
    """Every weight of a Keras 2 HDF5 file as ``{"layer/weight": tensor}``.

    Weight names lose their ``:0`` suffix and any sub-group (``conv2d_1/conv2d_1/kernel:0`` is
    ``conv2d_1/kernel``); both layouts are read: ``model.save`` (under ``model_weights``) and
    ``model.save_weights`` (layers at the top level).
    """
    import h5py
    import numpy as np

    state: dict[str, Tensor] = {}
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise ValueError(f"{path}: not a readable HDF5 file ({e})") from None
    with f:
        root = f["model_weights"] if "model_weights" in f else f
        for layer, group in root.items():
            if not isinstance(group, h5py.Group):
                continue

            def visit(name: str, obj: object, layer: str = layer) -> None:
                if not isinstance(obj, h5py.Dataset):
                    return
                key = f"{layer}/{name.rsplit('/', 1)[-1].split(':', 1)[0]}"
                if key in state:
                    raise ValueError(f"{path}: layer {layer!r} holds two weights named {key!r}")
                state[key] = torch.from_numpy(np.array(obj[()], dtype=np.float32))

            group.visititems(visit)
    return state


def _listed(keys: list[str]) -> str:
    shown = ", ".join(keys[:_SHOWN])
    return shown + (f" (and {len(keys) - _SHOWN} more)" if len(keys) > _SHOWN else "")


def check_state(
    own: Mapping[str, Tensor],
    state: Mapping[str, Tensor],
    *,
    source: str | Path,
    what: str,
    prefix: str = "",
    strict: bool = True,
) -> tuple[list[str], list[str]]:
    """Check that ``state`` fits ``own`` (a module's state dict): shapes always, keys if strict.

    Args:
        own: The module's state dict (meta tensors are fine: only shapes are read).
        state: The tensors to load, in the module's key names.
        source: The file, for messages.
        what: The model, for messages.
        prefix: How the file names the module's keys, for messages.
        strict: Missing or unexpected keys are an error.

    Returns:
        ``(missing, unexpected)``, with ``prefix`` on the keys; missing ``num_batches_tracked``
        counters are not reported.

    Raises:
        ValueError: Naming every mis-shaped key with both shapes, and (strict) the missing and
            unexpected keys.
    """
    wrong = [
        f"'{prefix}{k}': file {tuple(v.shape)}, {what} {tuple(own[k].shape)}"
        for k, v in state.items()
        if k in own and tuple(own[k].shape) != tuple(v.shape)
    ]
    missing = [f"{prefix}{k}" for k in own if k not in state and not k.endswith(_OPTIONAL_SUFFIXES)]
    unexpected = [f"{prefix}{k}" for k in state if k not in own]
    problems = []
    if wrong:
        problems.append("shape mismatch: " + "; ".join(wrong[:_SHOWN]))
    if strict and missing:
        problems.append("missing in the file: " + _listed(missing))
    if strict and unexpected:
        problems.append(f"not in {what}: " + _listed(unexpected))
    if problems:
        raise ValueError(f"{source} does not fit {what}: " + " | ".join(problems))
    return missing, unexpected


def load_weights(
    module: nn.Module,
    weights: str | Path | Mapping[str, Tensor],
    layout: WeightLayout | None = None,
    *,
    source: str | Path | None = None,
) -> LoadReport:
    """Load a weights file (or state dict) into ``module`` through its ``layout``.

    The file's key ``layout.prefix + k`` fills the module's ``k``; keys under ``layout.ignore``
    are skipped silently, keys under a ``layout.drop`` prefix with a warning naming them and the
    reason. Without ``strict``, missing and unexpected keys are reported with a warning.

    Args:
        module: Receives the tensors (on the meta device, only the check runs).
        weights: A weights reference (path, ``zoo:NAME``) or a state dict.
        layout: How the file maps onto the module; default: the module's own keys, strict.
        source: Names the weights in messages (default: the file).

    Returns:
        The :class:`LoadReport`: keys after the layout's ``convert``, with its ``prefix``.

    Raises:
        FileNotFoundError: No such file.
        ValueError: A file that is not weights, a tensor of the wrong shape, no key that fits,
            or (strict) missing / unexpected keys; the message names the keys and shapes.
    """
    layout = layout or WeightLayout(what=type(module).__name__, strict=True)
    if isinstance(weights, Mapping):
        state, source = dict(weights), source or "state dict"
    else:
        path = resolve_weights(weights)
        state, source = read_weights(path, what=layout.what), source or path
    if layout.convert is not None:
        try:
            state = layout.convert(state, module)
        except (KeyError, ValueError) as e:  # a published format that does not fit: name the file
            message = e.args[0] if e.args else str(e)
            raise type(e)(f"{source}: {message}") from None
    own = module.state_dict()
    found: dict[str, Tensor] = {}
    unused: dict[str, Tensor] = {}
    dropped: dict[str, list[str]] = {}
    for key, tensor in state.items():
        reason = next((r for p, r in layout.drop if key.startswith(p)), None)
        if reason is not None:
            dropped.setdefault(reason, []).append(key)
        elif key.startswith(layout.ignore):
            continue
        elif key.startswith(layout.prefix) and key.removeprefix(layout.prefix) in own:
            found[key.removeprefix(layout.prefix)] = tensor
        elif layout.drop_unmatched is not None:
            dropped.setdefault(layout.drop_unmatched, []).append(key)
        else:
            unused[key] = tensor
    if not found and own:
        sample = ", ".join(list(state)[:5]) or "(empty)"
        wanted = f"'{layout.prefix}*' keys" if layout.prefix else f"key such as {next(iter(own))!r}"
        raise ValueError(
            f"{source}: no {wanted}, so these are not {layout.what} weights (first keys: {sample})"
        )
    missing, _ = check_state(
        own, found, source=source, what=layout.what, prefix=layout.prefix, strict=False
    )
    unexpected = list(unused)
    if layout.strict and (missing or unexpected):
        raise ValueError(
            f"{source} does not fit {layout.what}: missing in the file: "
            f"{_listed(missing) or 'none'} | not in {layout.what}: {_listed(unexpected) or 'none'}"
        )
    if not _on_meta(module):
        dtypes = {k: own[k].dtype for k in found}
        module.load_state_dict({k: v.to(dtypes[k]) for k, v in found.items()}, strict=False)
    for reason, keys in dropped.items():
        warnings.warn(f"{source}: dropped {keys} ({reason})", UserWarning, stacklevel=2)
    if missing or unexpected:
        warnings.warn(
            f"{source}: loaded {layout.what} with missing keys {missing or 'none'} "
            f"(left at their initial values) and unexpected keys {unexpected or 'none'} (ignored)",
            UserWarning,
            stacklevel=2,
        )
    return LoadReport(missing, unexpected, [k for keys in dropped.values() for k in keys])


def _on_meta(module: nn.Module) -> bool:
    tensor = next(iter(module.state_dict().values()), None)
    return tensor is not None and tensor.is_meta
