"""The error every data format raises for data on disk that ttczoo cannot use.

Recordings, ``.h5`` windows, videos, raw ``.mat`` files, calibrations, box files and annotation
all raise a subclass of :class:`DataError`: the message names the file (and the frame, line or
key), the ``hint`` says what to do. A command turns it into one ``error:`` line and the hint
(exit status 1); a library user gets an ordinary ``ValueError``.
"""

from __future__ import annotations

__all__ = ["DataError"]


class DataError(ValueError):
    """Data on disk that ttczoo cannot use.

    Args:
        message: What is wrong, naming the file (and frame, line or key).
        hint: What to do about it, or None.
    """

    def __init__(self, message: str, *, hint: str | None = None) -> None:
        super().__init__(message)
        # An attribute, not an argument, so that pickling (a worker's error) keeps it.
        self.hint = hint
