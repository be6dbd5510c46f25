"""Worlds shared by the world tests."""

from __future__ import annotations

import time

from ttczoo.world import SyntheticWorld

#: Six recordings of 4 s at 16 px (about a second to render, serially): the world as data.
#: A busy, careless crowd, so that every recording of a few seconds has near collisions.
TINY_WORLD = SyntheticWorld(
    seed=5,
    num_recordings=6,
    duration_s=4.0,
    image_size=16,
    encounter_rate_hz=2.0,
    lateral_offset_m=(0.0, 1.0),
    react_p=0.2,
)


class SlowWorld(SyntheticWorld):
    """A world whose every frame takes 50 ms to render (same recordings, same cache key): a
    generation lasts long enough to be interrupted while its workers write."""

    def render(self, sim, camera: str = "left"):
        for frame in super().render(sim, camera):
            time.sleep(0.05)
            yield frame
