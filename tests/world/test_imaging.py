"""The camera imaging model: identity by default, deterministic, each stage doing what it says."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from ttczoo.world.imaging import Imager, ImagingStyle, blur_kernel, sample_imaging

S = 48


def _scene(size: int = S, seed: int = 0) -> np.ndarray:
    """A smooth random RGB frame (like a rendered one: edges and gradients, no pixel noise)."""
    img = np.random.default_rng(seed).integers(0, 256, (size, size, 3), dtype=np.uint8)
    return cv2.GaussianBlur(img, (7, 7), 2.0)


def _constant(level: int, size: int = S) -> np.ndarray:
    return np.full((size, size, 3), level, np.uint8)


def _run(style: ImagingStyle, frames, seed=0, blur=(0.0, 0.0)) -> list[np.ndarray]:
    imager = Imager(style, frames[0].shape[0], seed)
    return [imager.process(f, blur) for f in frames]


def test_default_style_is_identity():
    frames = [_scene(seed=i) for i in range(3)]
    for src, out in zip(frames, _run(ImagingStyle(), frames, blur=(7.0, -3.0))):
        assert out.dtype == np.uint8 and out.shape == src.shape
        np.testing.assert_array_equal(out, src)
        assert out is not src  # a fresh array whatever the style


FULL = ImagingStyle(
    motion_blur=0.7,
    auto_exposure=0.2,
    target_grey=120.0,
    gamma=1.2,
    colour_cast=(1.05, 0.95, 1.08),
    read_noise=3.0,
    shot_noise=0.5,
    jpeg_quality=60,
)


def test_deterministic_for_a_seed_and_input_untouched():
    frames = [_scene(seed=i) for i in range(4)]
    copies = [f.copy() for f in frames]
    a = _run(FULL, frames, seed=[3, 1], blur=(5.0, 2.0))
    b = _run(FULL, frames, seed=[3, 1], blur=(5.0, 2.0))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    for f, c in zip(frames, copies):
        np.testing.assert_array_equal(f, c)


def test_seeds_differ_when_noisy():
    frames = [_scene()] * 2
    style = ImagingStyle(read_noise=2.0, shot_noise=0.3)
    a, b = _run(style, frames, seed=1), _run(style, frames, seed=2)
    assert not np.array_equal(a[0], b[0])
    assert not np.array_equal(a[0], a[1])  # fresh noise every frame, too


def test_noise_level():
    flat = [_constant(100)] * 8
    read = np.stack(_run(ImagingStyle(read_noise=3.0), flat)).astype(float)
    assert read.mean() == pytest.approx(100.0, abs=0.2)
    assert read.std() == pytest.approx(3.0, rel=0.1)
    # Shot noise grows with the level: std = shot_noise * sqrt(level).
    dark = np.stack(_run(ImagingStyle(shot_noise=0.5), [_constant(16)] * 8)).astype(float)
    bright = np.stack(_run(ImagingStyle(shot_noise=0.5), [_constant(196)] * 8)).astype(float)
    assert dark.std() == pytest.approx(0.5 * 4.0, rel=0.15)
    assert bright.std() == pytest.approx(0.5 * 14.0, rel=0.15)


def test_blur_kernel():
    assert blur_kernel(0.3, 0.2) is None
    for dx, dy in [(0.6, 0.0), (5.0, 2.0), (-9.0, 9.0), (3.0, -40.0)]:
        k = blur_kernel(dx, dy)
        h, w = k.shape
        assert k.dtype == np.float32 and h % 2 == 1 and w % 2 == 1 and max(h, w) <= 15
        assert k.sum() == pytest.approx(1.0, abs=1e-5)
        # Centred: the blur does not move the image.
        ys, xs = np.mgrid[:h, :w]
        assert (k * ys).sum() == pytest.approx((h - 1) / 2, abs=1e-4)
        assert (k * xs).sum() == pytest.approx((w - 1) / 2, abs=1e-4)
    assert blur_kernel(8.0, 0.0).shape == (1, 9)  # along x only


def test_blur_along_x_blurs_vertical_edges_only():
    vertical = np.zeros((S, S, 3), np.uint8)
    vertical[:, S // 2 :] = 200
    horizontal = np.ascontiguousarray(vertical.transpose(1, 0, 2))
    style = ImagingStyle(motion_blur=0.5)
    out_v, out_h = _run(style, [vertical, horizontal], blur=(12.0, 0.0))  # a 6 px blur
    row = out_v[S // 2, :, 0].astype(int)
    assert np.count_nonzero((row > 10) & (row < 190)) >= 4  # a ramp across the edge
    np.testing.assert_array_equal(out_h, horizontal)
    # Short motion (< 0.5 px after the exposure fraction) is no blur at all.
    np.testing.assert_array_equal(_run(style, [vertical], blur=(0.8, 0.0))[0], vertical)


def test_auto_exposure_drives_the_mean_to_target():
    dark = [_scene() // 2] * 30  # mean ~ 64: needs a gain ~ 1.85, within the limits
    style = ImagingStyle(auto_exposure=0.25, target_grey=118.0)
    out = _run(style, dark)
    means = [o.mean() for o in out]
    assert means[0] == pytest.approx(dark[0].mean(), abs=0.5)  # starts at gain 1
    assert abs(means[-1] - 118.0) < 6.0
    assert abs(means[-1] - 118.0) < abs(means[5] - 118.0) < abs(means[0] - 118.0)
    # Fixed exposure leaves the level alone.
    fixed = _run(ImagingStyle(target_grey=118.0), dark)
    assert fixed[-1].mean() == pytest.approx(dark[0].mean(), abs=1e-9)


def test_auto_exposure_gain_is_limited():
    imager = Imager(ImagingStyle(auto_exposure=1.0, target_grey=50.0), S, 0)
    for _ in range(5):
        imager.process(_constant(2))
    assert imager.gain == pytest.approx(2.5)
    for _ in range(5):
        imager.process(_constant(255))
    assert imager.gain == pytest.approx(0.4)


def test_gamma_above_one_brightens_mid_grey():
    grey = [_constant(64)]
    bright = _run(ImagingStyle(gamma=1.5), grey)[0]
    dark = _run(ImagingStyle(gamma=0.7), grey)[0]
    assert int(bright[0, 0, 0]) == round(255 * (64 / 255) ** (1 / 1.5))
    assert dark[0, 0, 0] < 64 < bright[0, 0, 0]
    # Black and white stay put.
    ends = np.zeros((S, S, 3), np.uint8)
    ends[:, S // 2 :] = 255
    np.testing.assert_array_equal(_run(ImagingStyle(gamma=1.5), [ends])[0], ends)


def test_colour_cast_scales_channels():
    out = _run(ImagingStyle(colour_cast=(1.2, 1.0, 0.5)), [_constant(100)])[0]
    assert tuple(int(v) for v in out[0, 0]) == (120, 100, 50)
    saturated = _run(ImagingStyle(colour_cast=(3.0, 1.0, 1.0)), [_constant(100)])[0]
    assert saturated[0, 0, 0] == 255


def test_jpeg_changes_a_noisy_frame_but_keeps_its_mean():
    noisy = _run(ImagingStyle(read_noise=6.0), [_scene()])[0]
    out = _run(ImagingStyle(jpeg_quality=40), [noisy])[0]
    assert not np.array_equal(out, noisy)
    assert np.abs(out.mean((0, 1)) - noisy.mean((0, 1))).max() < 3.0  # channels not swapped
    # Compression removes fine noise: the frame gets smoother.
    assert (
        np.abs(np.diff(out.astype(float), axis=1)).mean()
        < np.abs(np.diff(noisy.astype(float), axis=1)).mean()
    )


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("motion_blur", 1.5),
        ("motion_blur", -0.1),
        ("auto_exposure", 2.0),
        ("target_grey", 0.0),
        ("gamma", 0.0),
        ("colour_cast", (1.0, 0.0, 1.0)),
        ("colour_cast", (1.0, 1.0)),
        ("read_noise", -1.0),
        ("shot_noise", -0.1),
        ("jpeg_quality", 101),
        ("jpeg_quality", -5),
        ("jpeg_quality", 50.5),
    ],
)
def test_style_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ImagingStyle(**{field: value})


def test_process_checks_the_frame():
    imager = Imager(ImagingStyle(), 32, 0)
    with pytest.raises(ValueError, match=r"\(32, 32, 3\)"):
        imager.process(np.zeros((32, 16, 3), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        imager.process(np.zeros((32, 32, 3), np.float32))


def test_sample_imaging_is_deterministic_and_valid():
    assert sample_imaging(np.random.default_rng(7)) == sample_imaging(np.random.default_rng(7))
    styles = [sample_imaging(np.random.default_rng(i)) for i in range(200)]
    assert len(set(styles)) == len(styles)
    for s in styles:
        ImagingStyle(**dataclasses.asdict(s))  # re-validates
        assert 0.8 <= s.gamma <= 1.25 and 95 <= s.target_grey <= 140
        assert s.jpeg_quality == 0 or 35 <= s.jpeg_quality <= 90
    # Each optional stage is sometimes off and sometimes on.
    for field in ("motion_blur", "auto_exposure", "jpeg_quality"):
        off = sum(getattr(s, field) == 0 for s in styles)
        assert 0 < off < len(styles), field
    frames = [_scene(seed=i) for i in range(3)]
    for s in styles[:10]:
        for out in _run(s, frames, blur=(4.0, 1.0)):
            assert out.shape == (S, S, 3) and out.dtype == np.uint8
