"""Loading pretrained backbone weights from a local file, with reports that name the keys.

Every backbone's ``pretrained=`` goes through here, so all of them read files the same way (no
pickled modules: ``torch.load(weights_only=True)`` or safetensors, nothing downloaded) and fail
the same way: a missing file names the path, a tensor of the wrong shape names the key, the
expected and the found shape, and keys that do not fit are listed by name.

    file --read_state_dict--> {key: tensor} --load_state_dict_into(module, prefix, ...)--> module
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import torch
from torch import Tensor, nn

__all__ = ["LoadReport", "load_state_dict_into", "read_state_dict", "resolve_weights"]

# Wrappers that training scripts put around a state dict (timm's train.py, Lightning, ...).
_NESTED_KEYS = ("state_dict", "model")
# A counter, not a weight: files saved before PyTorch 0.4.1 (e.g. pytorch-i3d's) lack it.
_OPTIONAL_SUFFIXES = ("num_batches_tracked",)


# ``pretrained="scheme:NAME"`` -> module whose ``resolve_weights(reference)`` gives a local file.
# Looked up by name so that models/ does not depend on the layers above it (the zoo).
WEIGHT_SCHEMES = {"zoo": "ttczoo.zoo"}


def resolve_weights(pretrained: str | Path) -> str | Path:
    """A local path for ``pretrained``: a path as is, ``zoo:NAME`` through the zoo (verified)."""
    text = str(pretrained)
    scheme, sep, _ = text.partition(":")
    if sep and scheme in WEIGHT_SCHEMES and not Path(text).exists():
        import importlib

        return importlib.import_module(WEIGHT_SCHEMES[scheme]).resolve_weights(text)
    return pretrained


class LoadReport(NamedTuple):
    """What a load left out, by the file's key names.

    Attributes:
        missing: The module's keys the file lacks (left at their initial values).
        unexpected: The file's keys the module has no place for (ignored).
        dropped: The file's keys dropped on purpose, e.g. a classifier the head replaces.
    """

    missing: list[str]
    unexpected: list[str]
    dropped: list[str]


def read_state_dict(path: str | Path, *, what: str) -> dict[str, Tensor]:
    """Read a state dict from a local ``.pt``/``.pth``/``.bin`` or ``.safetensors`` file.

    A dict nested under ``"state_dict"`` or ``"model"`` (a training checkpoint) is unwrapped, and
    a ``module.`` prefix on every key (``nn.DataParallel``) is removed.

    Args:
        path: The file.
        what: The model, for messages (``"ResNet-50"``).

    Raises:
        FileNotFoundError: If there is no such file.
        ValueError: If the file does not hold a mapping of names to tensors.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"pretrained {what} weights not found: {path}")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        state = load_file(str(path), device="cpu")
    else:
        state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, Mapping):
        raise ValueError(f"{path}: expected a state dict, got {type(state).__name__}")
    for nested in _NESTED_KEYS:
        inner = state.get(nested)
        if isinstance(inner, Mapping):
            state = inner
            break
    bad = next((k for k, v in state.items() if not isinstance(v, Tensor)), None)
    if bad is not None:
        raise ValueError(
            f"{path}: expected a state dict of tensors, but {bad!r} holds a "
            f"{type(state[bad]).__name__}"
        )
    if state and all(k.startswith("module.") for k in state):
        state = {k.removeprefix("module."): v for k, v in state.items()}
    return dict(state)


def load_state_dict_into(
    module: nn.Module,
    state: Mapping[str, Tensor],
    *,
    source: str | Path,
    what: str,
    prefix: str = "",
    ignore: Sequence[str] = (),
    drop: Mapping[str, str] | None = None,
    strict: bool = False,
) -> LoadReport:
    """Copy the tensors of ``state`` into ``module`` after checking every key and shape.

    The file's key ``prefix + k`` fills the module's ``k``. Keys that start with one of ``ignore``
    are skipped silently (a classifier the file format is documented to carry); keys that start
    with one of ``drop`` are skipped with a warning that names them and gives the reason.

    Args:
        module: Receives the tensors.
        state: The file's state dict.
        source: The file, for messages.
        what: The model, for messages (``"VGG-16"``).
        prefix: Prefix of the module's keys in the file (``"features."``).
        ignore: Key prefixes skipped without a word.
        drop: Key prefix -> reason, skipped with a warning.
        strict: Missing or unexpected keys raise instead of warning.

    Returns:
        The :class:`LoadReport`, in the file's key names.

    Raises:
        ValueError: If no key fits the module, a tensor's shape differs, or (``strict``) a key is
            missing or unexpected.
    """
    drop = dict(drop or {})
    own = module.state_dict()
    found: dict[str, Tensor] = {}
    unexpected: list[str] = []
    dropped: dict[str, list[str]] = {reason: [] for reason in drop.values()}
    for key, tensor in state.items():
        reason = next((r for p, r in drop.items() if key.startswith(p)), None)
        if reason is not None:
            dropped[reason].append(key)
        elif key.startswith(tuple(ignore)):
            continue
        elif key.startswith(prefix) and key.removeprefix(prefix) in own:
            found[key.removeprefix(prefix)] = tensor
        else:
            unexpected.append(key)
    if not found:
        sample = ", ".join(list(state)[:5]) or "(empty)"
        wanted = f"'{prefix}*' keys" if prefix else f"key of {what} (such as {next(iter(own))!r})"
        raise ValueError(
            f"{source}: no {wanted}, so this is not a {what} state dict (first keys: {sample})"
        )
    for key, tensor in found.items():
        if own[key].shape != tensor.shape:
            raise ValueError(
                f"{source}: '{prefix}{key}' has shape {tuple(tensor.shape)}, "
                f"{what} expects {tuple(own[key].shape)}"
            )
    missing = [f"{prefix}{k}" for k in own if k not in found and not k.endswith(_OPTIONAL_SUFFIXES)]
    if strict and (missing or unexpected):
        raise ValueError(
            f"{source}: does not match {what}: missing keys {missing or 'none'}, "
            f"unexpected keys {unexpected or 'none'}"
        )
    module.load_state_dict(found, strict=False)
    for reason, keys in dropped.items():
        if keys:
            warnings.warn(f"{source}: dropped {keys} ({reason})", UserWarning, stacklevel=3)
    if missing or unexpected:
        warnings.warn(
            f"{source}: loaded {what} with missing keys {missing or 'none'} "
            f"(left at random init) and unexpected keys {unexpected or 'none'} (ignored)",
            UserWarning,
            stacklevel=3,
        )
    return LoadReport(missing, unexpected, [k for keys in dropped.values() for k in keys])
