"""The data commands' errors as messages: bad data on disk becomes one :class:`UserError`.

Light (no Lightning, no torch), so that ``annotate`` starts fast; ``data`` and ``baseline``
use it too.
"""

from __future__ import annotations

import contextlib
import errno
from collections.abc import Iterator

from ttczoo.cache import ttczoo_home
from ttczoo.cli.errors import DATA, UserError
from ttczoo.data.errors import DataError

__all__ = ["data_errors", "one_line"]


@contextlib.contextmanager
def data_errors(*, missing_hint: str = "check the path") -> Iterator[None]:
    """Errors of data on disk as :class:`UserError` (exit 1): ttczoo's data errors with their
    hints, missing files (with ``missing_hint``), failed writes (a full disk: what to free)."""
    try:
        yield
    except DataError as e:
        raise UserError(str(e), hint=e.hint, code=DATA) from e
    except FileNotFoundError as e:
        raise UserError(str(e), hint=missing_hint, code=DATA) from e
    except OSError as e:
        hint = None
        if e.errno == errno.ENOSPC:
            hint = (
                "free space on that disk (the synthetic worlds and ingested videos are cached "
                f"in {ttczoo_home()}: TTCZOO_HOME moves them)"
            )
        raise UserError(str(e), hint=hint, code=DATA) from e


def one_line(text: object) -> str:
    """A multi-line message (jsonargparse's, YAML's) as one line."""
    return " ".join(line.strip() for line in str(text).strip().splitlines())
