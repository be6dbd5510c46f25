"""Errors on user input as one short message, not a traceback: what every command prints.

A command raises :class:`UserError` (or ``SystemExit("error: ...")``) with a message that names
the file, key or value, and maybe a hint; :func:`run_command` prints it to stderr and exits 2 for
usage (bad arguments) or 1 for data (a file that is missing, broken or of the wrong kind). Any
other exception that escapes a command gets the same one-line treatment, naming its type, with
a pointer to ``--debug``: ``--debug`` anywhere on the command line (or ``TTCZOO_DEBUG=1``) lets
every error through with its traceback.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

__all__ = ["DATA", "DEBUG_ENV", "USAGE", "UserError", "pop_debug", "run_command"]

#: Exit status of a usage error (bad arguments) and of a data error (bad files).
USAGE, DATA = 2, 1
DEBUG_ENV = "TTCZOO_DEBUG"
_INTERRUPTED = 130


class UserError(Exception):
    """Bad user input: ``message`` names the file, key or value; ``hint`` says what to do.

    Args:
        message: One line, e.g. ``"--ckpt_path runs/x.ckpt: no such file"``.
        hint: What to do instead (printed on its own line), or None.
        code: :data:`USAGE` (2) for arguments, :data:`DATA` (1) for files and data.
    """

    def __init__(self, message: str, *, hint: str | None = None, code: int = DATA) -> None:
        super().__init__(message)
        self.message, self.hint, self.code = message, hint, code

    def __str__(self) -> str:
        return self.message if self.hint is None else f"{self.message}\n  hint: {self.hint}"


def pop_debug(argv: list[str]) -> tuple[list[str], bool]:
    """``argv`` without ``--debug``, and whether it or ``TTCZOO_DEBUG=1`` asked for tracebacks."""
    debug = os.environ.get(DEBUG_ENV, "").strip().lower() in ("1", "true", "yes")
    kept = [a for a in argv if a != "--debug"]
    return kept, debug or len(kept) != len(argv)


def run_command(command: Callable[[list[str]], object], argv: list[str], *, debug: bool) -> None:
    """Run ``command(argv)``; turn what escapes it into one ``error:`` line and an exit status."""
    try:
        command(argv)
    except UserError as e:
        if debug:
            raise
        _print_error(str(e))
        raise SystemExit(e.code) from None
    except KeyboardInterrupt:
        if debug:
            raise
        print("interrupted", file=sys.stderr)
        raise SystemExit(_INTERRUPTED) from None
    except SystemExit:
        raise
    except Exception as e:  # noqa: BLE001 - the last line of defence against a traceback
        if debug:
            raise
        text = str(e).strip().splitlines()
        _print_error(
            f"{type(e).__name__}: {text[0] if text else 'no message'}"
            + "".join(f"\n  {line}" for line in text[1:4])
            + f"\n  (rerun with --debug or {DEBUG_ENV}=1 for the traceback)"
        )
        raise SystemExit(DATA) from None


def _print_error(message: str) -> None:
    print(message if message.startswith("error:") else f"error: {message}", file=sys.stderr)
