"""ttczoo/event_metrics.py: detection, false-alarm episodes, c-index and conformal levels."""

import math

import numpy as np
import pytest
import torch

from ttczoo.event_metrics import (
    ConcordanceIndex,
    EventDetection,
    IntervalScores,
    choose_threshold,
    concordance_index,
    conformal_level,
    format_event_table,
)

NAN = float("nan")


def _windows(p, ttc, observed, recording=None, end_frame=None):
    n = len(p)
    recording = list(range(n)) if recording is None else recording
    end_frame = [0] * n if end_frame is None else end_frame
    return (
        torch.tensor(p, dtype=torch.float32),
        torch.tensor(ttc, dtype=torch.float32),
        torch.tensor(observed, dtype=torch.float32),
        torch.tensor(recording, dtype=torch.int64),
        torch.tensor(end_frame, dtype=torch.int64),
    )


def test_auroc_and_ap_match_a_hand_computation_and_censored_windows_are_left_out():
    # events at .9 .6 .4; event-free at .7 .3 .2; one censored window at .95 (as a negative it
    # would change both scores, so it must be left out)
    p = [0.9, 0.6, 0.4, 0.7, 0.3, 0.2, 0.95]
    ttc = [1.0, 3.0, 5.9, NAN, NAN, NAN, NAN]
    obs = [6.0, 6.0, 6.0, 6.0, 6.0, 6.0, 2.5]
    metric = EventDetection(threshold=0.5)
    metric.update(*_windows(p, ttc, obs))
    out = metric.compute()
    assert out["positives"] == 3 and out["negatives"] == 3 and out["censored"] == 1
    assert out["auroc"] == pytest.approx(7 / 9)  # 3 + 2 + 2 of 9 pairs ranked right
    assert out["average_precision"] == pytest.approx((1 + 2 / 3 + 3 / 4) / 3)
    assert out["recall"] == pytest.approx(2 / 3) and out["precision"] == pytest.approx(2 / 3)
    assert out["false_alarm_window_fraction"] == pytest.approx(1 / 3)
    assert math.isnan(out["target_recall"])  # the threshold was given


def test_ties_between_classes_count_half_in_auroc_and_group_in_ap():
    metric = EventDetection()
    metric.update(*_windows([0.8, 0.5, 0.5, 0.1], [2.0, 2.0, NAN, NAN], [6.0] * 4))
    out = metric.compute()
    assert out["auroc"] == pytest.approx(3.5 / 4)
    assert out["average_precision"] == pytest.approx(0.5 * 1 + 0.5 * 2 / 3)


def test_a_missing_class_gives_nan_not_a_crash():
    only_pos = EventDetection()
    only_pos.update(*_windows([0.9, 0.2], [1.0, 2.0], [6.0, 6.0]))
    out = only_pos.compute()
    assert math.isnan(out["auroc"]) and math.isnan(out["average_precision"])
    assert out["recall"] == 1.0 and out["threshold"] == pytest.approx(0.2)
    assert math.isnan(out["false_alarms_per_min"])  # no event-free video
    only_neg = EventDetection()
    only_neg.update(*_windows([0.9, 0.2, 0.5], [NAN] * 3, [6.0, 6.0, 1.0]))
    out = only_neg.compute()
    assert math.isnan(out["auroc"]) and math.isnan(out["threshold"])
    assert out["negatives"] == 2 and out["censored"] == 1
    empty = EventDetection().compute()
    assert empty["positives"] == 0 and math.isnan(empty["auroc"])


def test_an_event_beyond_the_horizon_is_not_a_positive():
    metric = EventDetection(horizon_s=3.0)
    metric.update(*_windows([0.9, 0.8, 0.1], [2.0, 4.0, 4.0], [3.0, 6.0, 2.0]))
    out = metric.compute()
    assert out["positives"] == 1 and out["negatives"] == 1 and out["censored"] == 1


def test_choose_threshold_reaches_the_target_recall_with_ties():
    p = torch.tensor([0.9, 0.8, 0.8, 0.3, 0.99])
    pos = torch.tensor([True, True, True, True, False])  # the negative's score is ignored
    assert choose_threshold(p, pos, 0.5) == pytest.approx(0.8)  # k=2 -> 2nd largest, 3 caught
    assert choose_threshold(p, pos, 0.75) == pytest.approx(0.8)
    assert choose_threshold(p, pos, 0.76) == pytest.approx(0.3)
    assert choose_threshold(p, pos, 1.0) == pytest.approx(0.3)
    assert choose_threshold(p, pos, 0.2) == pytest.approx(0.9)
    assert math.isnan(choose_threshold(p, torch.zeros(5, dtype=torch.bool), 0.9))
    with pytest.raises(ValueError):
        choose_threshold(p, pos, 0.0)
    # 19 of 20 is exactly 95%: the 19th largest, not the 20th (0.95 * 20 rounds above 19)
    p20 = torch.arange(20, 0, -1, dtype=torch.float32) / 20
    assert choose_threshold(p20, torch.ones(20, dtype=torch.bool), 0.95) == pytest.approx(0.1)


def test_choose_threshold_is_the_largest_that_keeps_the_recall():
    gen = torch.Generator().manual_seed(0)
    for _ in range(20):
        p = torch.round(torch.rand(200, generator=gen) * 20) / 20  # many ties
        pos = torch.rand(200, generator=gen) < 0.4
        for target in (0.05, 0.5, 0.9, 0.95, 0.999, 1.0):
            thr = choose_threshold(p, pos, target)
            recall = float((p[pos] >= thr).double().mean())
            assert recall >= target
            above = p[pos][p[pos] > thr]
            if above.numel():  # the next larger score would miss the target
                assert float((p[pos] >= above.min()).double().mean()) < target


def test_the_chosen_threshold_is_used_at_compute():
    metric = EventDetection(target_recall=0.75)
    p = [0.9, 0.8, 0.6, 0.2, 0.85, 0.7, 0.1]
    metric.update(*_windows(p, [1, 1, 1, 1, NAN, NAN, NAN], [6.0] * 7))
    out = metric.compute()
    assert out["threshold"] == pytest.approx(0.6) and out["target_recall"] == 0.75
    assert out["recall"] == pytest.approx(0.75) and out["precision"] == pytest.approx(3 / 5)
    assert out["false_alarm_window_fraction"] == pytest.approx(2 / 3)


def test_false_alarm_episodes_with_a_window_step_of_2_across_recordings():
    # recording 0, end frames 10..20 step 2; recording 1 starts at 22 (adjacent only in frames)
    frames = [10, 12, 14, 16, 18, 20, 22, 24]
    recs = [0, 0, 0, 0, 0, 0, 1, 1]
    p = [0.9, 0.9, 0.1, 0.9, 0.9, 0.9, 0.9, 0.9]
    ttc = [NAN, NAN, NAN, NAN, 2.0, NAN, NAN, NAN]  # the event window at 18 splits 16 and 20
    metric = EventDetection(threshold=0.5)
    metric.update(*_windows(p, ttc, [6.0] * 8, recs, frames))
    out = metric.compute()
    assert out["window_step"] == 2
    # episodes: {10,12}, {16}, {20}, {22,24}
    assert out["false_alarms"] == 4
    minutes = 7 * 2 / 10 / 60  # 7 event-free windows, each a step of 2 frames at 10 fps
    assert out["false_alarms_per_min"] == pytest.approx(4 / minutes)
    assert out["false_alarm_window_fraction"] == pytest.approx(6 / 7)


def test_false_alarm_episodes_with_a_window_step_of_1_and_a_gap():
    frames = [0, 1, 2, 3, 4, 6, 7, 8, 9, 10]  # frame 5 is missing: 4 and 6 are not consecutive
    p = [0.1, 0.1, 0.1, 0.9, 0.9, 0.9, 0.1, 0.9, 0.9, 0.1]
    # shuffled order and batches must not matter
    perm = [7, 2, 9, 0, 5, 3, 8, 1, 6, 4]
    metric = EventDetection(threshold=0.5, fps=10.0)
    cols = _windows(p, [NAN] * 10, [6.0] * 10, [5] * 10, frames)
    cols = [c[perm] for c in cols]
    metric.update(*[c[:4] for c in cols])
    metric.update(*[c[4:] for c in cols])
    out = metric.compute()
    assert out["window_step"] == 1
    assert out["false_alarms"] == 3  # {3,4}, {6}, {8,9}
    assert out["false_alarms_per_min"] == pytest.approx(3 / (10 / 10 / 60))


def test_window_step_is_one_without_neighbours_and_a_censored_window_splits_episodes():
    metric = EventDetection(threshold=0.5)
    metric.update(*_windows([0.9, 0.9], [NAN, NAN], [6.0, 6.0], [0, 1], [100, 100]))
    out = metric.compute()
    assert out["window_step"] == 1 and out["false_alarms"] == 2
    metric = EventDetection(threshold=0.5)
    metric.update(*_windows([0.9, 0.9, 0.9], [NAN] * 3, [6.0, 3.0, 6.0], [0] * 3, [0, 1, 2]))
    assert metric.compute()["false_alarms"] == 2


def test_repeated_windows_count_once():
    cols = _windows([0.9, 0.2, 0.7], [1.0, NAN, NAN], [6.0] * 3, [0, 0, 0], [0, 1, 2])
    once, twice = EventDetection(threshold=0.5), EventDetection(threshold=0.5)
    once.update(*cols)
    twice.update(*cols)
    twice.update(*[c[:2] for c in cols])  # like DistributedSampler padding
    assert once.compute() == pytest.approx(twice.compute(), nan_ok=True)
    assert twice.compute()["negatives"] == 2


def _random_windows(n, seed):
    gen = torch.Generator().manual_seed(seed)
    p = torch.rand(n, generator=gen)
    kind = torch.randint(0, 3, (n,), generator=gen)  # event, event-free, censored
    ttc = torch.where(kind == 0, torch.randint(1, 61, (n,), generator=gen) / 10, NAN)
    obs = torch.where(kind == 2, torch.randint(1, 60, (n,), generator=gen) / 10, 6.0)
    p = torch.where(kind == 0, (p + 0.3).clamp(max=1), p)
    rec = torch.randint(0, 4, (n,), generator=gen)
    frame = torch.randperm(n, generator=gen) * 2
    return p, ttc, obs, rec, frame


def test_states_merge_like_ddp():
    cols = _random_windows(300, seed=1)
    a, b, both = EventDetection(), EventDetection(), EventDetection()
    a.update(*[c[:120] for c in cols])
    b.update(*[c[120:] for c in cols])
    both.update(*cols)
    a.merge_state(b)
    expected = both.compute()
    assert expected["positives"] > 0 and expected["negatives"] > 0
    assert a.compute() == pytest.approx(expected, nan_ok=True)
    # after a DDP sync a list state is one gathered tensor: compute must take that too
    for name in ("p_event", "ttc_s", "observed_s", "recording", "end_frame"):
        setattr(both, name, torch.cat(getattr(both, name)))
    assert both.compute() == pytest.approx(expected, nan_ok=True)


def _brute_c_index(risk, time, event):
    num = den = 0.0
    n = len(risk)
    for i in range(n):
        if not event[i]:
            continue
        for j in range(n):
            if time[i] < time[j] or (time[i] == time[j] and not event[j]):
                den += 1
                num += 1.0 if risk[i] < risk[j] else 0.5 if risk[i] == risk[j] else 0.0
    return num / den if den else NAN


@pytest.mark.parametrize("seed", range(6))
def test_c_index_matches_brute_force_with_ties_and_censoring(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 150))
    time = rng.integers(1, 15, n) / 10  # few values: many ties in time
    risk = rng.integers(0, 8, n) / 4 if seed % 2 else rng.random(n)  # ties in risk or none
    event = rng.random(n) < 0.5
    expected = _brute_c_index(risk, time, event)
    got = concordance_index(torch.tensor(risk), torch.tensor(time), torch.tensor(event))
    assert got == pytest.approx(expected, nan_ok=True)
    metric = ConcordanceIndex()
    half = n // 2
    metric.update(torch.tensor(risk[:half]), torch.tensor(time[:half]), torch.tensor(event[:half]))
    other = ConcordanceIndex()
    other.update(torch.tensor(risk[half:]), torch.tensor(time[half:]), torch.tensor(event[half:]))
    metric.merge_state(other)
    assert metric.compute() == pytest.approx(expected, nan_ok=True)


def test_c_index_hand_values_and_edge_cases():
    # perfect, reversed, all tied in risk
    time, event = torch.tensor([1.0, 2.0, 3.0]), torch.tensor([True, True, False])
    assert concordance_index(torch.tensor([1.0, 2.0, 3.0]), time, event) == 1.0
    assert concordance_index(torch.tensor([3.0, 2.0, 1.0]), time, event) == 0.0
    assert concordance_index(torch.ones(3), time, event) == 0.5
    # an event and a censoring at the same time are comparable; two events are not
    t = torch.tensor([2.0, 2.0])
    assert concordance_index(torch.tensor([1.0, 5.0]), t, torch.tensor([True, False])) == 1.0
    assert math.isnan(concordance_index(torch.tensor([1.0, 5.0]), t, torch.tensor([True, True])))
    # times equal up to float noise tie; 0.1 * 3 != 0.3 in float
    t = torch.tensor([0.1 * 3, 0.3], dtype=torch.float64)
    assert concordance_index(torch.tensor([5.0, 1.0]), t, torch.tensor([True, False])) == 0.0
    # all censored, empty
    assert math.isnan(concordance_index(torch.rand(5), torch.rand(5), torch.zeros(5, dtype=bool)))
    assert math.isnan(ConcordanceIndex().compute())


def test_c_index_is_fast_on_a_test_set_of_170k_windows():
    import time as clock

    rng = np.random.default_rng(0)
    n = 170_000
    time = rng.random(n) * 6  # all distinct: the worst case for grouping by time
    event = rng.random(n) < 0.3
    risk = time + rng.normal(0, 1, n)
    start = clock.perf_counter()
    c = concordance_index(torch.tensor(risk), torch.tensor(time), torch.tensor(event))
    assert clock.perf_counter() - start < 120  # O(n²) would take hours; a busy CPU is slow
    assert 0.7 < c < 0.95
    sub = slice(0, 400)
    assert concordance_index(
        torch.tensor(risk[sub]), torch.tensor(time[sub]), torch.tensor(event[sub])
    ) == pytest.approx(_brute_c_index(risk[sub], time[sub], event[sub]))


def test_conformal_level_on_hand_examples():
    nine = torch.tensor([0.5, 0.1, 0.9, 0.3, 0.7, 0.2, 0.8, 0.4, 0.6])
    assert conformal_level(nine, 0.9) == pytest.approx(0.9)  # rank ceil(10 * 0.9) = 9
    assert conformal_level(nine[:8], 0.9) == 1.0  # rank ceil(8.1) = 9 > 8
    assert conformal_level(nine, 0.5) == pytest.approx(0.5)  # rank 5
    nineteen = torch.arange(1, 20, dtype=torch.float64) / 20
    assert conformal_level(nineteen, 0.9) == pytest.approx(18 / 20)  # rank 18
    for bad in (0.0, 1.0, 1.5):
        with pytest.raises(ValueError):
            conformal_level(nine, bad)
    with pytest.raises(ValueError):
        conformal_level(torch.zeros(0), 0.9)


def test_interval_scores_coverage_and_calibration():
    metric = IntervalScores(level=0.9, calibrated_level=0.95)
    metric.update(torch.tensor([0.1, 0.5, 0.9]))
    metric.update(torch.tensor([0.95, 1.0]))
    out = metric.compute()
    assert out["coverage"] == pytest.approx(3 / 5)  # 0.9 itself is covered
    assert out["calibrated_level"] == 1.0  # rank ceil(6 * 0.9) = 6 > 5
    assert out["coverage_calibrated"] == pytest.approx(4 / 5) and out["count"] == 5
    other = IntervalScores(level=0.5)
    other.update(torch.tensor([0.1, 0.5, 0.9]))
    merged = IntervalScores(level=0.5)
    merged.merge_state(other)
    assert merged.compute() == pytest.approx(
        {"level": 0.5, "count": 3, "coverage": 2 / 3, "calibrated_level": 0.5}
    )
    assert "coverage_calibrated" not in merged.compute()
    assert math.isnan(IntervalScores().compute()["coverage"])


def test_event_table_prints_what_it_is_given():
    results = {
        "auroc": 0.9731,
        "average_precision": 0.9612,
        "positives": 1234.0,
        "negatives": 2345.0,
        "threshold": 0.314,
        "recall": 0.948,
        "precision": 0.88,
        "false_alarms_per_min": 0.621,
        "target_recall": NAN,
        "c_index": 0.8123,
        "interval_level": 0.9,
        "interval_coverage": 0.861,
        "interval_calibrated_level": 0.934,
        "interval_coverage_calibrated": 0.902,
    }
    text = format_event_table(results, threshold_note="chosen on validation for 95% recall")
    lines = text.splitlines()
    assert lines[0] == (
        "near-collision detection (P(event within 6 s)): AUROC 0.973, AP 0.961"
        " on 1234 event / 2345 event-free windows"
    )
    assert lines[1] == (
        "at threshold 0.31 (chosen on validation for 95% recall): recall 94.8%,"
        " precision 88.0%, 0.62 false alarms per minute of event-free video"
    )
    assert lines[2] == "concordance index 0.812"
    assert "86.1% before" in lines[3] and "90.2% after" in lines[3] and "0.934" in lines[3]
    assert format_event_table({"c_index": 0.5}) == "concordance index 0.500"
    assert format_event_table({}) == ""
    chosen_here = format_event_table({"threshold": 0.5, "target_recall": 0.95, "auroc": NAN})
    assert "(chosen for 95% recall)" in chosen_here and "AUROC n/a" in chosen_here


def test_event_table_from_the_metrics_themselves():
    det = EventDetection()
    det.update(*_random_windows(200, seed=3))
    text = format_event_table(det.compute())
    assert "AUROC" in text and "false alarms per minute" in text and "95% recall" in text
