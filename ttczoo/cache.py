"""Where ttczoo keeps generated data and downloaded files."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["ttczoo_home"]


def ttczoo_home() -> Path:
    """The cache root: ``$TTCZOO_HOME``, else ``~/.cache/ttczoo``."""
    return Path(os.environ.get("TTCZOO_HOME", "~/.cache/ttczoo")).expanduser()
