"""Environments of the synthetic world (corridor, open hall, outdoor walkway) and wall openings."""

from __future__ import annotations

import dataclasses
import hashlib
import math

import numpy as np
import pytest

from ttczoo.world.render import HallwayRenderer, texture_resolution
from ttczoo.world.scene import (
    ENVIRONMENTS,
    FLOOR_STYLES,
    PERIOD_M,
    WALL_STYLES,
    Camera,
    Hallway,
)
from ttczoo.world.textures import PLANES, build_textures

SIZE = 48
RES = texture_resolution(SIZE)

HALLS = {
    "corridor": Hallway(texture_seed=2),
    "open_hall": Hallway(
        width_m=8.0,
        ceiling_m=5.0,
        floor_style="stone",
        wall_style="glass",
        environment="open_hall",
        light_rows=3,
        texture_seed=3,
    ),
    "walkway": Hallway(
        width_m=6.0,
        ceiling_m=8.0,
        floor_style="paving",
        wall_style="facade",
        environment="walkway",
        texture_seed=4,
    ),
    "walkway_brick": Hallway(
        width_m=4.0,
        ceiling_m=7.0,
        floor_style="paving",
        wall_style="brick",
        environment="walkway",
        texture_seed=5,
        openings=((1, 3.0, 3.0, 7.0), (-1, 6.0, 1.0, 2.2)),
    ),
}


@pytest.mark.parametrize(
    ("field", "value"),
    [("environment", "cave"), ("floor_style", "carpet"), ("wall_style", "wallpaper")],
)
def test_hallway_rejects_unknown_styles_naming_the_field_and_the_choices(field, value):
    allowed = {"environment": ENVIRONMENTS, "floor_style": FLOOR_STYLES, "wall_style": WALL_STYLES}
    with pytest.raises(ValueError, match=field) as err:
        Hallway(**{field: value})
    assert all(name in str(err.value) for name in allowed[field])


@pytest.mark.parametrize(
    ("opening", "what"),
    [
        ((0, 2.0, 1.0, 2.0), "side"),
        ((1, -1.0, 1.0, 2.0), "z_m"),
        ((1, PERIOD_M, 1.0, 2.0), "z_m"),
        ((1, 2.0, 0.0, 2.0), "width_m"),
        ((1, 2.0, 1.0, 3.5), "height_m"),  # above the 2.8 m ceiling
        ((1, 2.0, 1.0), "side, z_m"),
    ],
)
def test_hallway_rejects_bad_openings(opening, what):
    with pytest.raises(ValueError, match=what):
        Hallway(openings=(opening,))


def test_openings_are_normalised_and_their_centres_are_on_the_walls():
    hall = Hallway(width_m=4.0, openings=[[1, np.float64(5.0), 1.0, 2.1], (-1, 30.0, 3.0, 2.8)])
    assert hall.openings == ((1, 5.0, 1.0, 2.1), (-1, 30.0, 3.0, 2.8))
    hash(hall)  # textures are cached by hallway
    assert hall.opening_centres() == [(2.0, 5.5), (-2.0, 31.5)]
    assert Hallway().opening_centres() == []


def test_defaults_are_the_old_corridor():
    hall = Hallway(texture_seed=9)
    assert hall.environment == "corridor" and hall.openings is None
    assert hall == Hallway(texture_seed=9, environment="corridor", openings=None)


# sha1 (16 digits) of the four planes at 22 texels/m, as world version 2 made them: the default
# corridor must stay byte-identical (the golden recordings hash the same way).
_V2_TEXTURES = {
    Hallway(): "5d73949aefe7a16d",
    Hallway(
        width_m=4.2,
        ceiling_m=3.1,
        floor_style="planks",
        wall_style="two_tone",
        light_rows=2,
        texture_seed=7,
    ): "aa0112bfc62f4be4",
    Hallway(width_m=2.6, floor_style="vinyl", wall_style="panels", texture_seed=123): (
        "a503f22f79e1104a"
    ),
    Hallway(floor_style="tiles", wall_style="stripe", texture_seed=99, exposure=1.2): (
        "39b3ea737133b900"
    ),
}


@pytest.mark.parametrize(
    "hall", list(_V2_TEXTURES), ids=lambda h: f"{h.floor_style}-{h.wall_style}"
)
def test_corridor_textures_without_openings_are_those_of_world_version_2(hall):
    tex = build_textures(hall, 22.0)
    digest = hashlib.sha1(b"".join(tex.planes[k].tobytes() for k in PLANES)).hexdigest()[:16]
    assert digest == _V2_TEXTURES[hall]


@pytest.mark.parametrize("name", list(HALLS))
def test_every_environment_renders_a_plausible_background(name):
    hall = HALLS[name]
    renderer = HallwayRenderer(hall, Camera(image_size=SIZE, pitch_deg=-2.0))
    img = renderer.background(3.7)
    assert img.shape == (SIZE, SIZE, 3) and img.dtype == np.uint8
    assert 5 < img.std() and 40 < img.mean() < 230
    assert np.isfinite(renderer.far_colour).all()
    # The background still moves with the platform.
    assert np.abs(img.astype(int) - renderer.background(4.2)).mean() > 0.5


def test_walkway_has_a_blue_sky_without_lamps_and_daylight_without_pools():
    hall = HALLS["walkway"]
    img = HallwayRenderer(hall, Camera(image_size=SIZE)).background(1.0).astype(int)
    top = img[:4, SIZE // 3 : 2 * SIZE // 3].reshape(-1, 3)
    # Sky-blue (clouds: white) rather than a lit ceiling.
    assert (top[:, 2] >= top[:, 0]).all() and top[:, 2].mean() > top[:, 0].mean() + 15
    sky = build_textures(hall, RES).planes["ceiling"].reshape(-1, 3)
    assert not (sky.min(1) >= 250).any()  # no emissive white lamps
    corridor = build_textures(HALLS["corridor"], RES).planes["ceiling"].reshape(-1, 3)
    assert (corridor.min(1) >= 250).any()  # (the corridor's lamps, for contrast)
    # Daylight: nearly uniform along the street (the corridor has pools under the lamps).
    z = np.linspace(0, PERIOD_M, 257)
    floor = np.stack([np.zeros_like(z), np.zeros_like(z), z], 1)
    day = hall.illumination(floor, (0, 1, 0))
    lamps = HALLS["corridor"].illumination(floor, (0, 1, 0))
    assert day.max() / day.min() < 1.1 < lamps.max() / lamps.min()
    # The distance fades to a bright haze, brighter and bluer than the walls.
    far = HallwayRenderer(hall, Camera(image_size=SIZE)).far_colour
    assert far.min() > 170 and far[2] > far[0]


def test_an_opening_darkens_exactly_its_wall_texels():
    z0, width = 10.3, 2.0  # a junction: no frame, the mouth's edges are the opening's edges
    plain = Hallway(wall_style="panels", texture_seed=11, openings=())
    hall = dataclasses.replace(plain, openings=((1, z0, width, 2.8),))
    ref, tex = build_textures(plain, RES), build_textures(hall, RES)
    assert np.array_equal(tex.planes["left_wall"], ref.planes["left_wall"])
    right, right_ref = tex.planes["right_wall"], ref.planes["right_wall"]
    ys = (np.arange(right.shape[0]) + 0.5) / tex.res_m
    zs = (np.arange(right.shape[1]) + 0.5) / tex.res_z
    inside = (zs >= z0) & (zs < z0 + width)
    # Texel-accurate: below the notice boards (1.1 m up), exactly the texels whose centres are
    # in the opening change, and they get darker.
    low = ys < 1.05
    changed = (right[low] != right_ref[low]).any(-1)
    assert np.array_equal(changed, np.broadcast_to(inside, changed.shape))
    mid = (ys > 0.3) & low
    lum, lum_ref = (p[mid][:, inside].astype(int).sum(-1) for p in (right, right_ref))
    assert (lum < lum_ref).all()
    # The opening reaches the ceiling; away from it (notice boards skipped near it aside), the
    # wall is as without it.
    assert (right[:, inside] != right_ref[:, inside]).any(-1).all()
    far = (zs < z0 - 1.6) | (zs >= z0 + width + 1.6)
    assert np.array_equal(right[:, far], right_ref[:, far])


def test_a_doorway_covers_exactly_its_texels_with_a_frame_around_and_wraps_the_period():
    # A low hatch (0.8 m), so that the rows above its frame are plain wall in both (notice
    # boards hang above 1.1 m); it starts 0.4 m before the period's end and wraps.
    z0, width, height, frame = PERIOD_M - 0.4, 1.0, 0.8, 0.06
    plain = Hallway(texture_seed=12, openings=())
    hall = dataclasses.replace(plain, openings=((-1, z0, width, height),))
    ref, tex = build_textures(plain, RES), build_textures(hall, RES)
    left, left_ref = (t.planes["left_wall"].astype(int).sum(-1) for t in (tex, ref))
    ys = (np.arange(left.shape[0]) + 0.5) / tex.res_m
    zs = (np.arange(left.shape[1]) + 0.5) / tex.res_z
    dz = (zs - z0) % PERIOD_M
    low = ys < 1.05
    changed = (tex.planes["left_wall"][low] != ref.planes["left_wall"][low]).any(-1)
    in_frame = ((dz < width + frame) | (dz >= PERIOD_M - frame))[None] & (ys[low] < height + frame)[
        :, None
    ]
    assert np.array_equal(changed, in_frame)
    mouth = (dz < width)[None] & ((ys > 0.2) & (ys < height))[:, None]
    assert (left[mouth] < left_ref[mouth]).all()  # dark inside
    assert np.array_equal(tex.planes["right_wall"], ref.planes["right_wall"])
    assert math.isclose(hall.opening_centres()[0][1], z0 + width / 2)


def _knee_edges(hall: Hallway) -> int:
    # Strongest step along the wall at knee height: door edges; the light varies smoothly.
    wall = build_textures(hall, RES).planes["right_wall"].astype(int).sum(-1)
    ys = (np.arange(wall.shape[0]) + 0.5) / RES
    return int(np.abs(np.diff(wall[(ys > 0.4) & (ys < 0.9)], axis=1)).max())


def test_walls_with_given_openings_have_no_random_doors():
    # Doors reach the floor; notice boards hang above 1.1 m. With openings=() the band at knee
    # height is plain wall, with openings=None (the default) it has doors.
    for seed in range(3):
        assert _knee_edges(Hallway(texture_seed=seed, openings=())) < 30
        assert _knee_edges(Hallway(texture_seed=seed)) > 60
