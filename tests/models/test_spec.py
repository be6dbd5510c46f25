"""InputSpec: what a backbone expects of its pixels, and the one step that gets them there."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from tests.models.helpers import uint8_clip
from ttczoo.models import InputSpec
from ttczoo.models.spec import IMAGENET_MEAN, IMAGENET_STD


def test_imagenet_normalisation() -> None:
    spec = InputSpec((8, 8))
    assert (spec.mean, spec.std, spec.channels) == (IMAGENET_MEAN, IMAGENET_STD, 3)
    clip = torch.full((1, 1, 3, 8, 8), 255, dtype=torch.uint8)
    out = spec.normalize(clip)
    assert out.dtype == torch.float32
    for c in range(3):
        expected = (1.0 - spec.mean[c]) / spec.std[c]
        torch.testing.assert_close(out[0, 0, c], torch.full((8, 8), expected))


def test_resizes_to_its_image_size() -> None:
    spec = InputSpec((16, 12), mean=(0.0,) * 3, std=(1.0,) * 3)
    clip = uint8_clip(2, 3, 3, 24, 20)
    out = spec.normalize(clip)
    assert out.shape == (2, 3, 3, 16, 12)
    frames = clip.reshape(6, 3, 24, 20).float() / 255
    expected = F.interpolate(frames, size=(16, 12), mode="bilinear", antialias=True)
    torch.testing.assert_close(out, expected.reshape(2, 3, 3, 16, 12))
    same = uint8_clip(1, 1, 3, 16, 12)
    torch.testing.assert_close(spec.normalize(same), same.float() / 255)  # no resize needed


def test_gray_uses_bt601_luma() -> None:
    spec = InputSpec((8, 8), channels=1, mean=(0.0,), std=(1.0,))
    clip = uint8_clip(2, 2, 3, 8, 8)
    r, g, b = clip.float().unbind(dim=2)
    expected = ((0.299 * r + 0.587 * g + 0.114 * b) / 255).unsqueeze(2)
    torch.testing.assert_close(spec.normalize(clip), expected)


def test_lists_from_yaml_become_tuples() -> None:
    spec = InputSpec([8, 6], channels=1, mean=[0.5], std=[0.25])
    assert spec == InputSpec((8, 6), channels=1, mean=(0.5,), std=(0.25,))
    assert hash(spec) == hash(InputSpec((8, 6), channels=1, mean=(0.5,), std=(0.25,)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"image_size": (8, 8), "channels": 1}, "one value per channel"),  # ImageNet's 3 means
        ({"image_size": (8,)}, r"image_size must be \(H, W\)"),
        ({"image_size": (0, 8)}, "positive sizes"),
        ({"image_size": (8, 8), "channels": 2, "mean": (0,) * 2, "std": (1,) * 2}, "1 .* or 3"),
        ({"image_size": (8, 8), "std": (0.2, 0.0, 0.2)}, "std must be positive"),
    ],
)
def test_input_spec_validates(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        InputSpec(**kwargs)


def test_normalize_takes_uint8_rgb_clips_only() -> None:
    spec = InputSpec((8, 8))
    with pytest.raises(ValueError, match=r"\(B, T, 3, H, W\), got \(1, 3, 8, 8\)"):
        spec.normalize(torch.zeros(1, 3, 8, 8, dtype=torch.uint8))
    with pytest.raises(ValueError, match=r"\(B, T, 3, H, W\)"):
        spec.normalize(torch.zeros(1, 1, 1, 8, 8, dtype=torch.uint8))
    with pytest.raises(TypeError, match="expected a uint8 clip, got dtype torch.float32"):
        spec.normalize(torch.zeros(1, 1, 3, 8, 8))


def test_normalize_makes_its_constants_once_and_never_as_inference_tensors() -> None:
    """Made once per spec and device (a stream normalises every frame), and made first inside
    inference mode (a stream) they are still ordinary tensors that training may use."""
    from ttczoo.models.spec import _constants

    spec = InputSpec((4, 4), 1, (0.5,), (0.25,))
    clip = torch.randint(0, 256, (1, 2, 3, 4, 4), dtype=torch.uint8)
    with torch.inference_mode():
        first = spec.normalize(clip)
    made = _constants(spec, clip.device)
    assert made is _constants(spec, clip.device)
    assert not any(t.is_inference() for t in made if t is not None)
    assert torch.equal(spec.normalize(clip), first)
    gray = (clip.float() * torch.tensor([0.299, 0.587, 0.114]).view(1, 1, 3, 1, 1)).sum(2, True)
    assert torch.allclose(first, (gray / 255 - 0.5) / 0.25, atol=1e-5)
