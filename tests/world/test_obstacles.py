"""Obstacles: boxes on the floor, projected per frame, drawn in depth order with the people."""

from __future__ import annotations

import numpy as np
import pytest

from ttczoo.world.obstacles import (
    FACES,
    Obstacle,
    draw_obstacle,
    obstacle_mask,
    obstacle_track,
)
from ttczoo.world.people import Pedestrian, body_track, draw_body, silhouette_stats, track_colours
from ttczoo.world.render import HallwayRenderer
from ttczoo.world.scene import Camera, Hallway

SIZE = 48
HALL = Hallway(width_m=3.0, texture_seed=1)
CAM = Camera(image_size=SIZE, height_m=0.8)
PILLAR = Obstacle(x_m=0.0, z_m=3.0, width_m=0.5, depth_m=0.5, height_m=2.8, colour=(0.9, 0.2, 0.2))
FAR = np.array([100.0, 100.0, 100.0])


def _track(obstacle: Obstacle, ego: np.ndarray, camera: Camera = CAM):
    return obstacle_track(obstacle, camera, ego, HALL, far_colour=FAR)


def test_obstacle_rejects_bad_values():
    with pytest.raises(ValueError, match="kind"):
        Obstacle(0.0, 1.0, 0.5, 0.5, 1.0, kind="wardrobe")
    with pytest.raises(ValueError, match="positive"):
        Obstacle(0.0, 1.0, 0.0, 0.5, 1.0)
    with pytest.raises(ValueError, match="colour"):
        Obstacle(0.0, 1.0, 0.5, 0.5, 1.0, colour=(1.2, 0.0, 0.0))


def test_a_pillar_straight_ahead_covers_the_image_centre():
    ego = np.array([0.0, 1.0, 2.0])
    track = _track(PILLAR, ego)
    assert track.valid.all()
    assert np.allclose(track.depth_m, 2.75 - ego)  # its front face, nearest point
    assert np.allclose(track.distance_m, 2.75 - ego)
    renderer = HallwayRenderer(HALL, CAM)
    for k in range(len(ego)):
        img = renderer.background(float(ego[k]))
        draw_obstacle(img, track, k)
        centre = img[SIZE // 2, SIZE // 2].astype(int)
        assert centre[0] > centre[1] + 40 and centre[0] > centre[2] + 40  # its red front face
        mask = obstacle_mask(track, k, SIZE)
        assert mask[SIZE // 2, SIZE // 2] and mask[:, SIZE // 2].sum() > SIZE // 3
    # Nearer, bigger.
    areas = [obstacle_mask(track, k, SIZE).sum() for k in range(len(ego))]
    assert areas[0] < areas[1] < areas[2]


def test_depth_ordering_lets_a_pillar_hide_the_person_behind_it():
    person = Pedestrian("standing", False, (0.0, 1.0), (0.4, 0.4), (5.0, 5.0), facing_rad=np.pi)
    t, ego = np.array([0.0]), np.array([0.0])
    body = body_track(person, t, CAM, ego, HALL)
    pillar = _track(PILLAR, ego)
    assert body.valid[0] and pillar.depth_m[0] < body.depth_m[0]  # the pillar is drawn last
    renderer = HallwayRenderer(HALL, CAM)
    colours = track_colours(person, body, HALL, renderer.far_colour, renderer.vignette_map)
    back = renderer.background(0.0)
    with_person = back.copy()
    draw_body(with_person, body, 0, colours)
    _, vis = silhouette_stats([body], 0, SIZE)
    assert vis[0] > 0.9  # the person is in view, and then ...
    only, both = back.copy(), with_person.copy()
    for img in (only, both):  # far to near: person, then pillar
        draw_obstacle(img, pillar, 0)
    mask = obstacle_mask(pillar, 0, SIZE)
    inner = mask.copy()
    inner[1:-1, 1:-1] = mask[:-2, 1:-1] & mask[2:, 1:-1] & mask[1:-1, :-2] & mask[1:-1, 2:]
    person_px = (with_person != back).any(-1)
    assert (person_px & inner).sum() > 10  # ... part of them is behind the pillar,
    assert np.array_equal(both[inner], only[inner])  # which hides it there
    assert (both[person_px & ~mask] != only[person_px & ~mask]).any()  # the rest still shows


def test_an_obstacle_behind_the_camera_is_not_drawn():
    behind = Obstacle(x_m=0.0, z_m=1.0, width_m=0.5, depth_m=0.5, height_m=2.8)
    ego = np.array([2.0, 5.0])  # camera 0.75 m and 3.75 m past its back face
    track = _track(behind, ego)
    assert not track.valid.any() and np.isnan(track.bbox).all()
    img = HallwayRenderer(HALL, CAM).background(2.0)
    before = img.copy()
    draw_obstacle(img, track, 0)
    assert np.array_equal(img, before)
    assert obstacle_mask(track, 0, SIZE) is None and obstacle_mask(track, 1, SIZE) is None


def test_passing_an_obstacle_clips_it_at_the_near_plane_instead_of_dropping_it():
    cabinet = Obstacle(x_m=0.9, z_m=2.0, width_m=0.4, depth_m=1.2, height_m=1.5, kind="cabinet")
    ego = np.array([0.0, 1.8, 2.5])  # ahead, beside (half of it behind the camera), past
    track = _track(cabinet, ego)
    assert track.valid[:2].all() and track.depth_m[1] < 0 < track.depth_m[0]
    assert track.counts[1, FACES.index("front")] == 0  # the front face is behind the camera
    assert track.counts[1, FACES.index("left")] >= 3  # the side facing the camera is drawn
    mask = obstacle_mask(track, 1, SIZE)
    assert mask is not None and mask[:, SIZE // 2 :].sum() > 0.9 * mask.sum()  # right side
    assert mask[:, -1].any()  # ... reaching the image's edge
    # Faces get different brightness: the front and the side seen at frame 0.
    front, side = track.colours[0, FACES.index("front")], track.colours[0, FACES.index("left")]
    assert np.abs(front - side).max() > 5


def test_the_mask_matches_the_drawn_pixels_and_the_image_size_rules():
    ego = np.array([0.5])
    bench = Obstacle(x_m=-0.5, z_m=2.5, width_m=0.5, depth_m=1.5, height_m=0.45, kind="bench")
    track = _track(bench, ego)
    assert track.counts[0, FACES.index("top")] >= 3  # seen from above
    for shape in ((SIZE, SIZE), (SIZE + 16, SIZE + 16)):  # an image larger than the camera's
        blank = np.zeros((*shape, 3), np.uint8)
        img = blank.copy()
        draw_obstacle(img, track, 0)
        mask = obstacle_mask(track, 0, shape)
        assert mask.shape == shape
        drawn = (img > 0).any(-1)
        assert not (mask & ~drawn).any()  # every masked pixel is drawn
        grown = mask.copy()  # and drawn pixels outside it are anti-aliased edges
        grown[1:] |= mask[:-1]
        grown[:-1] |= mask[1:]
        grown[:, 1:] |= grown[:, :-1].copy()
        grown[:, :-1] |= grown[:, 1:].copy()
        assert not (drawn & ~grown).any()
        strong = (img.astype(int).sum(-1) > 3 * 0.5 * track.colours[0].min()) & drawn
        assert (strong == mask).mean() > 0.97


def test_the_contact_shadow_darkens_the_floor_around_the_foot():
    ego = np.array([0.0])
    planter = Obstacle(x_m=0.0, z_m=2.0, width_m=0.6, depth_m=0.6, height_m=0.6, kind="planter")
    track = _track(planter, ego)
    img = np.full((SIZE, SIZE, 3), 200, np.uint8)
    draw_obstacle(img, track, 0)
    mask = obstacle_mask(track, 0, SIZE)
    below = np.flatnonzero(mask.any(1)).max() + 1  # just below the box: its shadow
    assert img[below, SIZE // 2].max() < 190


def _person(x: float, z: float) -> Pedestrian:
    return Pedestrian(
        kind="standing", near=False, knots_s=(0.0, 1.0), knots_x_m=(x, x), knots_z_m=(z, z)
    )


@pytest.mark.parametrize(
    ("box", "person", "box_first"),
    [
        # a cabinet along the right wall, someone standing beside it, nearer the middle: the
        # cabinet's nearest corner is nearer than them, but they stand in front of its side
        (Obstacle(1.25, 4.0, 0.5, 2.0, 1.5), (0.74, 4.0), True),
        # a pillar straight ahead with someone behind it: the pillar hides them
        (Obstacle(0.0, 3.0, 0.5, 0.5, 2.8), (0.0, 5.0), False),
    ],
)
def test_the_line_of_sight_orders_obstacles_among_people(box, person, box_first):
    from ttczoo.world.obstacles import drawing_depths

    ego = np.zeros(2)
    people = [_person(*person)]
    tracks = [body_track(p, np.arange(2) / 10, CAM, ego) for p in people]
    blocks = [_track(box, ego)]
    rel = np.array([[[person[0] - CAM.x_m, 0.875 - CAM.height_m, person[1]]]] * 2)
    centre = np.broadcast_to(CAM.offset, (2, 3))
    depth = drawing_depths(
        blocks, (box,), [t.bbox for t in tracks], [t.depth_m for t in tracks], rel, centre
    )
    # drawn far to near: the one with the larger depth first
    assert (depth[0] > tracks[0].depth_m).all() == box_first
