"""The training augmentation: one flip drawn per clip, applied to all its frames."""

from __future__ import annotations

import pytest
import torch
from torchvision.transforms.v2 import functional as TF

from ttczoo.data.transforms import ColourJitter, train_transform


def _clip(seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (4, 3, 8, 8), generator=g, dtype=torch.uint8)


def test_a_flip_is_the_same_for_every_frame_of_a_clip():
    torch.testing.assert_close(train_transform(1.0)(_clip(0)), _clip(0).flip(-1))
    torch.manual_seed(0)
    half = train_transform(0.5)
    outcomes = set()
    for i in range(40):
        ref = _clip(i)
        out = half(ref.clone())
        assert out.dtype == torch.uint8 and type(out) is torch.Tensor
        per_frame = [bool(torch.equal(c, r.flip(-1))) for c, r in zip(out, ref)]
        assert len(set(per_frame)) == 1, "frames of one clip flipped differently"
        if not per_frame[0]:
            torch.testing.assert_close(out, ref)
        outcomes.add(per_frame[0])
    assert outcomes == {True, False}


def test_no_flip_is_no_transform_and_a_probability_is_checked():
    assert train_transform(0.0) is None
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match=r"flip_p must be in \[0, 1\]"):
            train_transform(bad)


def _still_clip(frames: int = 4, size: int = 16) -> torch.Tensor:
    frame = torch.randint(
        0, 256, (1, 3, size, size), dtype=torch.uint8, generator=torch.Generator().manual_seed(0)
    )
    return frame.repeat(frames, 1, 1, 1)


def test_colour_jitter_and_crops_are_drawn_once_per_clip():
    torch.manual_seed(0)
    still = _still_clip()
    aug = train_transform(0.0, colour_jitter=0.4, crop_scale=0.5)
    changed = 0
    for _ in range(10):
        out = aug(still)
        assert out.shape == still.shape and out.dtype == torch.uint8
        assert all(torch.equal(out[0], f) for f in out[1:])  # every frame alike
        changed += not torch.equal(out, still)
    assert changed >= 8


def test_frame_jitter_repeats_an_inner_frame_and_keeps_the_last():
    torch.manual_seed(0)
    clip = torch.arange(6, dtype=torch.uint8).view(6, 1, 1, 1).expand(6, 3, 2, 2).contiguous()
    aug = train_transform(0.0, frame_jitter_p=1.0)
    for _ in range(20):
        out = aug(clip)[:, 0, 0, 0]
        assert out[-1] == 5 and out[0] == 0
        diff = (out != clip[:, 0, 0, 0]).nonzero().flatten().tolist()
        assert len(diff) == 1 and 0 < diff[0] < 5
        k = diff[0]
        assert out[k] in (k - 1, k + 1)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"colour_jitter": 1.5}, "colour_jitter"),
        ({"crop_scale": 0.0}, "crop_scale"),
        ({"frame_jitter_p": -0.1}, "frame_jitter_p"),
    ],
)
def test_bad_augmentation_values_are_refused(kwargs, name):
    with pytest.raises(ValueError, match=name):
        train_transform(0.5, **kwargs)


# --- the colour jitter: torchvision's, in OpenCV's uint8 arithmetic --------------------------


def _steps_alone(jitter: ColourJitter, step: int, value: float) -> ColourJitter:
    """``jitter`` made to run ``step`` alone with ``value`` (factor or hue turns)."""
    factors = [1.0, 1.0, 1.0, 0.0]
    factors[step] = value
    jitter.draw = lambda: ([step], *factors)
    return jitter


@pytest.mark.parametrize(
    "step, value, theirs",
    [
        (0, 1.25, lambda c: TF.adjust_brightness(c, 1.25)),
        (0, 0.7, lambda c: TF.adjust_brightness(c, 0.7)),
        (1, 0.75, lambda c: TF.adjust_contrast(c, 0.75)),
        (1, 1.3, lambda c: TF.adjust_contrast(c, 1.3)),
        (2, 1.3, lambda c: TF.adjust_saturation(c, 1.3)),
        (2, 0.6, lambda c: TF.adjust_saturation(c, 0.6)),
        (3, 0.07, lambda c: TF.adjust_hue(c, 0.07)),
        (3, -0.1, lambda c: TF.adjust_hue(c, -0.1)),
    ],
)
def test_each_colour_step_is_torchvisions_to_rounding(step, value, theirs):
    clip = _clip(3).repeat(1, 1, 4, 4)  # (4, 3, 32, 32): saturated colours, the hardest hue
    ours = _steps_alone(ColourJitter(0.3, 0.3, 0.3, 0.1), step, value)(clip)
    assert ours.dtype == torch.uint8 and ours.shape == clip.shape
    diff = (ours.int() - theirs(clip).int()).abs()
    assert diff.float().mean() < 1.0
    # Rounding instead of truncation: one level; the 8-bit hue circle: a few more.
    assert diff.max() <= (1 if step < 3 else 12)
    assert not torch.equal(ours, clip)


def test_colour_jitter_draws_torchvisions_ranges_in_a_random_order():
    torch.manual_seed(0)
    jitter = ColourJitter(0.3, 0.2, 0.1, 0.05)
    orders, draws = set(), []
    for _ in range(300):
        order, b, c, s, h = jitter.draw()
        orders.add(tuple(order))
        draws.append((b, c, s, h))
    assert len(orders) > 12 and all(sorted(o) == [0, 1, 2, 3] for o in orders)
    draws = torch.tensor(draws)
    for col, (lo, hi) in enumerate([(0.7, 1.3), (0.8, 1.2), (0.9, 1.1), (-0.05, 0.05)]):
        assert lo <= draws[:, col].min() and draws[:, col].max() <= hi
        assert draws[:, col].max() - draws[:, col].min() > 0.9 * (hi - lo)
    torch.manual_seed(1)
    first = jitter.draw()
    torch.manual_seed(1)
    assert jitter.draw() == first


def test_colour_jitter_of_nothing_is_the_clip_and_bad_input_is_named():
    clip = _clip(4)
    assert torch.equal(ColourJitter(0.0, 0.0, 0.0, 0.0)(clip), clip)
    with pytest.raises(ValueError, match=r"\(T, 3, H, W\) uint8 clip, got torch.float32"):
        ColourJitter(0.1, 0.1, 0.1, 0.0)(clip.float())
    with pytest.raises(ValueError, match=r"hue jitter must be in \[0, 0.5\], got 0.7"):
        ColourJitter(0.1, 0.1, 0.1, 0.7)
