"""Shared fixtures: no network, a private cache, tiny recordings written by the test."""

from __future__ import annotations

import os
from pathlib import Path

# Imported here, outside any test: lightning gives its loggers a StreamHandler bound to the
# sys.stderr of the moment it is first imported; inside a test that is capsys's, closed after it,
# and every later log line would be a "Logging error" traceback (a test file run alone).
import lightning  # noqa: F401
import numpy as np
import pytest

os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("WANDB_SILENT", "true")

#: The smallest net the training CLI takes: ResNet-8 (RGB) at 16 px over 3 frames, a tiny head.
TINY_MODEL_ARGS = [
    "--model.backbone",
    "resnet8",
    "--model.backbone_args",
    "{in_channels: 3, image_size: 16}",
    "--model.head_args",
    "{hidden_features: 8}",
    "--model.num_frames",
    "3",
]
#: Training on the CPU without a progress bar or a model summary (the loggers are the test's).
QUIET_TRAINER_ARGS = [
    "--trainer.accelerator",
    "cpu",
    "--trainer.enable_progress_bar",
    "false",
    "--trainer.enable_model_summary",
    "false",
]


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    """Every test gets its own TTCZOO_HOME, so nothing touches the user's cache."""
    monkeypatch.setenv("TTCZOO_HOME", str(tmp_path_factory.mktemp("ttczoo_home")))


def write_tiny_recording(
    path: Path,
    labels: np.ndarray,
    *,
    size: int = 16,
    stereo: bool = True,
    fps: float = 10.0,
    seed: int = 0,
) -> Path:
    """A recording whose frame i carries i in its top-left pixel (left) and 255-i (right)."""
    from ttczoo.data.recordings import RecordingWriter

    rng = np.random.default_rng(seed)
    cameras = ("left", "right") if stereo else ("left",)
    with RecordingWriter(
        path,
        num_frames=len(labels),
        height=size,
        width=size,
        cameras=cameras,
        fps=fps,
        source="test",
    ) as writer:
        for i in range(len(labels)):
            frame = rng.integers(0, 255, (size, size, 3), dtype=np.uint8)
            frame[0, 0] = i % 256
            writer.write_frame("left", i, frame)
            if stereo:
                right = frame.copy()
                right[0, 0] = 255 - i % 256
                writer.write_frame("right", i, right)
        writer.set_labels(labels, np.where(labels == 1, 0.8, 3.0))
    return path


def periodic_labels(num_frames: int, period: int = 40, positive: int = 5, offset: int = 0):
    """Labels with a burst of `positive` ones every `period` frames."""
    labels = np.zeros(num_frames, dtype=np.uint8)
    for start in range(offset + period - positive, num_frames, period):
        labels[start : start + positive] = 1
    return labels


@pytest.fixture
def tiny_recordings(tmp_path) -> Path:
    """Six tiny stereo recordings of 80 frames with periodic near collisions."""
    return write_tiny_recordings(tmp_path / "recordings")


def write_tiny_recordings(root: Path) -> Path:
    """The ``tiny_recordings`` fixture's recordings, written into ``root`` (for wider scopes)."""
    for r in range(6):
        write_tiny_recording(root / f"rec_{r:02d}", periodic_labels(80, offset=r), seed=r)
    return root


@pytest.fixture(scope="session")
def _tiny_world_home(tmp_path_factory):
    from tests.world.helpers import TINY_WORLD

    home = tmp_path_factory.mktemp("world_home")
    root = home / "worlds" / f"synth-{TINY_WORLD.cache_key()}"
    TINY_WORLD.generate(root, progress=False, workers=1)
    return home


@pytest.fixture
def world_home(_tiny_world_home, monkeypatch):
    """A TTCZOO_HOME holding ``tests.world.helpers.TINY_WORLD``'s recordings, generated once a
    session (tests must not write to it)."""
    monkeypatch.setenv("TTCZOO_HOME", str(_tiny_world_home))
    return _tiny_world_home
