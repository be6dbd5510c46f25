"""One tiny synthetic world, generated once per session, for the tests that use it as data."""

from __future__ import annotations

import pytest

from tests.world.helpers import TINY_WORLD


@pytest.fixture(scope="session")
def _tiny_world_home(tmp_path_factory):
    home = tmp_path_factory.mktemp("world_home")
    root = home / "worlds" / f"synth-{TINY_WORLD.cache_key()}"
    TINY_WORLD.generate(root, progress=False, workers=1)
    return home


@pytest.fixture
def world_home(_tiny_world_home, monkeypatch):
    """A TTCZOO_HOME holding TINY_WORLD's recordings (tests must not write to it)."""
    monkeypatch.setenv("TTCZOO_HOME", str(_tiny_world_home))
    return _tiny_world_home
