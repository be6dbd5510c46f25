"""The fusers: what each computes, time handling, and their errors.

Shapes, widths, backward for every num_frames and the input checks are covered by the
registry-parametrised contract tests in ``test_parts.py``.
"""

from __future__ import annotations

import warnings

import pytest
import torch

from ttczoo.models.fusers import ConcatFuser, Conv3dFuser, LSTMFuser, PoolFuser
from ttczoo.models.parts import FUSERS


def maps(t: int, *, c: int = 8, seed: int = 0) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return torch.randn(2, t, c, 3, 4, generator=generator)


# --- concat and pool -----------------------------------------------------------------------


def test_concat_is_the_papers_fusion() -> None:
    fuser = FUSERS.build("concat", 8, 3, (3, 4), reduced_channels=5)
    assert isinstance(fuser, ConcatFuser) and fuser.out_features == 5 * 3 * 4 * 3
    x = maps(3)
    # Per frame: conv, flatten in C,h,w order; frames concatenated oldest first.
    expected = torch.cat([fuser.conv(x[:, i]).flatten(1) for i in range(3)], dim=1)
    torch.testing.assert_close(fuser(x), expected)
    with pytest.raises(ValueError, match="built for 3x4 feature maps, got 4x4"):
        fuser(torch.zeros(2, 3, 8, 4, 4))


def test_paper_concat_width_at_224() -> None:
    fuser = FUSERS.build("concat", 512, 6, (7, 7))
    assert fuser.out_features == 4704
    assert fuser.conv.weight.shape == (16, 512, 3, 3) and fuser.conv.bias is not None
    assert fuser.conv.padding == (1, 1)


def test_pool_averages_time_and_space() -> None:
    fuser = FUSERS.build("pool", 8, 2, (3, 4))
    assert isinstance(fuser, PoolFuser) and fuser.out_features == 8
    x = maps(2)
    torch.testing.assert_close(fuser(x), x.mean(dim=(1, 3, 4)))
    assert fuser(torch.zeros(1, 2, 8, 5, 5)).shape == (1, 8)  # any map size


# --- lstm ------------------------------------------------------------------------------------


def test_lstm_returns_the_last_step_of_the_sequence() -> None:
    torch.manual_seed(0)
    fuser = FUSERS.build("lstm", 8, 5, (3, 4), hidden_size=6, reduced_features=7).eval()
    assert isinstance(fuser, LSTMFuser) and fuser.out_features == 6
    x = maps(5)
    with torch.no_grad():
        # Documented reduction: mean over (h, w), then Linear + ReLU; oldest frame first.
        steps = torch.relu(fuser.reduce[0](x.mean(dim=(3, 4))))
        outputs, _ = fuser.lstm(steps)
        torch.testing.assert_close(fuser(x), outputs[:, -1])


def test_lstm_output_depends_on_the_last_and_the_first_frame() -> None:
    torch.manual_seed(0)
    fuser = FUSERS.build("lstm", 8, 4, (3, 4), hidden_size=6).eval()
    x = maps(4)
    with torch.no_grad():
        base = fuser(x)
        last, first = x.clone(), x.clone()
        last[:, -1] += 1.0
        first[:, 0] += 1.0
        assert not torch.allclose(fuser(last), base)  # the newest frame is the last step
        assert not torch.allclose(fuser(first), base)  # the state carries the oldest frame


def test_lstm_bidirectional_concatenates_both_final_states() -> None:
    torch.manual_seed(0)
    fuser = FUSERS.build("lstm", 8, 3, (3, 4), hidden_size=5, bidirectional=True).eval()
    assert fuser.out_features == 10
    x = maps(3)
    with torch.no_grad():
        outputs, _ = fuser.lstm(fuser.reduce(x.mean(dim=(3, 4))))
        # Forward direction after the newest frame, backward direction after the oldest.
        expected = torch.cat([outputs[:, -1, :5], outputs[:, 0, 5:]], dim=1)
        torch.testing.assert_close(fuser(x), expected)


def test_lstm_layers_and_dropout() -> None:
    fuser = FUSERS.build("lstm", 8, 2, (3, 4), hidden_size=4, num_layers=2, dropout=0.25)
    assert fuser.lstm.num_layers == 2 and fuser.lstm.dropout == 0.25
    assert fuser(maps(2)).shape == (2, 4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # torch warns about dropout on a single layer
        single = FUSERS.build("lstm", 8, 2, (3, 4), num_layers=1, dropout=0.25)
    assert single.lstm.dropout == 0.0


# --- conv3d ----------------------------------------------------------------------------------


def test_conv3d_layers_and_pooling() -> None:
    torch.manual_seed(0)
    fuser = FUSERS.build("conv3d", 8, 4, (3, 4), channels=6, num_layers=2).eval()
    assert isinstance(fuser, Conv3dFuser) and fuser.out_features == 6
    kinds = [type(m).__name__ for m in fuser.layers]
    assert kinds == ["Conv3d", "BatchNorm3d", "ReLU"] * 2
    assert fuser.layers[0].weight.shape == (6, 8, 3, 3, 3) and fuser.layers[0].bias is None
    assert fuser.layers[3].weight.shape == (6, 6, 3, 3, 3)
    x = maps(4)
    with torch.no_grad():
        expected = fuser.layers(x.permute(0, 2, 1, 3, 4)).mean(dim=(2, 3, 4))
        torch.testing.assert_close(fuser(x), expected)


@pytest.mark.parametrize("train", [True, False])
def test_conv3d_single_frame(train: bool) -> None:
    fuser = FUSERS.build("conv3d", 8, 1, (3, 4), channels=5).train(train)
    assert fuser.kernel_time == 1  # a 3-tap kernel would only see padding around one frame
    out = fuser(maps(1))
    assert out.shape == (2, 5) and torch.isfinite(out).all()
    assert (out >= 0).all()  # ReLU before the average


def test_conv3d_time_kernel_is_clamped_to_the_window() -> None:
    assert FUSERS.build("conv3d", 8, 2, (3, 4)).kernel_time == 3
    assert FUSERS.build("conv3d", 8, 2, (3, 4), kernel_time=5).kernel_time == 3
    assert FUSERS.build("conv3d", 8, 6, (3, 4), kernel_time=5).kernel_time == 5


def test_conv3d_mixes_neighbouring_frames() -> None:
    torch.manual_seed(0)
    fuser = FUSERS.build("conv3d", 8, 3, (3, 4), channels=4).eval()
    x = maps(3)
    with torch.no_grad():
        before = fuser.layers(x.transpose(1, 2))[:, :, 1]  # the middle frame's output maps
        x[:, 0] += 1.0
        after = fuser.layers(x.transpose(1, 2))[:, :, 1]
    assert not torch.allclose(before, after)


# --- both ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "kwargs", "error", "match"),
    [
        ("lstm", {"dropout": 1.0}, ValueError, r"dropout must be in \[0, 1\)"),
        ("lstm", {"hidden_size": 0}, ValueError, "hidden_size must be >= 1"),
        ("lstm", {"hidden": 4}, TypeError, "accepted: hidden_size"),
        ("conv3d", {"kernel_time": 2}, ValueError, "kernel_time must be odd"),
        ("conv3d", {"channels": 0}, ValueError, "channels must be >= 1"),
    ],
)
def test_bad_arguments_are_refused(name: str, kwargs: dict, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        FUSERS.build(name, 8, 6, (3, 4), **kwargs)


@pytest.mark.parametrize("name", ["lstm", "conv3d"])
def test_pooling_fusers_take_any_map_size(name: str) -> None:
    fuser = FUSERS.build(name, 8, 3, (3, 4)).eval()
    assert fuser(torch.zeros(2, 3, 8, 5, 5)).shape == (2, 256)
    assert fuser(torch.zeros(1, 3, 8, 2, 2)).shape == (1, 256)
