"""The streaming forecaster: cached features give the recomputed window's forecasts, for every
registered part; frames are prepared as the net's own input adapter prepares a clip."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from tests.models.test_parts import CPU_RUNS, small_kwargs
from ttczoo.models import InputSpec, TTCNet, create_model
from ttczoo.models.fusers import ConcatFuser
from ttczoo.models.heads import RegressionHead
from ttczoo.models.parts import FUSERS, HEADS
from ttczoo.stream import StreamingForecaster, TorchRuntime, prepare_frame
from ttczoo.stream.model import LoadedModel

TINY = {"in_channels": 3, "image_size": 16}


def frames(count: int, size=(24, 32), seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (*size, 3), dtype=np.uint8) for _ in range(count)]


def forecaster(net, *, cache: bool, frame_stride: int = 1) -> StreamingForecaster:
    model = LoadedModel(net=net.eval(), name="test", frame_stride=frame_stride)
    return StreamingForecaster.from_model(model, cache=cache)


def assert_same_forecasts(net, count: int = 7, frame_stride: int = 1) -> list:
    cached = forecaster(net, cache=True, frame_stride=frame_stride)
    whole = forecaster(net, cache=False, frame_stride=frame_stride)
    out = []
    for frame in frames(count):
        a, b = cached.push(frame), whole.push(frame)
        assert (a is None) == (b is None)
        if a is None:
            continue
        for key in ("ttc_s", "ttc_lo", "ttc_hi", "p_event"):
            x, y = getattr(a, key), getattr(b, key)
            assert (x is None) == (y is None), key
            if x is not None:
                assert abs(x - y) <= 1e-5, (key, x, y)
        out.append(a)
    return out


def with_mean(net, mean: float = 2.0):
    net.set_target_mean(mean)
    return net


@pytest.mark.parametrize("name", CPU_RUNS)
def test_every_backbone_streams_its_recomputed_forecasts(name):
    torch.manual_seed(0)
    net = with_mean(
        create_model(
            name,
            "pool",
            "regression",
            num_frames=2,
            backbone_args=small_kwargs(name),
            head_args={"hidden_features": 8},
        )
    )
    out = assert_same_forecasts(net, count=4)
    assert len(out) == 3, "one forecast per frame once 2 are held"
    assert forecaster(net, cache=True).cache == bool(net.backbone.frame_wise)


@pytest.mark.parametrize("fuser", FUSERS.names())
def test_every_fuser_streams_its_recomputed_forecasts(fuser):
    torch.manual_seed(0)
    net = with_mean(
        create_model(
            "resnet8",
            fuser,
            "regression",
            num_frames=3,
            backbone_args=TINY,
            head_args={"hidden_features": 8},
        )
    )
    assert len(assert_same_forecasts(net)) == 5


@pytest.mark.parametrize("head", HEADS.names())
def test_every_head_streams_its_recomputed_forecasts_and_interval(head):
    torch.manual_seed(0)
    net = with_mean(
        create_model(
            "resnet8",
            "concat",
            head,
            num_frames=3,
            backbone_args=TINY,
            head_args={"hidden_features": 8},
        )
    )
    out = assert_same_forecasts(net)
    f = out[-1]
    assert 0.0 <= f.ttc_s <= 6.0
    if net.head.has_variance:
        assert f.ttc_lo <= f.ttc_s + 1e-6 and f.ttc_s <= f.ttc_hi + 1e-6
    else:
        assert f.ttc_lo is None and f.ttc_hi is None
    assert (f.p_event is not None) == net.head.has_event


def test_a_frame_stride_windows_every_other_frame():
    torch.manual_seed(0)
    net = with_mean(
        create_model(
            "resnet8",
            "concat",
            "gaussian",
            num_frames=3,
            backbone_args=TINY,
            head_args={"hidden_features": 8},
        )
    )
    out = assert_same_forecasts(net, count=9, frame_stride=2)
    assert len(out) == 9 - 4, "a window of 3 frames 2 apart spans 5 frames"
    # The last forecast is the net's on frames 4, 6, 8 of the nine.
    seq = frames(9)
    clip = torch.stack([prepare_frame(seq[i], net.input_spec) for i in (4, 6, 8)])[None]
    with torch.no_grad():
        expected = (net.seconds(net(clip)).clamp(0, 6)).item()
    assert abs(out[-1].ttc_s - expected) <= 1e-5


def test_a_streamed_forecast_is_the_nets_on_the_same_frames():
    torch.manual_seed(0)
    net = with_mean(
        create_model(
            "resnet8",
            "concat",
            "regression",
            num_frames=3,
            backbone_args=TINY,
            head_args={"hidden_features": 8},
        )
    )
    seq = frames(3, size=(48, 64))
    stream = forecaster(net, cache=True)
    results = [stream.push(f) for f in seq]
    assert results[:2] == [None, None] and stream.ready
    clip = torch.stack([prepare_frame(f, net.input_spec) for f in seq])[None]
    with torch.no_grad():
        expected = net.seconds(net(clip)).clamp(0, 6).item()
    assert abs(results[2].ttc_s - expected) <= 1e-5
    assert results[2].latency_ms > 0
    stream.reset()
    assert stream.held == 0 and stream.push(seq[0]) is None


def test_prepare_frame_squashes_the_whole_frame_and_resizes_like_the_net():
    net = create_model("resnet8", "concat", "regression", num_frames=3, backbone_args=TINY)
    frame = np.zeros((48, 64, 3), dtype=np.uint8)
    frame[:, :32] = 255  # the left half white: squashed, not cropped, it stays the left half
    x = prepare_frame(frame, net.input_spec)
    assert x.shape == (3, 16, 16)
    # The net's own input adapter on the same frame as a clip (it resizes in float; the frame
    # path on uint8, so they differ by rounding only).
    clip = torch.from_numpy(frame).permute(2, 0, 1)[None, None]
    expected = net.preprocess(clip)[0, 0]
    one_level = 1 / (255 * min(net.input_spec.std))
    assert (x - expected).abs().max() <= one_level
    white = net.input_spec.normalize(torch.full((1, 1, 3, 16, 16), 255, dtype=torch.uint8))[0, 0]
    assert torch.allclose(x[:, :, :7], white[:, :, :7])
    black = net.input_spec.normalize(torch.zeros((1, 1, 3, 16, 16), dtype=torch.uint8))[0, 0]
    assert torch.allclose(x[:, :, 9:], black[:, :, 9:])
    # store_size: area averaging to that side first, as the training loader's image_size did.
    stored = cv2.resize(frame, (24, 24), interpolation=cv2.INTER_AREA)
    via = net.preprocess(torch.from_numpy(stored).permute(2, 0, 1)[None, None])[0, 0]
    assert (prepare_frame(frame, net.input_spec, store_size=24) - via).abs().max() <= one_level
    gray = create_model(
        "resnet8",
        "concat",
        "regression",
        num_frames=3,
        backbone_args={"in_channels": 1, "image_size": 16},
    )
    assert prepare_frame(frame, gray.input_spec).shape == (1, 16, 16)
    with pytest.raises(ValueError, match=r"RGB uint8 frame \(H, W, 3\)"):
        prepare_frame(frame[..., 0], net.input_spec)


def test_the_torch_runtime_refuses_to_cache_a_window_backbone():
    net = create_model(
        "inception_i3d",
        "pool",
        "regression",
        num_frames=4,
        backbone_args=small_kwargs("inception_i3d"),
    )
    runtime = TorchRuntime(net)
    assert not runtime.frame_wise
    with pytest.raises(TypeError, match="not frame-wise"):
        runtime.encode(torch.zeros(1, 3, 32, 32))


def test_the_cache_holds_the_concat_fusers_reduced_maps():
    # The concat fuser's per-frame conv runs once per frame, so the ring holds its channels.
    torch.manual_seed(0)
    net = with_mean(
        create_model(
            "resnet8",
            "concat",
            "gaussian",
            num_frames=3,
            backbone_args=TINY,
            fuser_args={"reduced_channels": 4},
            head_args={"hidden_features": 8},
        )
    )
    stream = forecaster(net, cache=True)
    assert stream.runtime.reduces_frames
    assert_same_forecasts(net)
    stream.push(frames(1)[0])
    assert stream._ring[0].shape == (4, *net.fuser.feature_size)


class _DoubledConcat(ConcatFuser):
    """Overrides forward alone: its reduce_frames / fuse_reduced pair is no longer forward."""

    def forward(self, x):
        return 2 * super().forward(x)


def test_a_fuser_that_overrides_forward_alone_is_cached_whole():
    torch.manual_seed(0)
    fuser = _DoubledConcat(128, 3, (1, 1), reduced_channels=4)
    assert ConcatFuser(128, 3, (1, 1)).splits_frames() and not fuser.splits_frames()
    net = with_mean(
        TTCNet(
            create_model("resnet8", "pool", "regression", backbone_args=TINY).backbone,
            fuser,
            RegressionHead(fuser.out_features, hidden_features=8),
            num_frames=3,
        )
    )
    assert not forecaster(net, cache=True).runtime.reduces_frames
    assert len(assert_same_forecasts(net)) == 5


@pytest.mark.parametrize("channels", [3, 1])
def test_prepare_frame_is_the_specs_normalize_of_the_resized_frame_bit_for_bit(channels):
    spec = InputSpec((20, 16), channels, (0.4,) * channels, (0.3,) * channels)
    for frame in frames(3, size=(48, 64)):
        x = torch.from_numpy(frame).permute(2, 0, 1)[None]
        resized = F.interpolate(x, size=(20, 16), mode="bilinear", antialias=True)
        assert torch.equal(prepare_frame(frame, spec), spec.normalize(resized[None])[0, 0])
