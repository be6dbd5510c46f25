import numpy as np
import pytest

from ttczoo.world.lens import MAX_MARGIN, FrameWarp, canvas_margin
from ttczoo.world.motion import rotation_from_angles


def _canvas(size: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (size, size, 3), dtype=np.uint8)
    return img


def test_identity_warp_crops_the_canvas_centre():
    warp = FrameWarp(32, 4, 16.0, 0.0)
    canvas = _canvas(40)
    out = warp.warp(canvas, np.eye(3))
    np.testing.assert_array_equal(out, canvas[4:36, 4:36])


@pytest.mark.parametrize("k1", [0.0, -0.1])
def test_points_follow_the_pixels(k1):
    """A bright dot drawn on the canvas lands where ``points`` says, for a swayed camera."""
    size, margin, focal = 64, 12, 31.0
    warp = FrameWarp(size, margin, focal, k1)
    rot = rotation_from_angles(np.array(3.0), np.array(-2.0), np.array(4.0))
    for x, y in [(30.0, 34.0), (50.0, 20.0), (20.0, 60.0)]:
        canvas = np.zeros((warp.canvas_size,) * 2 + (3,), np.uint8)
        canvas[int(y) - 1 : int(y) + 2, int(x) - 1 : int(x) + 2] = 255
        out = warp.warp(canvas, rot)[..., 0].astype(float)
        if out.sum() == 0:
            continue
        ys, xs = np.nonzero(out)
        centroid = (
            np.array([(xs + 0.5) @ out[ys, xs], (ys + 0.5) @ out[ys, xs]]) / out[ys, xs].sum()
        )
        expected = warp.points(np.array([int(x) + 0.5, int(y) + 0.5]), rot)
        np.testing.assert_allclose(centroid, expected, atol=0.6)


def test_margin_covers_every_recorded_pixel_or_hits_the_cap():
    focal = 31.0
    rots = rotation_from_angles(np.array([0.0, 5.0, -5.0]), np.array([0.0, 1.0, -1.0]), np.zeros(3))
    m = canvas_margin(64, focal, -0.05, rots)
    warp = FrameWarp(64, m, focal, -0.05)
    for r in rots:
        mx, my = warp.maps(r)
        assert mx.min() >= -0.5 and my.min() >= -0.5
        assert mx.max() <= warp.canvas_size - 0.5 and my.max() <= warp.canvas_size - 0.5
    huge = rotation_from_angles(np.array([40.0]), np.array([0.0]), np.array([0.0]))
    assert canvas_margin(64, focal, 0.0, huge) == int(np.ceil(MAX_MARGIN * 64))
    assert canvas_margin(64, focal, 0.0, np.eye(3)[None]) <= 1
