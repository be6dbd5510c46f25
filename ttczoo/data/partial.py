"""Nothing half-made: one writer per folder, SIGTERM that cleans up, workers that die with us.

Whatever writes a folder of recordings (world generation, video ingestion, annotation) writes
every file under a temporary name and renames it when complete; what these helpers add:

- :func:`exclusive` holds a folder's lock (the kernel's ``flock`` on the folder itself, which
  goes with its process however that ends, ``kill -9`` included, and leaves no lock file), so
  whoever holds it knows that every temporary file in the folder is a dead run's and may remove
  it;
- :func:`sigterm_as_exit` turns SIGTERM into ``SystemExit(143)``, so that the cleanup of an
  interrupted write runs as it does for Ctrl-C;
- :func:`die_with_parent`, a process pool's initializer, ends a worker when its parent ends
  (Linux: ``PR_SET_PDEATHSIG``; elsewhere a watchdog thread), and :func:`kill_workers` ends a
  pool's workers at once when the parent stops early.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

try:
    import fcntl
except ImportError:  # Windows: no flock; one writer at a time is then the user's to ensure
    fcntl = None

__all__ = ["die_with_parent", "exclusive", "kill_workers", "sigterm_as_exit"]

_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_WATCHDOG_S = 0.5
_held = threading.local()  # the folders this thread holds: a nested exclusive() is a no-op
log = logging.getLogger(__name__)


@contextlib.contextmanager
def exclusive(folder: Path | str) -> Iterator[None]:
    """Hold ``folder``'s lock while writing in it; another process waits for it.

    Re-entrant within a thread. Creates ``folder``.
    """
    folder = Path(folder).resolve()
    held = _held.__dict__.setdefault("folders", set())
    if folder in held or fcntl is None:
        yield
        return
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            log.warning("waiting for another ttczoo process writing %s", folder)
            fcntl.flock(fd, fcntl.LOCK_EX)
        held.add(folder)
        try:
            yield
        finally:
            held.discard(folder)
    finally:
        os.close(fd)  # releases the lock


@contextlib.contextmanager
def sigterm_as_exit() -> Iterator[None]:
    """While inside, SIGTERM raises ``SystemExit(143)`` (so ``finally`` and ``except`` clean up).

    Only in the main thread, and only when SIGTERM has its default action (a handler someone
    else installed, e.g. Lightning's on SLURM, is left alone).
    """
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    ):
        yield
        return

    def stop(signum, frame):
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def die_with_parent(parent_pid: int) -> None:
    """Pool initializer: end this worker process when ``parent_pid`` ends, however it ends."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            _start_watchdog(parent_pid)
    else:
        _start_watchdog(parent_pid)
    if os.getppid() != parent_pid:  # the parent died before the line above
        os._exit(1)


def _start_watchdog(parent_pid: int) -> None:
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(_WATCHDOG_S)
        os._exit(1)

    threading.Thread(target=watch, name="ttczoo-parent-watchdog", daemon=True).start()


def kill_workers(pool: ProcessPoolExecutor) -> None:
    """End ``pool``'s workers now (the parent stops early: an error, Ctrl-C, SIGTERM)."""
    if hasattr(pool, "kill_workers"):  # Python 3.14
        pool.kill_workers()
        pool.shutdown(wait=True, cancel_futures=True)
        return
    # Before 3.14 concurrent.futures has no public way: its processes, by their private name.
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for process in processes:
        with contextlib.suppress(OSError, ValueError):
            process.kill()
    for process in processes:
        with contextlib.suppress(OSError, ValueError, AssertionError):
            process.join(timeout=5)
    pool.shutdown(wait=True, cancel_futures=True)
