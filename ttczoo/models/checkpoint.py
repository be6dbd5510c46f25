"""Reading a training checkpoint (a ``.ckpt`` that ``fit`` writes) safely, with messages that
say what the file is when it is not one.

    path ──is a file?──► format by its first bytes ──torch file──► torch.load(weights_only=True)
         ──a dict with "state_dict"?──► the checkpoint

Nothing is unpickled beyond tensors and plain values (:func:`~ttczoo.models.weights.
read_torch_file`): a checkpoint that ttczoo wrote holds nothing else, so no path needs more and
there is no switch for it. A safetensors or HDF5 weights file, a truncated or foreign file, and a
pickle that would run code each get a message naming the file and saying what it is instead.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ttczoo.models.weights import (
    NotATorchFileError,
    UnsafeFileError,
    read_torch_file,
    weights_format,
)

__all__ = ["CheckpointError", "UnsafeFileError", "read_checkpoint"]


class CheckpointError(ValueError):
    """A file given as a training checkpoint that is not one (the message says what it is)."""


_OTHER_FORMATS = {
    "safetensors": "a safetensors weights file (a zoo entry's or convert's), not a training "
    "checkpoint; start from it with --model.init_weights FILE, or give the .ckpt that fit wrote",
    "hdf5": "an HDF5 file (Keras weights or windows), not a training checkpoint",
}


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The contents of a Lightning checkpoint: ``state_dict``, ``hyper_parameters``, ...

    Raises:
        FileNotFoundError: No such file (or a folder).
        UnsafeFileError: It holds Python objects that would run code if unpickled (refused;
            nothing of it ran).
        CheckpointError: A weights file of another format, a truncated or foreign file, or a
            torch file that is no Lightning checkpoint (no ``state_dict``). Both are
            ``ValueError``: one ``except ValueError`` catches every bad file.
    """
    path = Path(path)
    if not path.is_file():
        what = "is a folder, not a checkpoint file" if path.is_dir() else "no such file"
        raise FileNotFoundError(f"{path}: {what}")
    fmt = weights_format(path)
    if fmt in _OTHER_FORMATS:
        raise CheckpointError(f"{path} is {_OTHER_FORMATS[fmt]}")
    try:
        checkpoint = read_torch_file(path, what="a checkpoint")
    except NotATorchFileError as e:
        raise CheckpointError(
            f"{path}: not a readable ttczoo checkpoint: {e.problem} (a .ckpt that fit wrote is a "
            "whole zip archive)"
        ) from None
    if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
        found = type(checkpoint).__name__
        raise CheckpointError(
            f"{path}: a torch file, but not a training checkpoint (a {found} without "
            "'state_dict'); a state dict of weights starts a run with --model.init_weights FILE"
        )
    return checkpoint
