"""The heads: the paper's regression, ``gaussian`` and ``bins`` losses by hand, uncertainty,
bins, the wired mean.

Shapes, the loss, backward and the ``has_variance`` contract for every head are covered by the
registry-parametrised contract tests in ``test_parts.py``.
"""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from tests.models.helpers import uint8_clip
from ttczoo.models import create_model
from ttczoo.models.heads import BinsHead, GaussianHead, Head
from ttczoo.models.parts import HEADS


def one_hot_logits(bins: list[int], num_bins: int = 60) -> torch.Tensor:
    """Logits whose softmax is exactly one-hot (log of a one-hot distribution)."""
    return torch.log(F.one_hot(torch.tensor(bins), num_bins).float())


# --- regression ----------------------------------------------------------------------------


def test_regression_head_is_the_papers() -> None:
    head = HEADS.build("regression", 4704)
    kinds = [type(m).__name__ for m in head.layers]
    assert kinds == ["ReLU", "Linear", "ReLU", "Dropout", "Linear"]
    assert head.layers[1].weight.shape == (2048, 4704)
    assert head.layers[4].weight.shape == (1, 2048)
    assert head.layers[3].p == 0.5
    prediction = torch.tensor([[1.0], [3.0]])
    assert head.loss(prediction, torch.tensor([0.0, 1.0])).item() == pytest.approx(2.5)
    torch.testing.assert_close(head.seconds(prediction), torch.tensor([1.0, 3.0]))


def test_regression_has_no_variance() -> None:
    assert not HEADS.build("regression", 4).has_variance and not Head.has_variance


# --- gaussian --------------------------------------------------------------------------------


def test_gaussian_layout_and_outputs() -> None:
    head = HEADS.build("gaussian", 12, hidden_features=8, dropout=0.1)
    assert isinstance(head, GaussianHead) and head.num_outputs == 2 and head.has_variance
    kinds = [type(m).__name__ for m in head.layers]
    assert kinds == ["ReLU", "Linear", "ReLU", "Dropout", "Linear"]
    assert head.layers[1].weight.shape == (8, 12) and head.layers[4].weight.shape == (2, 8)
    assert head.layers[3].p == 0.1
    with torch.no_grad():
        head.layers[4].bias[1] = 100.0  # far outside the sane range
        prediction = head.eval()(torch.randn(3, 12))
    assert (prediction[:, 1] == GaussianHead.max_log_variance).all()


def test_gaussian_nll_equals_hand_computation() -> None:
    head = HEADS.build("gaussian", 4)
    prediction = torch.tensor([[0.5, 0.0], [-1.0, math.log(4.0)], [2.0, 50.0]])
    target = torch.tensor([1.5, 0.0, 2.0])
    mean, logvar = prediction[:, 0], prediction[:, 1].clamp(max=GaussianHead.max_log_variance)
    per_sample = 0.5 * (logvar + (target - mean) ** 2 / logvar.exp() + math.log(2 * math.pi))
    assert head.loss(prediction, target).item() == pytest.approx(per_sample.mean().item())
    # Sample 0 by hand: 0.5 * (0 + 1 + log 2pi).
    assert per_sample[0].item() == pytest.approx(0.5 * (1 + math.log(2 * math.pi)))
    torch.testing.assert_close(head.seconds(prediction), mean)
    torch.testing.assert_close(head.variance(prediction)[:2], torch.tensor([1.0, 4.0]))
    with pytest.raises(ValueError, match="one target per sample"):
        head.loss(prediction, torch.zeros(2))


def test_gaussian_loss_is_finite_for_extreme_log_variance() -> None:
    head = HEADS.build("gaussian", 4)
    prediction = torch.tensor([[0.0, -1e4], [0.0, 1e4]], requires_grad=True)
    loss = head.loss(prediction, torch.tensor([1.0, 1.0]))
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(prediction.grad).all()
    assert (head.variance(prediction) > 0).all()


@pytest.mark.parametrize("level", [0.5, 0.9])
def test_gaussian_interval_covers_level_of_its_own_samples(level: float) -> None:
    head = HEADS.build("gaussian", 4)
    prediction = torch.tensor([[0.0, 0.0], [1.5, math.log(0.25)], [-2.0, math.log(3.0)]])
    lo, hi = head.interval(prediction, level=level)
    normal = torch.distributions.Normal(prediction[:, 0], head.variance(prediction).sqrt())
    torch.testing.assert_close(hi, normal.icdf(torch.tensor((1 + level) / 2)))
    torch.testing.assert_close(lo + hi, 2 * prediction[:, 0])  # symmetric about the mean
    generator = torch.Generator().manual_seed(0)
    noise = torch.randn(40_000, 3, generator=generator)
    samples = prediction[:, 0] + noise * head.variance(prediction).sqrt()
    coverage = ((samples >= lo) & (samples <= hi)).float().mean(dim=0)
    torch.testing.assert_close(coverage, torch.full((3,), level), atol=0.01, rtol=0)


# --- bins ------------------------------------------------------------------------------------


def test_bins_target_to_bin_mapping() -> None:
    head = HEADS.build("bins", 4)
    assert isinstance(head, BinsHead) and head.num_outputs == 60
    ttc = torch.tensor([0.1, 3.0, 6.0, 0.30000001, 0.29999999, 0.15, 0.2, 0.0, -1.0, 7.0])
    expected = torch.tensor([0, 29, 59, 2, 2, 1, 1, 0, 0, 59])
    torch.testing.assert_close(head.bin_of(ttc), expected)
    torch.testing.assert_close(head.bin_of(ttc.double()), expected)
    # Every TTC value of the task, as float32 seconds, lands in its own bin.
    every = torch.arange(1, 61, dtype=torch.float32) / 10
    torch.testing.assert_close(head.bin_of(every), torch.arange(60))


def test_bins_loss_is_cross_entropy_of_the_centred_targets_bins() -> None:
    mean = 2.37
    head = HEADS.build("bins", 4, target_mean=mean)
    generator = torch.Generator().manual_seed(0)
    logits = torch.randn(60, 60, generator=generator)
    ttc = torch.arange(1, 61, dtype=torch.float32) / 10
    centred = ttc - torch.tensor(mean)  # float32 noise, as the module computes it
    labels = torch.arange(60)
    hand = -(logits.log_softmax(dim=1)[labels, labels]).mean()
    assert head.loss(logits, centred).item() == pytest.approx(hand.item(), rel=1e-6)
    smooth = HEADS.build("bins", 4, target_mean=mean, label_smoothing=0.1)
    log_p = logits.log_softmax(dim=1)
    hand_smooth = (0.9 * -log_p[labels, labels] + 0.1 * -log_p.mean(dim=1)).mean()
    assert smooth.loss(logits, centred).item() == pytest.approx(hand_smooth.item(), rel=1e-6)


def test_bins_one_hot_reads_as_the_ttc() -> None:
    head = HEADS.build("bins", 4, target_mean=2.5)
    prediction = one_hot_logits([0, 29, 59])
    torch.testing.assert_close(head.probabilities(prediction).sum(dim=1), torch.ones(3))
    seconds = head.seconds(prediction)
    torch.testing.assert_close(seconds, torch.tensor([0.1, 3.0, 6.0]) - 2.5)
    torch.testing.assert_close(head.variance(prediction), torch.zeros(3))
    lo, hi = head.interval(prediction)
    torch.testing.assert_close(lo, seconds)
    torch.testing.assert_close(hi, seconds)


def test_bins_expected_value_variance_and_interval_by_hand() -> None:
    head = HEADS.build("bins", 4, num_bins=5, bin_width_s=0.5)
    p = torch.tensor([[0.5, 0.0, 0.5, 0.0, 0.0], [0.1, 0.2, 0.4, 0.2, 0.1]])
    prediction = p.log()
    torch.testing.assert_close(head.centres, torch.tensor([0.5, 1.0, 1.5, 2.0, 2.5]))
    torch.testing.assert_close(head.seconds(prediction), torch.tensor([1.0, 1.5]))
    torch.testing.assert_close(head.variance(prediction), torch.tensor([0.25, 0.3]))
    lo, hi = head.interval(prediction, level=0.6)  # quantiles 0.2 and 0.8
    torch.testing.assert_close(lo, torch.tensor([0.5, 1.0]))
    torch.testing.assert_close(hi, torch.tensor([1.5, 2.0]))


def test_bins_interval_holds_at_least_level() -> None:
    head = HEADS.build("bins", 4)
    generator = torch.Generator().manual_seed(0)
    prediction = 3 * torch.randn(16, 60, generator=generator)
    p = head.probabilities(prediction)
    for level in (0.5, 0.8, 0.95):
        lo, hi = head.interval(prediction, level=level)
        inside = (head.centres >= lo[:, None] - 1e-6) & (head.centres <= hi[:, None] + 1e-6)
        assert ((p * inside).sum(dim=1) >= level - 1e-6).all()


def test_bins_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match="num_bins >= 2"):
        HEADS.build("bins", 4, num_bins=1)
    with pytest.raises(ValueError, match="bin_width_s > 0"):
        HEADS.build("bins", 4, bin_width_s=0.0)
    with pytest.raises(ValueError, match="label_smoothing"):
        HEADS.build("bins", 4, label_smoothing=1.0)


# --- the wired target mean -------------------------------------------------------------------


def bins_net(target_mean: float, seed: int = 0):
    torch.manual_seed(seed)
    return create_model(
        "resnet8",
        "pool",
        "bins",
        num_frames=1,
        backbone_args={"image_size": 32},
        target_mean=target_mean,
        head_args={"hidden_features": 16},
    ).eval()


def test_create_model_wires_the_target_mean_into_bins() -> None:
    net = bins_net(2.5)
    assert net.head.target_mean.item() == 2.5 == net.target_mean.item()
    prediction = one_hot_logits([29, 4])
    torch.testing.assert_close(net.head.seconds(prediction), torch.tensor([0.5, -2.0]))
    torch.testing.assert_close(net.seconds(prediction), torch.tensor([3.0, 0.5]))
    with pytest.raises(TypeError, match="head 'bins': 'target_mean' are wired"):
        create_model("resnet8", "pool", "bins", num_frames=1, head_args={"target_mean": 1.0})
    # Heads without the parameter still refuse it as an unknown keyword.
    with pytest.raises(TypeError, match=r"unexpected keyword argument\(s\) 'target_mean'"):
        create_model("resnet8", "pool", "regression", head_args={"target_mean": 1.0})


def test_state_dict_round_trip_restores_both_means() -> None:
    trained = bins_net(2.5, seed=0)
    fresh = bins_net(1.0, seed=1)
    state = trained.state_dict()
    assert state["head.target_mean"].item() == 2.5 and "head.centres" not in state
    fresh.load_state_dict(state)
    assert fresh.target_mean.item() == fresh.head.target_mean.item() == 2.5
    clip = uint8_clip(3, 1, 3, 32, 32)
    torch.testing.assert_close(fresh.predict_seconds(clip), trained.predict_seconds(clip))
    logits = torch.randn(3, 60)
    torch.testing.assert_close(fresh.seconds(logits), trained.seconds(logits))
    torch.testing.assert_close(
        fresh.head.loss(logits, torch.zeros(3)), trained.head.loss(logits, torch.zeros(3))
    )


# --- end to end ------------------------------------------------------------------------------


def test_resnet8_lstm_gaussian_end_to_end() -> None:
    torch.manual_seed(0)
    net = create_model(
        "resnet8",
        "lstm",
        "gaussian",
        num_frames=3,
        backbone_args={"image_size": 32},
        fuser_args={"hidden_size": 8, "reduced_features": 8},
        head_args={"hidden_features": 16},
        target_mean=2.0,
    )
    clip = uint8_clip(2, 3, 3, 32, 32)
    prediction = net(clip)
    assert prediction.shape == (2, 2)
    loss = net.head.loss(prediction, torch.tensor([0.5, -1.0]))
    loss.backward()
    assert torch.isfinite(loss)
    assert net.backbone.conv1.weight.grad is not None
    assert all(p.grad is not None for p in net.fuser.parameters())
    seconds = net.seconds(prediction)
    assert seconds.shape == (2,)
    lo, hi = net.head.interval(prediction)
    assert (net.head.variance(prediction) > 0).all() and (lo < hi).all()


@pytest.mark.parametrize("fuser", ["concat", "conv3d"])
def test_resnet8_bins_end_to_end(fuser: str) -> None:
    torch.manual_seed(0)
    net = create_model(
        "resnet8",
        fuser,
        "bins",
        num_frames=3,
        backbone_args={"image_size": 32},
        fuser_args={"channels": 8} if fuser == "conv3d" else {"reduced_channels": 4},
        target_mean=2.0,
        head_args={"hidden_features": 16},
    )
    prediction = net(uint8_clip(2, 3, 3, 32, 32))
    assert prediction.shape == (2, 60)
    loss = net.head.loss(prediction, torch.tensor([3.0, -1.9]))  # ttc 5.0 s and 0.1 s
    loss.backward()
    assert torch.isfinite(loss) and net.backbone.conv1.weight.grad is not None
    seconds = net.seconds(prediction)
    assert seconds.shape == (2,)
    assert ((seconds >= 0.1 - 1e-5) & (seconds <= 6.0 + 1e-5)).all()
