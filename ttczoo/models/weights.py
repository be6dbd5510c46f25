"""Weights files -> modules: the one loader that backbones, converters and the zoo share.

Every ``pretrained=`` of a backbone, every converter of published weights and every zoo entry
goes through here, so all of them read files the same way (no pickled modules:
``torch.load(weights_only=True)``, safetensors, or Keras 2 HDF5; nothing downloaded) and fail
the same way: a missing file names the path, a tensor of the wrong shape names the key, the
expected and the found shape, and keys that do not fit are listed by name. A torch file that
holds anything beyond tensors and plain values is refused unread (:class:`UnsafeFileError`);
there is no switch to unpickle it. Weights are written the same way too: atomically
(:func:`write_weights`), so a full disk leaves no half file.

    reference ──resolve_weights──► file ──read_weights──► {key: tensor}
        ──layout.convert (a published format) / ignore / drop──► module keys
        ──check_state──► module.load_state_dict

A module says how its published weights are laid out with a :class:`WeightLayout` (timm's
``pretrained_cfg`` + ``checkpoint_filter_fn``, in one record). A reference ``scheme:rest`` is
resolved by the weights source registered under ``scheme`` (the zoo registers ``zoo``), so this
package never imports what lies above it.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import pickle
import re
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
    "NotATorchFileError",
    "UnsafeFileError",
    "WeightLayout",
    "check_state",
    "describe_os_error",
    "load_weights",
    "read_torch_file",
    "read_weights",
    "resolve_weights",
    "unwrap_state_dict",
    "weights_format",
    "write_atomically",
    "write_weights",
]

# Wrappers that training scripts put around a state dict (timm's train.py, Lightning, ...).
_NESTED_KEYS = ("state_dict", "model")
# A counter, not a weight: files saved before PyTorch 0.4.1 (e.g. pytorch-i3d's) lack it.
_OPTIONAL_SUFFIXES = ("num_batches_tracked",)
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
# Objects training scripts save beside their weights (timm's train.py: its argparse namespace;
# a config holding paths); constructing them runs no code of the file's choosing.
_SAFE_GLOBALS = (
    argparse.Namespace,
    pathlib.PosixPath,
    pathlib.WindowsPath,
    pathlib.PurePosixPath,
    pathlib.PureWindowsPath,
)
# Keys listed in a message before "and N more".
_SHOWN = 8
# torch's weights-only unpickler names the callable it refused in this phrase.
_REFUSED_GLOBAL = re.compile(r"GLOBAL (\S+) was not an allowed global")


class UnsafeFileError(ValueError):
    """A file that would run code if it were unpickled: refused, and nothing of it was run."""


class NotATorchFileError(ValueError):
    """A file ``torch.load`` cannot read: ``problem`` says how (truncated, another format)."""

    def __init__(self, message: str, problem: str) -> None:
        super().__init__(message)
        self.problem = problem


class LoadReport(NamedTuple):
    """What a load left out.

    A file key the module has no place for is an error, unless its layout ignores or drops it,
    so a successful load has only these two kinds of gaps.

    Attributes:
        missing: The module's keys the file lacks (left at their initial values; a layout that
            is not ``strict`` allows them).
        dropped: The file's keys dropped on purpose, e.g. a classifier the head replaces.
    """

    missing: list[str]
    dropped: list[str]


@dataclass(frozen=True)
class WeightLayout:
    """How a published weights file maps onto a module's state dict.

    Attributes:
        what: The model, for messages (``"VGG-16"``).
        ignore: Key prefixes skipped silently (a classifier the format is known to carry).
        drop: ``(key prefix, reason)`` pairs skipped with a warning that gives the reason.
        strict: Every module key must be filled; otherwise missing ones are warned about. (A
            file key with no place in the module is always an error, unless ignored or dropped:
            it means another architecture.)
        drop_unmatched: When set, file keys the module has no place for are dropped with a
            warning giving this reason (a classifier of a whole-model checkpoint), instead of
            counting as unexpected.
        convert: Turns a published format into the module's keys first (``(state, module) ->
            state``): Keras layouts, renamed modules, a gray stem for an RGB net.
    """

    what: str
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


def weights_format(path: str | Path) -> str:
    """``"safetensors"``, ``"hdf5"`` or ``"torch"``: a file's format by its first bytes, not its
    name (a download's URL may have none)."""
    with open(path, "rb") as f:
        head = f.read(9)
    if head.startswith(_HDF5_MAGIC):
        return "hdf5"
    # safetensors: a little-endian u64 header length, then the JSON header's "{"; that length
    # may well start with 0x80 (pickle's PROTO opcode), so look at the header's "{" first.
    if head[8:9] == b"{":
        return "safetensors"
    return "torch"


def read_weights(path: str | Path, *, what: str = "model") -> dict[str, Tensor]:
    """Read the tensors of a weights file, by its format (:func:`weights_format`).

    Safetensors is read with ``safe_open`` (never unpickled); HDF5 as Keras 2 weights, keys
    ``layer/weight`` in Keras' own layout (a :class:`WeightLayout` ``convert`` maps them);
    anything else as a torch file with ``weights_only=True`` (plain tensors and containers, plus
    the argument namespaces and paths that training scripts save beside them). A state dict
    nested under ``"state_dict"`` or ``"model"`` (a training checkpoint) is unwrapped, and a
    ``module.`` prefix on every key (``nn.DataParallel``) removed.

    Raises:
        FileNotFoundError: If there is no such file.
        ValueError: If the file is not of its format or holds no mapping of names to tensors.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} weights not found: {path}")
    fmt = weights_format(path)
    if path.suffix.lower() == ".safetensors" and fmt != "safetensors":
        raise ValueError(
            f"{path} is named .safetensors but is not a safetensors file (a torch pickle?); it is "
            "not unpickled"
        )
    if fmt == "safetensors":
        state: object = _read_safetensors(path)
    elif fmt == "hdf5":
        state = _read_keras_h5(path)
    else:
        state = read_torch_file(path, what=f"{what} weights")
    return unwrap_state_dict(state, source=str(path))


def read_torch_file(path: str | Path, *, what: str = "a torch file") -> object:
    """What a ``torch.save`` file holds, read with ``torch.load(weights_only=True)``: tensors,
    containers, plain values and the few harmless objects training scripts save beside them
    (argument namespaces, paths). Nothing else is unpickled, so nothing in the file runs.

    Args:
        path: The file (zip or legacy torch format).
        what: What the file should be, for messages (``"a checkpoint"``, ``"VGG-16 weights"``).

    Raises:
        UnsafeFileError: The file holds other Python objects (named), which would run code
            of the file's choosing if unpickled.
        NotATorchFileError: The file is not a torch file: truncated, empty, or another format.
    """
    path = Path(path)
    try:
        # A plain pickle makes torch warn about its protocol before refusing it: say it once.
        with torch.serialization.safe_globals(list(_SAFE_GLOBALS)), warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Detected pickle protocol", UserWarning)
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        refused = _REFUSED_GLOBAL.search(str(e))
        if refused is not None:
            raise UnsafeFileError(
                f"{path}: refused: it holds a Python object ({refused.group(1)}) that would run "
                "code if it were unpickled; ttczoo reads only tensors and plain values from a "
                "torch file, so nothing of it was unpickled"
            ) from None
        problem = "not a torch file (a pickle of another kind, left unread)"
    except EOFError:
        problem = "empty, or cut off"
    except RuntimeError as e:  # the zip reader: "failed finding central directory"
        problem = "truncated: its zip archive is incomplete" if "zip" in str(e) else _first_line(e)
    except OSError as e:
        problem = describe_os_error(e)
    except Exception:  # noqa: BLE001 - bytes read as pickle opcodes fail in any way
        problem = "not a torch file (text, or another format)"
    raise NotATorchFileError(f"{path}: cannot be read as {what}: {problem}", problem) from None


def _first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0].split(". ")[0] if text else type(error).__name__


def write_atomically(path: str | Path, write: Callable[[Path], object], *, what: str) -> Path:
    """Have ``write(tmp)`` fill a temporary file beside ``path``, then rename it onto ``path``:
    ``path`` is never half-written, and after a failure (a full disk) it is as it was.

    Raises:
        OSError: The write or the rename failed (the message names ``path`` and says that it is
            unchanged); the temporary file is removed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    except OSError as e:
        raise OSError(
            e.errno,
            f"writing {what} {path} failed: {e.strerror or e}; "
            + ("the previous file is unchanged" if path.exists() else "nothing was written"),
        ) from e
    finally:
        tmp.unlink(missing_ok=True)
    return path


def describe_os_error(error: OSError) -> str:
    """An ``OSError`` as one line without its ``[Errno N]`` prefix, naming its file."""
    text = error.strerror or str(error)
    if error.filename is not None and str(error.filename) not in text:
        text += f": {error.filename}"
    return text


def write_weights(
    state: Mapping[str, Tensor],
    path: str | Path,
    metadata: dict[str, str] | None = None,
    *,
    safetensors: bool | None = None,
) -> Path:
    """Write a state dict atomically (:func:`write_atomically`) as safetensors or as a
    ``torch.save`` file (``safetensors=None``: by the suffix, ``.safetensors`` or not).

    Keep ``metadata`` (safetensors only) to one key: safetensors writes several in no fixed
    order, and the same weights would then hash differently from one write to the next.
    """
    tensors = {k: v.detach().contiguous().cpu() for k, v in state.items()}
    if safetensors is None:
        safetensors = Path(path).suffix.lower() == ".safetensors"

    def write(tmp: Path) -> None:
        if safetensors:
            from safetensors.torch import save_file

            save_file(tensors, str(tmp), metadata)
        else:
            torch.save(tensors, tmp)
        tmp.chmod(0o644)

    return write_atomically(path, write, what="weights")


def unwrap_state_dict(obj: object, *, source: str = "state dict") -> dict[str, Tensor]:
    """The tensors of a state dict, unwrapped from ``{"state_dict"|"model": ...}`` and with a
    DataParallel ``module.`` prefix removed.

    Raises:
        ValueError: If ``obj`` holds no mapping of names to tensors (the first offender named).
    """
    state = obj
    while isinstance(state, Mapping):
        # A checkpoint keeps its weights under one of these, beside counters and settings.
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
    names: Mapping[str, str] | None = None,
    strict: bool = True,
) -> list[str]:
    """Check that ``state`` fits ``own`` (a module's state dict) key by key and shape by shape.

    Args:
        own: The module's state dict (meta tensors are fine: only shapes are read).
        state: The tensors to load, in the module's key names.
        source: The file, for messages.
        what: The model, for messages.
        names: The file's name of a ``state`` key where it differs (``rgb_net.0.0.weight`` for
            ``backbone.features.0.weight``), for messages.
        strict: Missing keys are an error too (otherwise they are returned).

    Returns:
        The missing keys (``num_batches_tracked`` counters are not reported).

    Raises:
        ValueError: Naming every mis-shaped key with both shapes, the keys ``own`` has no place
            for, and (strict) the missing ones.
    """
    names = names or {}

    def named(key: str) -> str:
        return f"'{names[key]}' (-> '{key}')" if names.get(key, key) != key else f"'{key}'"

    wrong = [
        f"{named(k)}: file {tuple(v.shape)}, {what} {tuple(own[k].shape)}"
        for k, v in state.items()
        if k in own and tuple(own[k].shape) != tuple(v.shape)
    ]
    missing = [k for k in own if k not in state and not k.endswith(_OPTIONAL_SUFFIXES)]
    unexpected = [names.get(k, k) for k in state if k not in own]
    problems = []
    if wrong:
        problems.append("shape mismatch: " + "; ".join(wrong[:_SHOWN]))
    if strict and missing:
        problems.append("missing in the file: " + _listed(missing))
    if unexpected:
        problems.append(f"not in {what}: " + _listed(unexpected))
    if problems:
        raise ValueError(f"{source} does not fit {what}: " + " | ".join(problems))
    return missing


def load_weights(
    module: nn.Module,
    weights: str | Path | Mapping[str, Tensor],
    layout: WeightLayout | None = None,
    *,
    source: str | Path | None = None,
) -> LoadReport:
    """Load a weights file (or state dict) into ``module`` through its ``layout``.

    The file's key ``k`` (after ``layout.convert``) fills the module's ``k``; keys under
    ``layout.ignore`` are skipped silently, keys under a ``layout.drop`` prefix (or, with
    ``drop_unmatched``, keys that fit nothing) with a warning naming them and the reason. Any
    other key the module has no place for is an error. Without ``strict``, missing keys are
    allowed, with a warning.

    Args:
        module: Receives the tensors (on the meta device, only the check runs).
        weights: A weights reference (path, ``zoo:NAME``) or a state dict.
        layout: How the file maps onto the module; default: the module's own keys, strict.
        source: Names the weights in messages (default: the file).

    Returns:
        The :class:`LoadReport`, in the module's key names.

    Raises:
        FileNotFoundError: No such file.
        ValueError: A file that is not weights, a tensor of the wrong shape, no key that fits,
            keys of another architecture, or (strict) missing keys; messages name the file's
            keys and both shapes.
    """
    layout = layout or WeightLayout(what=type(module).__name__, strict=True)
    if isinstance(weights, Mapping):
        state, source = dict(weights), source or "state dict"
    else:
        path = resolve_weights(weights)
        state, source = read_weights(path, what=layout.what), source or path
    file_key = {id(v): k for k, v in state.items()}  # a renamed tensor is the same object
    if layout.convert is not None:
        try:
            state = layout.convert(state, module)
        except (KeyError, ValueError) as e:  # a published format that does not fit: name the file
            message = e.args[0] if e.args else str(e)
            raise type(e)(f"{source}: {message}") from None
    own = module.state_dict()
    found: dict[str, Tensor] = {}
    names: dict[str, str] = {}
    dropped: dict[str, list[str]] = {}
    for key, tensor in state.items():
        name = file_key.get(id(tensor), key)
        reason = next((r for p, r in layout.drop if key.startswith(p)), None)
        if reason is not None:
            dropped.setdefault(reason, []).append(name)
        elif key.startswith(layout.ignore):
            continue
        elif key in own:
            found[key], names[key] = tensor, name
        elif layout.drop_unmatched is not None:
            dropped.setdefault(layout.drop_unmatched, []).append(name)
        else:
            found[key] = tensor  # no place for it: check_state names it
            names[key] = name
    if not any(k in own for k in found) and own:
        sample = ", ".join(list(file_key.values())[:5]) or "(empty)"
        raise ValueError(
            f"{source}: no key such as {next(iter(own))!r}, so these are not {layout.what} "
            f"weights (first keys: {sample})"
        )
    missing = check_state(
        own, found, source=source, what=layout.what, names=names, strict=layout.strict
    )
    if not _on_meta(module):
        dtypes = {k: own[k].dtype for k in found}
        module.load_state_dict({k: v.to(dtypes[k]) for k, v in found.items()}, strict=False)
    for reason, keys in dropped.items():
        warnings.warn(f"{source}: dropped {keys} ({reason})", UserWarning, stacklevel=2)
    if missing:
        warnings.warn(
            f"{source}: loaded {layout.what} with missing keys {missing} (left at their "
            "initial values)",
            UserWarning,
            stacklevel=2,
        )
    return LoadReport(missing, [k for keys in dropped.values() for k in keys])


def _on_meta(module: nn.Module) -> bool:
    tensor = next(iter(module.state_dict().values()), None)
    return tensor is not None and tensor.is_meta
