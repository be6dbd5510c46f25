"""The one exception the zoo raises for problems a user can act on."""

from __future__ import annotations

__all__ = ["ZooError"]


class ZooError(Exception):
    """A zoo entry, manifest, file or download that cannot be used.

    The message says why and what to do.
    """
