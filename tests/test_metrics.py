"""ttczoo/metrics.py: MAE by horizon bucket (the paper's Table III), exact under DDP."""

import math

import numpy as np
import pytest
import torch

from ttczoo.metrics import HorizonMAE, format_bucket_table, whole_second_edges


def test_overall_and_bucket_mae_match_a_hand_computation():
    target = torch.tensor([0.5, 0.9, 1.0, 2.5, 6.0, 5.5])
    pred = torch.tensor([1.0, 0.9, 2.0, 2.0, 4.0, 5.0])
    metric = HorizonMAE()
    metric.update(pred[:3], target[:3])
    metric.update(pred[3:], target[3:])
    out = metric.compute()
    err = np.abs(pred.numpy() - target.numpy())  # .5 0 1 .5 2 .5
    assert out["mae"] == pytest.approx(err.mean())
    assert out["std"] == pytest.approx(err.std())
    assert out["count"] == 6
    assert out["mae_0-1"] == pytest.approx(0.25) and out["count_0-1"] == 2
    assert out["mae_1-2"] == pytest.approx(1.0) and out["count_1-2"] == 1  # 1.0 opens [1,2)
    assert out["mae_2-3"] == pytest.approx(0.5)
    assert (
        out["mae_5-6"] == pytest.approx(1.25) and out["count_5-6"] == 2
    )  # 6.0 is in the closed last
    assert math.isnan(out["mae_3-4"]) and out["count_3-4"] == 0


def test_nan_targets_are_skipped_and_custom_edges_work():
    metric = HorizonMAE(edges=[0, 3, 6])
    metric.update(torch.tensor([1.0, 2.0, 4.0]), torch.tensor([1.5, float("nan"), 3.0]))
    out = metric.compute()
    assert out["count"] == 2 and out["mae"] == pytest.approx(0.75)
    assert out["mae_0-3"] == pytest.approx(0.5) and out["mae_3-6"] == pytest.approx(1.0)


def test_reset_and_empty_is_nan_not_zero():
    metric = HorizonMAE()
    assert math.isnan(metric.compute()["mae"])
    metric.update(torch.ones(3), torch.zeros(3))
    metric.reset()
    assert metric.compute()["count"] == 0


def test_state_is_sum_reduced_so_two_workers_merge_exactly():
    a, b, both = HorizonMAE(), HorizonMAE(), HorizonMAE()
    pa, ta = torch.rand(50) * 6, torch.rand(50) * 6
    pb, tb = torch.rand(30) * 6, torch.rand(30) * 6
    a.update(pa, ta)
    b.update(pb, tb)
    both.update(torch.cat([pa, pb]), torch.cat([ta, tb]))
    a.merge_state(b)
    for key, value in both.compute().items():
        assert a.compute()[key] == pytest.approx(value, nan_ok=True)


def test_table_lists_every_bucket_and_the_baseline():
    metric = HorizonMAE()
    metric.update(torch.tensor([1.0, 3.0]), torch.tensor([0.5, 3.5]))
    results = metric.compute()
    text = format_bucket_table(results, metric.edges, baseline=results)
    assert "0-1" in text and "5-6" in text and "model / baseline = 1.00" in text


def test_bad_edges_fail():
    with pytest.raises(ValueError):
        HorizonMAE(edges=[0, 2, 1])


def test_whole_second_edges_follow_the_horizon():
    assert whole_second_edges(6.0) == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]  # the paper's
    assert whole_second_edges(5.0)[-1] == 5.0
    assert whole_second_edges(2.5) == [0.0, 1.0, 2.0, 3.0]  # the last bucket holds the horizon
    assert list(HorizonMAE(whole_second_edges(6.0)).edges) == list(HorizonMAE().edges)
