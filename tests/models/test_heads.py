"""The heads: the paper's regression, ``gaussian``, ``bins`` and ``hazard`` losses by hand,
uncertainty, bins, the hazard's censored likelihood and readings, interval scores, the wired
mean.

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
from ttczoo.models.heads import BinsHead, GaussianHead, HazardHead, Head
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


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_gaussian_interval_in_half_precision(dtype: torch.dtype) -> None:
    head = GaussianHead(4)
    prediction = torch.tensor([[1.0, 0.0], [2.0, -1.0]])
    lo, hi = head.interval(prediction.to(dtype), 0.9)
    want_lo, want_hi = head.interval(prediction, 0.9)
    assert lo.dtype == hi.dtype == dtype
    torch.testing.assert_close(lo.float(), want_lo, atol=2e-2, rtol=1e-2)
    torch.testing.assert_close(hi.float(), want_hi, atol=2e-2, rtol=1e-2)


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


# --- hazard ----------------------------------------------------------------------------------


def logit(p: float) -> float:
    return math.log(p / (1 - p))


def hazard_logits(hazards: list[list[float]]) -> torch.Tensor:
    """Logits ``(B, K)`` whose sigmoids are ``hazards``, in float64 (exact enough to compare)."""
    return torch.tensor([[logit(h) for h in row] for row in hazards], dtype=torch.float64)


# h = (0.2, 0.5, 0.25, 0.5): P(T = k) = (0.2, 0.4, 0.1, 0.15), S_K = 0.15; given an event,
# q = (4, 8, 2, 3) / 17, cdf = (4, 12, 14, 17) / 17.
HAND_HAZARDS = [0.2, 0.5, 0.25, 0.5]
HAND_Q = [4 / 17, 8 / 17, 2 / 17, 3 / 17]


def test_hazard_builds_to_the_horizon_and_checks_its_arguments() -> None:
    head = HEADS.build("hazard", 4)
    assert isinstance(head, HazardHead) and head.num_outputs == head.num_steps == 60
    assert head.censored and head.has_event and head.has_variance
    assert not Head.censored and not Head.has_event
    assert not any(HEADS.get(n).censored or HEADS.get(n).has_event for n in ("bins", "gaussian"))
    torch.testing.assert_close(head.centres, torch.arange(1, 61, dtype=torch.float32) / 10)
    assert HEADS.build("hazard", 4, horizon_s=3.0).num_steps == 30
    assert HEADS.build("hazard", 4, num_steps=8, step_s=0.25).horizon_s == 2.0
    # The bins' rule, float noise included.
    every = torch.arange(1, 61, dtype=torch.float32) / 10
    torch.testing.assert_close(head.step_index(every), torch.arange(60))
    ttc = torch.tensor([0.30000001, 0.29999999, 0.15, 0.0, 7.0])
    torch.testing.assert_close(head.step_index(ttc), torch.tensor([2, 2, 1, 0, 59]))
    with pytest.raises(ValueError, match="num_steps >= 1"):
        HEADS.build("hazard", 4, num_steps=0)
    with pytest.raises(ValueError, match="num_steps >= 1"):
        HEADS.build("hazard", 4, horizon_s=0.04)
    with pytest.raises(ValueError, match="step_s > 0"):
        HEADS.build("hazard", 4, step_s=0.0)
    with pytest.raises(ValueError, match="point must be one of"):
        HEADS.build("hazard", 4, point="mode")


def test_hazard_loss_is_the_censored_likelihood_by_hand() -> None:
    mean = 0.25
    head = HEADS.build("hazard", 4, num_steps=4, target_mean=mean)
    hazards = [
        [0.1, 0.3, 0.6, 0.2],  # event at step 2 (0.2 s)
        [0.4, 0.2, 0.7, 0.9],  # event at the last step (0.4 s)
        [0.3, 0.1, 0.2, 0.4],  # event-free: labels cover the horizon
        [0.5, 0.6, 0.2, 0.3],  # censored after 2 steps (0.2 s of labels)
        [0.8, 0.7, 0.6, 0.5],  # censored at 0 steps: contributes nothing
        [0.2, 0.3, 0.4, 0.1],  # 9 s of labels: clamps to the horizon
        [0.6, 0.1, 0.3, 0.2],  # censored after 3 steps (0.2999 s: float noise, 3)
    ]
    h = hazards
    expected_ll = [
        math.log((1 - h[0][0]) * h[0][1]),
        math.log((1 - h[1][0]) * (1 - h[1][1]) * (1 - h[1][2]) * h[1][3]),
        math.log((1 - h[2][0]) * (1 - h[2][1]) * (1 - h[2][2]) * (1 - h[2][3])),
        math.log((1 - h[3][0]) * (1 - h[3][1])),
        0.0,
        math.log((1 - h[5][0]) * (1 - h[5][1]) * (1 - h[5][2]) * (1 - h[5][3])),
        math.log((1 - h[6][0]) * (1 - h[6][1]) * (1 - h[6][2])),
    ]
    nan = float("nan")
    target = torch.tensor([0.2, 0.4, nan, nan, nan, nan, nan], dtype=torch.float64) - mean
    observed = torch.tensor([nan, 0.1, 0.4, 0.2, 0.0, 9.0, 0.2999])  # read for NaN targets only
    loss = head.loss(hazard_logits(hazards), target, observed)
    assert loss.item() == pytest.approx(-sum(expected_ll) / len(expected_ll), rel=1e-12)
    # Events alone need no observed_s; the rows are averaged.
    events = head.loss(hazard_logits(hazards[:2]), target[:2])
    assert events.item() == pytest.approx(-sum(expected_ll[:2]) / 2, rel=1e-12)
    # Float32 logits and float32 noise in the centred targets score the same steps.
    loss32 = head.loss(hazard_logits(hazards).float(), target.float(), observed)
    assert loss32.item() == pytest.approx(loss.item(), rel=1e-5)


def test_hazard_loss_refuses_nan_targets_without_observed_seconds() -> None:
    head = HEADS.build("hazard", 4, num_steps=4)
    logits = torch.zeros(3, 4)
    target = torch.tensor([0.1, float("nan"), float("nan")])
    with pytest.raises(ValueError, match="2 of 3 targets are NaN.*observed_s"):
        head.loss(logits, target)
    with pytest.raises(ValueError, match="one observed_s per sample"):
        head.loss(logits, target, torch.ones(2))
    with pytest.raises(ValueError, match="observed_s is NaN"):
        head.loss(logits, target, torch.tensor([0.4, 0.4, float("nan")]))
    with pytest.raises(ValueError, match="one target per sample"):
        head.loss(logits, torch.zeros(2))


def test_hazard_loss_is_finite_with_gradients_for_extreme_logits() -> None:
    head = HEADS.build("hazard", 4, num_steps=6, target_mean=0.3)
    logits = torch.tensor(
        [[50.0] * 6, [-50.0] * 6, [50.0, -50.0] * 3, [-50.0, 50.0] * 3] * 2, requires_grad=True
    )
    nan = float("nan")
    target = torch.tensor([0.6, 0.1, 0.3, 0.2, nan, nan, nan, nan]) - 0.3
    observed = torch.tensor([0.0, 0.0, 0.0, 0.0, 0.6, 0.3, 0.6, 0.1])
    loss = head.loss(logits, target, observed)
    loss.backward()
    assert torch.isfinite(loss) and loss > 10  # these targets are very unlikely
    assert torch.isfinite(logits.grad).all() and logits.grad.abs().sum() > 0
    for reading in (head.seconds, head.variance, head.event_probability, head.restricted_mean_s):
        assert torch.isfinite(reading(logits)).all()
    assert torch.isfinite(head.conditional_probabilities(logits)).all()
    assert all(torch.isfinite(v).all() for v in head.interval(logits))


def test_hazard_distribution_by_hand() -> None:
    head = HEADS.build("hazard", 4, num_steps=4, step_s=0.5)
    prediction = hazard_logits([HAND_HAZARDS])
    pmf = head.probabilities(prediction)
    torch.testing.assert_close(pmf, torch.tensor([[0.2, 0.4, 0.1, 0.15]], dtype=torch.float64))
    torch.testing.assert_close(
        head.survival(prediction), torch.tensor([[0.8, 0.4, 0.3, 0.15]], dtype=torch.float64)
    )
    torch.testing.assert_close(
        pmf.sum(dim=1) + head.survival(prediction)[:, -1], torch.ones(1).double()
    )
    torch.testing.assert_close(head.event_probability(prediction), torch.tensor([0.85]).double())
    torch.testing.assert_close(
        head.conditional_probabilities(prediction), torch.tensor([HAND_Q], dtype=torch.float64)
    )
    # S_0 + S_1 + S_2 + S_3 = 1 + 0.8 + 0.4 + 0.3 steps of 0.5 s.
    torch.testing.assert_close(head.restricted_mean_s(prediction), torch.tensor([1.25]).double())
    # Median: the cdf reaches 0.5 at step 2 (12/17); mean 38/17 steps; E[k²] = 6 steps².
    torch.testing.assert_close(head.seconds(prediction), torch.tensor([1.0]).double())
    mean_head = HEADS.build("hazard", 4, num_steps=4, step_s=0.5, point="mean")
    torch.testing.assert_close(
        mean_head.seconds(prediction), torch.tensor([0.5 * 38 / 17]).double()
    )
    variance = 0.25 * (6 - (38 / 17) ** 2)
    torch.testing.assert_close(head.variance(prediction), torch.tensor([variance]).double())
    for level, steps in ((0.6, (1, 3)), (0.5, (2, 3)), (0.2, (2, 2)), (0.95, (1, 4))):
        lo, hi = head.interval(prediction, level=level)
        assert (lo.item(), hi.item()) == pytest.approx((0.5 * steps[0], 0.5 * steps[1])), level
    with pytest.raises(ValueError, match=r"level must be in \(0, 1\)"):
        head.interval(prediction, level=0.0)


@pytest.mark.parametrize("point", ["median", "mean"])
def test_hazard_readings_in_one_pass_read_the_conditional_distribution(point: str) -> None:
    head = HEADS.build("hazard", 4, point=point, target_mean=1.5)
    generator = torch.Generator().manual_seed(1)
    prediction = 2 * torch.randn(16, 60, generator=generator) - 3
    seconds, lo, hi, p_event = head.readings(prediction, 0.8)
    q = head.conditional_probabilities(prediction).double()
    centres = (torch.arange(60, dtype=torch.float64) + 1) * 0.1

    def quantile(row: int, p: float) -> float:  # the first step whose cdf reaches p
        return centres[int((q[row].cumsum(0) >= p - 1e-12).nonzero()[0])].item() - 1.5

    for row in range(16):
        want = quantile(row, 0.5) if point == "median" else (q[row] @ centres).item() - 1.5
        assert seconds[row].item() == pytest.approx(want, abs=1e-5)
        assert (lo[row].item(), hi[row].item()) == pytest.approx(
            (quantile(row, 0.1), quantile(row, 0.9)), abs=1e-5
        )
    torch.testing.assert_close(p_event, 1 - head.survival(prediction)[:, -1])
    assert head.readings(prediction)[1:3] == (None, None)
    with pytest.raises(ValueError, match=r"level must be in \(0, 1\)"):
        head.readings(prediction, 1.0)


def test_hazard_population_pmf_sums_with_survival_to_one() -> None:
    head = HEADS.build("hazard", 4)
    generator = torch.Generator().manual_seed(0)
    prediction = 3 * torch.randn(32, 60, generator=generator) - 3
    pmf, survival = head.probabilities(prediction), head.survival(prediction)
    torch.testing.assert_close(pmf.sum(dim=1) + survival[:, -1], torch.ones(32))
    torch.testing.assert_close(head.event_probability(prediction), 1 - survival[:, -1])
    torch.testing.assert_close(
        head.conditional_probabilities(prediction).sum(dim=1), torch.ones(32)
    )
    assert (head.restricted_mean_s(prediction) <= head.horizon_s + 1e-5).all()
    assert (head.restricted_mean_s(prediction) >= head.step_s - 1e-5).all()
    # Sooner hazards: a smaller restricted mean.
    assert (head.restricted_mean_s(prediction + 2) < head.restricted_mean_s(prediction)).all()


def test_hazard_readings_never_nan_when_no_event_is_likely() -> None:
    head = HEADS.build("hazard", 4, num_steps=4, target_mean=1.0)
    prediction = torch.tensor([[-200.0] * 4, [-float("inf")] * 4, [-200.0, -90.0, -200.0, -200.0]])
    q = head.conditional_probabilities(prediction)
    torch.testing.assert_close(q[:2], torch.full((2, 4), 0.25))  # equal hazards: uniform
    torch.testing.assert_close(q[2], torch.tensor([0.0, 1.0, 0.0, 0.0]))
    assert (head.event_probability(prediction) < 1e-30).all()
    torch.testing.assert_close(head.restricted_mean_s(prediction), torch.full((3,), 0.4))
    for reading in (head.seconds, head.variance):
        assert torch.isfinite(reading(prediction)).all()
    torch.testing.assert_close(head.seconds(prediction)[2], torch.tensor(0.2 - 1.0))


def test_hazard_one_step_reads_as_the_ttc_and_subtracts_the_mean() -> None:
    head = HEADS.build("hazard", 4, target_mean=2.5)
    # Hazard ~1 at one step: all the mass there.
    prediction = torch.full((3, 60), -30.0)
    prediction[0, 0] = prediction[1, 29] = prediction[2, 59] = 30.0
    seconds = head.seconds(prediction)
    torch.testing.assert_close(seconds, torch.tensor([0.1, 3.0, 6.0]) - 2.5)
    mean_head = HEADS.build("hazard", 4, target_mean=2.5, point="mean")
    torch.testing.assert_close(mean_head.seconds(prediction), seconds)
    lo, hi = head.interval(prediction)
    torch.testing.assert_close(lo, seconds)
    torch.testing.assert_close(hi, seconds)
    torch.testing.assert_close(head.variance(prediction), torch.zeros(3), atol=1e-6, rtol=0)
    torch.testing.assert_close(head.event_probability(prediction), torch.ones(3))
    torch.testing.assert_close(head.restricted_mean_s(prediction), torch.tensor([0.1, 3.0, 6.0]))


def test_hazard_training_moves_towards_its_data() -> None:
    """A free hazard per step fitted by the censored likelihood recovers the empirical hazards."""
    head = HEADS.build("hazard", 4, num_steps=3, step_s=1.0)
    logits = torch.zeros(1, 3, requires_grad=True)
    nan = float("nan")
    # 10 windows: 2 events at step 1, 4 at step 2 of the 8 left, none at step 3, 4 event-free.
    target = torch.tensor([1.0] * 2 + [2.0] * 2 + [nan] * 6)
    observed = torch.tensor([0.0] * 4 + [3.0] * 4 + [1.0] * 2)  # 2 censored after step 1
    # Hazards: step 1: 2 / 10; step 2: 2 / 6 (at risk: 10 - 2 - 2 censored); step 3: 0 / 4.
    optimiser = torch.optim.LBFGS([logits], max_iter=200, tolerance_grad=1e-10)

    def closure():
        optimiser.zero_grad()
        loss = head.loss(logits.expand(10, 3), target, observed)
        loss.backward()
        return loss

    optimiser.step(closure)
    hazards = logits.detach().sigmoid()[0]
    torch.testing.assert_close(hazards[:2], torch.tensor([0.2, 1 / 3]), atol=1e-3, rtol=0)
    assert hazards[2] < 0.01


# --- interval scores -------------------------------------------------------------------------


def inside(head: Head, prediction: torch.Tensor, target: torch.Tensor, level: float, tol: float):
    lo, hi = head.interval(prediction, level=level)
    return bool(((lo - tol <= target) & (target <= hi + tol)).all())


def check_interval_score_is_the_smallest_level(head, prediction, target, tol: float) -> int:
    """Each score's interval holds its target just above the score and not 1e-3 below it."""
    score = head.interval_score(prediction, target)
    assert score.shape == target.shape and ((score >= 0) & (score <= 1)).all()
    checked = 0
    for i, s in enumerate(score.tolist()):
        row, t = prediction[i : i + 1], target[i : i + 1]
        if s < 1 - 1e-5:
            assert inside(head, row, t, s + 1e-6, tol), (i, s)
        if s > 1e-3:
            assert not inside(head, row, t, s - 1e-3, tol), (i, s)
            checked += 1
    return checked


def test_gaussian_interval_score() -> None:
    head = HEADS.build("gaussian", 4)
    prediction = torch.tensor([[0.0, 0.0], [1.0, math.log(4.0)], [-1.0, math.log(0.25)]])
    target = torch.tensor([1.0, -1.0, -1.0])
    expected = [math.erf(1 / math.sqrt(2)), math.erf(1 / math.sqrt(2)), 0.0]
    torch.testing.assert_close(head.interval_score(prediction, target), torch.tensor(expected))
    generator = torch.Generator().manual_seed(0)
    prediction = torch.stack(
        (torch.randn(64, generator=generator), torch.randn(64, generator=generator)), dim=1
    ).double()
    target = 2 * torch.randn(64, generator=generator).double()
    assert check_interval_score_is_the_smallest_level(head, prediction, target, tol=0.0) > 30


def test_bins_interval_score_by_hand_and_as_the_smallest_level() -> None:
    head = HEADS.build("bins", 4, num_bins=4, bin_width_s=0.5, target_mean=1.0)
    # cdf = (4, 12, 14, 17) / 17: bin 1 9/17 (the lower end), bin 2 0, bin 3 7/17 and bin 4
    # 11/17 (the upper end).
    prediction = torch.tensor([HAND_Q] * 5, dtype=torch.float64).log()
    target = torch.tensor([0.5, 1.0, 1.5, 2.0, float("nan")], dtype=torch.float64) - 1.0
    score = head.interval_score(prediction, target)
    torch.testing.assert_close(score[:4], torch.tensor([9, 0, 7, 11], dtype=torch.float64) / 17)
    assert score[4].isnan()
    assert inside(head, prediction[:1], target[:1], 9 / 17, 0.0)  # the lower end: inclusive
    assert not inside(head, prediction[2:3], target[2:3], 7 / 17, 0.0)  # the upper: strict
    generator = torch.Generator().manual_seed(0)
    head = HEADS.build("bins", 4, target_mean=2.3)
    prediction = 2 * torch.randn(96, 60, generator=generator)
    target = torch.randint(1, 61, (96,), generator=generator) / 10 - 2.3
    assert check_interval_score_is_the_smallest_level(head, prediction, target, tol=0.05) > 60


def test_hazard_interval_score_by_hand_and_as_the_smallest_level() -> None:
    head = HEADS.build("hazard", 4, num_steps=4, step_s=0.5, target_mean=1.0)
    prediction = hazard_logits([HAND_HAZARDS] * 4)
    target = torch.tensor([0.5, 1.0, 1.5, 2.0], dtype=torch.float64) - 1.0
    score = head.interval_score(prediction, target)
    torch.testing.assert_close(score, torch.tensor([9, 0, 7, 11], dtype=torch.float64) / 17)
    assert head.interval_score(prediction[:1], torch.tensor([float("nan")])).isnan().all()
    generator = torch.Generator().manual_seed(0)
    head = HEADS.build("hazard", 4, target_mean=2.3)
    prediction = 2 * torch.randn(96, 60, generator=generator) - 3
    target = torch.randint(1, 61, (96,), generator=generator) / 10 - 2.3
    assert check_interval_score_is_the_smallest_level(head, prediction, target, tol=0.05) > 60


def test_heads_without_variance_or_event_refuse_the_readings() -> None:
    head = HEADS.build("regression", 4)
    prediction = torch.zeros(2, 1)
    with pytest.raises(NotImplementedError, match="has_variance is False"):
        head.interval_score(prediction, torch.zeros(2))
    for name in ("regression", "gaussian", "bins"):
        head = HEADS.build(name, 4).eval()
        with pytest.raises(NotImplementedError, match="has_event is False.*'hazard'"):
            head.event_probability(head(torch.zeros(2, 4)))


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


def hazard_net(target_mean: float, seed: int = 0, **kwargs):
    torch.manual_seed(seed)
    return create_model(
        "resnet8",
        "pool",
        "hazard",
        num_frames=1,
        backbone_args={"image_size": 32},
        target_mean=target_mean,
        head_args={"hidden_features": 16},
        **kwargs,
    ).eval()


def test_create_model_wires_the_mean_and_horizon_into_hazard() -> None:
    net = hazard_net(2.5)
    assert isinstance(net.head, HazardHead) and net.head.num_steps == 60
    assert net.head.target_mean.item() == 2.5 == net.target_mean.item()
    assert hazard_net(2.5, horizon_s=3.0).head.num_steps == 30
    prediction = torch.full((2, 60), -30.0)
    prediction[0, 29] = prediction[1, 4] = 30.0  # 3.0 s and 0.5 s
    torch.testing.assert_close(net.head.seconds(prediction), torch.tensor([0.5, -2.0]))
    torch.testing.assert_close(net.seconds(prediction), torch.tensor([3.0, 0.5]))
    net.set_target_mean(1.0)
    assert net.head.target_mean.item() == 1.0 == net.target_mean.item()
    torch.testing.assert_close(net.head.seconds(prediction), torch.tensor([2.0, -0.5]))
    torch.testing.assert_close(net.seconds(prediction), torch.tensor([3.0, 0.5]))
    with pytest.raises(TypeError, match="head 'hazard': 'target_mean' are wired"):
        create_model("resnet8", "pool", "hazard", num_frames=1, head_args={"target_mean": 1.0})


def test_hazard_state_dict_round_trip() -> None:
    trained = hazard_net(2.5, seed=0)
    fresh = hazard_net(1.0, seed=1)
    state = trained.state_dict()
    assert state["head.target_mean"].item() == 2.5 and "head.centres" not in state
    assert {k for k in state if k.startswith("head.")} == {
        "head.target_mean",
        "head.layers.1.weight",
        "head.layers.1.bias",
        "head.layers.4.weight",
        "head.layers.4.bias",
    }
    fresh.load_state_dict(state)
    assert fresh.target_mean.item() == fresh.head.target_mean.item() == 2.5
    clip = uint8_clip(3, 1, 3, 32, 32)
    torch.testing.assert_close(fresh.predict_seconds(clip), trained.predict_seconds(clip))
    logits = torch.randn(3, 60)
    target = torch.tensor([0.5, float("nan"), -2.0])
    observed = torch.tensor([6.0, 4.0, 6.0])
    torch.testing.assert_close(
        fresh.head.loss(logits, target, observed), trained.head.loss(logits, target, observed)
    )
