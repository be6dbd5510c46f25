"""An interrupted world generation leaves nothing half-made: its worker processes die with it
(kill -9 included), SIGTERM cleans up as Ctrl-C does, a killed run's leftovers go on the next
run, and a full disk keeps the finished recordings and names what failed."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import ttczoo.data.recordings as recordings
from ttczoo.data.recordings import RecordingWriteError, find_recordings, is_complete_recording
from ttczoo.world import SyntheticWorld

REPO = Path(__file__).resolve().parents[2]
#: Six mono recordings of 4 s at 16 px: a SlowWorld renders each in about 2 s.
WORLD = {"seed": 5, "num_recordings": 6, "duration_s": 4.0, "image_size": 16, "stereo": False}
SCRIPT = f"""
import sys
from tests.world.helpers import SlowWorld
if __name__ == "__main__":
    SlowWorld(**{WORLD!r}).generate(sys.argv[1], progress=False, workers=2)
"""

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of a process, None when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return fields[0], int(fields[1])


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (stat := _stat(int(entry.name))) and stat[1] == pid:
            found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    stat = _stat(pid)
    return stat is not None and stat[0] != "Z"  # a zombie is dead, only not yet reaped


def _partials(root: Path) -> list[str]:
    return sorted(p.name for p in root.iterdir() if ".partial-" in p.name)


def _finished(root: Path) -> int:
    return sum(is_complete_recording(p) for p in root.iterdir())


def _generating(root: Path) -> tuple[subprocess.Popen, list[int]]:
    """A generation with two workers in a subprocess, once both write; (it, its children)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT, str(root)], cwd=REPO, env=env)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and proc.poll() is None:
        children = _children(proc.pid)
        # two workers and the resource tracker; a worker's folder shows it is writing
        if len(children) >= 3 and root.is_dir() and len(_partials(root)) >= 2:
            return proc, children
        time.sleep(0.05)
    proc.kill()
    pytest.fail(f"the generation never had two workers writing (exit {proc.poll()})")


def _wait_dead(pids: list[int], timeout_s: float = 15.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    survivors = [p for p in pids if _alive(p)]
    for pid in survivors:  # never leave them running, whatever the assertion says
        os.kill(pid, signal.SIGKILL)
    return survivors


def test_a_killed_generations_workers_die_with_it_and_the_next_run_cleans_up(tmp_path):
    root = tmp_path / "world"
    proc, children = _generating(root)
    proc.kill()  # kill -9 of the parent only: nothing of it runs
    proc.wait()
    assert _wait_dead(children) == [], "worker processes outlived their parent"
    assert _partials(root), "the killed workers' unfinished recordings are still there"
    assert not (root / "dataset.json").exists()

    SyntheticWorld(**WORLD).generate(root, progress=False, workers=1)  # same world, same key
    assert _partials(root) == []
    assert [p.name for p in find_recordings(root)] == [f"rec_{i:04d}" for i in range(6)]


def test_sigterm_ends_the_workers_and_removes_their_unfinished_recordings(tmp_path):
    root = tmp_path / "world"
    proc, children = _generating(root)
    finished = _finished(root)
    proc.terminate()
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    assert _wait_dead(children) == []
    assert _partials(root) == [] and not (root / "dataset.json").exists()
    assert all(is_complete_recording(p) for p in root.iterdir() if p.is_dir())
    # The workers were ended, not left to finish what they were writing (two recordings; one
    # may have been finishing as the signal came).
    assert _finished(root) <= finished + 1


def test_a_full_disk_keeps_the_finished_recordings_and_names_what_failed(tmp_path, monkeypatch):
    world = SyntheticWorld(seed=0, num_recordings=2, image_size=16, duration_s=2.0, stereo=False)
    real, written = recordings._write_labels, []

    def full_disk(path, *args):
        written.append(path)
        if len(written) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(path, *args)

    monkeypatch.setattr(recordings, "_write_labels", full_disk)
    message = r"recording .*rec_0001: writing labels\.csv failed: No space left on device"
    with pytest.raises(RecordingWriteError, match=message) as info:
        world.generate(tmp_path, progress=False, workers=1)
    assert info.value.errno == errno.ENOSPC
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec_0000"]
    assert is_complete_recording(tmp_path / "rec_0000")
