"""A folder's files written all at once: into a hidden folder inside it, then renamed into place.

What export and report write is several files that belong together; a failure half-way (an
operator ONNX lacks, a plot, a full disk, Ctrl-C) must leave the folder as it was, never a mix
of the old files and some new ones.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

__all__ = ["staged_into"]


def _missing_folders(folder: Path) -> list[Path]:
    """``folder`` and those of its parents that do not exist yet, deepest first."""
    missing = []
    while not folder.exists() and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    return missing


@contextlib.contextmanager
def staged_into(
    folder: str | Path, *, prefix: str, last: str | None = None, stale: Iterable[str] = ()
) -> Iterator[Path]:
    """A hidden folder inside ``folder`` (made when missing) to write files into.

    When the block ends well its files are renamed into ``folder``, ``last`` after all the
    others (an earlier ``last`` is removed first: until the new one is there the folder does not
    read as complete), and the names in ``stale`` that it did not write are removed (an earlier
    write's). When the block fails, the hidden folder goes, with the folders this call made;
    ``folder``'s own files stay as they were.

    Args:
        folder: Where the files go.
        prefix: The hidden folder's name prefix (``.export-``).
        last: The file renamed last, whose presence says the folder is complete.
        stale: Names of an earlier write's files to remove when this one does not write them.
    """
    folder = Path(folder)
    made = _missing_folders(folder)
    folder.mkdir(parents=True, exist_ok=True)
    # Inside the folder, not beside it: the same file system (renames are atomic) and no need
    # to write in its parent.
    staging = Path(tempfile.mkdtemp(prefix=prefix, dir=folder))
    try:
        yield staging
        written = {file.name for file in staging.iterdir()}
        if last is not None:
            (folder / last).unlink(missing_ok=True)
        for name in sorted(written - {last}):
            os.replace(staging / name, folder / name)
        for name in stale:
            if name not in written and (folder / name).is_file():
                (folder / name).unlink()
        if last in written:
            os.replace(staging / last, folder / last)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        for parent in made:  # deepest first; a folder someone else wrote in meanwhile stays
            with contextlib.suppress(OSError):
                parent.rmdir()
        raise
    shutil.rmtree(staging, ignore_errors=True)
