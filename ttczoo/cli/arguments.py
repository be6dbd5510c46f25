"""The tools' command lines, with a bad argument as one ``error:`` line (exit 2).

jsonargparse's and argparse's own handlers print the whole usage block before the one line that
matters; here the parser raises instead and the error becomes a
:class:`~ttczoo.cli.errors.UserError` naming the option and the value, with ``--help`` as the
hint. Also the checks every command makes before its work starts: option values in range
(:func:`positive_int` and friends, argparse ``type=`` functions) and output paths that can be
written (:func:`output_file`, :func:`output_folder`).
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path
from typing import Any

import yaml

from ttczoo.cli.data_errors import one_line
from ttczoo.cli.errors import USAGE, UserError

__all__ = [
    "CommandParser",
    "fraction",
    "non_negative_float",
    "output_file",
    "output_folder",
    "positive_float",
    "positive_int",
    "run_cli",
    "yaml_config",
]


def run_cli(components: Any, args: list[str], *, prog: str, **kwargs: Any) -> Any:
    """``jsonargparse.CLI(components, args=args, prog=prog, **kwargs)``; a parse error raises
    :class:`UserError` (exit 2) instead of printing the usage."""
    from jsonargparse import CLI  # here: the argparse tools (stream, export) need none of it

    try:
        return CLI(components, args=args, prog=prog, exit_on_error=False, **kwargs)
    except argparse.ArgumentError as e:
        raise UserError(
            f"{prog}: {one_line(e)}", hint=f"{prog} --help lists the options", code=USAGE
        ) from None


class CommandParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors are one ``error:`` line (:class:`UserError`,
    exit 2) instead of the usage block; ``--help`` works as usual."""

    def error(self, message: str):  # type: ignore[override] - raises instead of exiting
        raise UserError(
            f"{self.prog}: {message}", hint=f"{self.prog} --help lists the options", code=USAGE
        )


def _number(text: str, kind: type) -> float | int:
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected {'an integer' if kind is int else 'a number'}, got {text!r}"
        ) from None


def positive_int(text: str) -> int:
    """argparse type: an integer > 0."""
    value = _number(text, int)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a number > 0."""
    value = _number(text, float)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """argparse type: a number >= 0."""
    value = _number(text, float)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text}")
    return value


def fraction(text: str) -> float:
    """argparse type: a number in [0, 1]."""
    value = _number(text, float)
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text}")
    return value


def _writable_folder(option: str, folder: Path, given: Path) -> None:
    """Raise UserError naming ``option`` and its value ``given`` unless ``folder`` exists as a
    folder we can write in, or can be made."""
    ancestor = folder
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UserError(f"{option} {given}: {ancestor} is a file, not a folder", code=USAGE)
    try:  # the real test (permissions, read-only mounts, /proc): write and remove a probe
        fd, probe = tempfile.mkstemp(prefix=".ttczoo-probe-", dir=ancestor)
    except OSError as e:
        raise UserError(
            f"{option} {given}: cannot write in {ancestor} ({e.strerror or e})", code=USAGE
        ) from None
    os.close(fd)
    os.unlink(probe)


def output_file(option: str, path: str | os.PathLike) -> Path:
    """Check, before any work, that ``option``'s ``path`` can be written as a file (it is no
    folder; its folder exists or can be made, and can be written in); nothing is created.

    Raises:
        UserError: Naming the option and why (exit 2).
    """
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{option} {path}: is a folder; give a file name", code=USAGE)
    if path.exists():  # a file (or /dev/null) to overwrite: its own permission, not its folder's
        if not os.access(path, os.W_OK):
            raise UserError(f"{option} {path}: cannot write it (permission denied)", code=USAGE)
        return path
    _writable_folder(option, path.parent, path)
    return path


def output_folder(option: str, path: str | os.PathLike) -> Path:
    """Check, before any work, that ``option``'s folder ``path`` exists or can be made, and can
    be written in; nothing is created.

    Raises:
        UserError: Naming the option and why (exit 2).
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserError(f"{option} {path}: is a file, not a folder", code=USAGE)
    _writable_folder(option, path, path)
    return path


def yaml_config(value: str, option: str = "--config") -> dict:
    """The options in the config file ``value`` (a YAML mapping), checked before anything reads
    it: a missing file, a folder, a binary or empty file, a YAML error (with its line) and YAML
    that is not a mapping of options (``hello``, a list) each name the file.

    Raises:
        UserError: Naming ``option`` and the file (exit 2).
    """
    path = Path(value)
    if not path.is_file():
        what = "is a folder" if path.is_dir() else "no such file"
        raise UserError(f"{option} {value}: {what}", code=USAGE)
    try:
        loaded = yaml.safe_load(path.read_text())
    except UnicodeDecodeError:
        raise UserError(f"{option} {value}: not a text file (YAML expected)", code=USAGE) from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise UserError(f"{option} {value}: not valid YAML: {problem}{where}", code=USAGE) from None
    if loaded is None:
        raise UserError(f"{option} {value}: empty (a YAML mapping of options expected)", code=USAGE)
    if not isinstance(loaded, dict):
        raise UserError(
            f"{option} {value}: not a YAML mapping of options (it reads as a "
            f"{type(loaded).__name__}: {str(loaded)[:40]!r})",
            hint="a config holds sections such as 'model:', 'data:' and 'trainer:'",
            code=USAGE,
        )
    return loaded
