"""Worlds shared by the world tests."""

from __future__ import annotations

from ttczoo.world import SyntheticWorld

#: Six recordings of 4 s at 16 px (about a second to render, serially): the world as data.
TINY_WORLD = SyntheticWorld(seed=5, num_recordings=6, duration_s=4.0, image_size=16)
