"""The training augmentation: one flip drawn per clip, applied to all its frames."""

from __future__ import annotations

import pytest
import torch

from ttczoo.data.transforms import train_transform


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
