"""The backbone contract's base classes, on a toy backbone a plugin author might write."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import Tensor, nn

from ttczoo.models import Backbone, FrameBackbone, InputSpec, LoadReport


class Toy(FrameBackbone):
    """Gray frames -> a strided conv and a batch norm: ``(B,T,1,H,W) -> (B,T,4,H/2,W/2)``."""

    def __init__(self, image_size: int = 8) -> None:
        spec = InputSpec((image_size, image_size), channels=1, mean=(0.0,), std=(1.0,))
        super().__init__(out_channels=4, input_spec=spec)
        self.conv = nn.Conv2d(1, 4, 3, stride=2, padding=1)
        self.bn = nn.BatchNorm2d(4)

    def forward_frames(self, x: Tensor) -> Tensor:
        return self.bn(self.conv(x))


class Parameterless(FrameBackbone):
    def __init__(self) -> None:
        super().__init__(out_channels=3, input_spec=InputSpec((6, 6)))

    def forward_frames(self, x: Tensor) -> Tensor:
        return nn.functional.avg_pool2d(x, 3)


def test_the_base_classes_are_abstract() -> None:
    with pytest.raises(TypeError, match="abstract"):
        Backbone(out_channels=1, input_spec=InputSpec((8, 8)))  # type: ignore[abstract]
    with pytest.raises(TypeError, match="abstract"):
        FrameBackbone(out_channels=1, input_spec=InputSpec((8, 8)))  # type: ignore[abstract]
    assert FrameBackbone.frame_wise and not Backbone.frame_wise


def test_fold_and_unfold_time() -> None:
    x = torch.arange(2 * 3 * 4.0).reshape(2, 3, 4, 1, 1)
    frames, batch = Backbone.fold_time(x)
    assert frames.shape == (6, 4, 1, 1) and batch == 2
    torch.testing.assert_close(frames[4], x[1, 1])  # batch-major: sample 1, frame 1
    torch.testing.assert_close(Backbone.unfold_time(frames, batch), x)


def test_a_frame_backbone_applies_forward_frames_to_every_frame() -> None:
    torch.manual_seed(0)
    toy = Toy().eval()
    x = torch.randn(2, 3, 1, 8, 8)
    out = toy(x)
    assert out.shape == (2, 3, 4, 4, 4)
    for t in range(3):
        torch.testing.assert_close(out[:, t], toy.forward_frames(x[:, t]))


def test_check_input_messages() -> None:
    toy = Toy()
    with pytest.raises(
        ValueError, match=r"^Toy expects a clip \(B, T, C, H, W\), got shape \(2, 1, 8, 8\)$"
    ):
        toy(torch.zeros(2, 1, 8, 8))
    with pytest.raises(
        ValueError, match=r"^Toy expects 1 channel\(s\), got a clip of shape \(2, 1, 3, 8, 8\)$"
    ):
        toy(torch.zeros(2, 1, 3, 8, 8))


def test_default_feature_shape_is_a_dry_run_that_changes_nothing() -> None:
    toy = Toy(image_size=9).train()
    before = {k: v.clone() for k, v in toy.state_dict().items()}
    assert toy.feature_shape(5) == (5, 5, 5)
    assert toy.training  # put back in training mode
    for key, value in toy.state_dict().items():
        assert torch.equal(value, before[key]), key  # batch-norm statistics untouched
    assert all(p.grad is None for p in toy.parameters())
    # On the parameters' dtype and device; a backbone without parameters runs on the CPU.
    assert Toy(image_size=6).double().feature_shape(2) == (2, 3, 3)
    assert Parameterless().feature_shape(4) == (4, 2, 2)
    assert Toy().to("meta").feature_shape(1) == (1, 4, 4)


def test_default_weight_layout_is_the_backbones_own_keys(tmp_path: Path) -> None:
    torch.manual_seed(0)
    source, target = Toy(), Toy()
    layout = target.weight_layout()
    assert (layout.what, layout.strict) == ("Toy", True)
    torch.save(source.state_dict(), tmp_path / "toy.pt")
    assert target.load_pretrained(tmp_path / "toy.pt") == LoadReport([], [])
    torch.testing.assert_close(target.conv.weight, source.conv.weight)
    state = {k: v for k, v in source.state_dict().items() if k != "bn.bias"}
    with pytest.raises(
        ValueError, match=r"^state dict does not fit Toy: missing in the file: bn.bias$"
    ):
        target.load_pretrained(state)
    with pytest.raises(FileNotFoundError, match="absent.pt"):
        target.load_pretrained(tmp_path / "absent.pt")
