"""The window index: targets from labels, windows with their history, the target histogram."""

import numpy as np
import pytest

from ttczoo.data.windows import WindowIndex, build_windows, ttc_targets


def labels_with(num: int, positives: list[int]) -> np.ndarray:
    labels = np.zeros(num, dtype=np.uint8)
    labels[positives] = 1
    return labels


def test_positive_at_next_frame_is_a_tenth_of_a_second():
    ttc = ttc_targets(labels_with(100, [11]))
    assert ttc[10] == pytest.approx(0.1)


def test_positive_at_the_horizon_is_six_seconds_and_one_past_is_none():
    labels = labels_with(200, [100])
    ttc = ttc_targets(labels, horizon_s=6.0, fps=10.0)
    assert ttc[40] == pytest.approx(6.0)  # label[40 + 60]
    assert np.isnan(ttc[39])  # 61 frames ahead: outside the horizon


def test_no_positive_means_no_target():
    assert np.isnan(ttc_targets(np.zeros(50, dtype=np.uint8))).all()


def test_several_positives_take_the_first_and_the_current_frame_does_not_count():
    labels = labels_with(100, [20, 21, 30, 50])
    ttc = ttc_targets(labels)
    assert ttc[10] == pytest.approx(1.0)
    assert ttc[20] == pytest.approx(0.1)  # label[20] itself is positive; the next one is 21
    assert ttc[21] == pytest.approx(0.9)  # next positive after 21 is 30
    assert ttc[30] == pytest.approx(2.0)
    assert np.isnan(ttc[50])


def test_horizon_and_fps_are_parameters():
    labels = labels_with(100, [40])
    assert ttc_targets(labels, horizon_s=2.0, fps=5.0)[30] == pytest.approx(2.0)
    assert np.isnan(ttc_targets(labels, horizon_s=2.0, fps=5.0)[29])


def test_windows_need_full_history_and_keep_only_targets():
    labels = labels_with(30, [20])
    index = build_windows([labels], num_frames=6, frame_stride=2)
    assert index.end_frame.min() >= 10  # (6 - 1) * 2 frames of history
    assert (index.end_frame < 20).all()
    np.testing.assert_allclose(index.ttc_s, (20 - index.end_frame) / 10)
    np.testing.assert_array_equal(index.frame_numbers(0), index.end_frame[0] + np.arange(-10, 1, 2))


def test_windows_without_targets_on_request_and_across_recordings():
    a, b = labels_with(20, [15]), np.zeros(20, dtype=np.uint8)
    every = build_windows([a, b], num_frames=3, with_targets_only=False)
    assert len(every) == 2 * 18
    assert np.isnan(every.ttc_s[every.recording == 1]).all()
    kept = build_windows([a, b], num_frames=3)
    assert set(kept.recording.tolist()) == {0}


def test_histogram_closes_the_last_bucket():
    labels = labels_with(200, [100])
    index = build_windows([labels], num_frames=1)
    counts = [c for _, _, c in index.histogram()]
    assert sum(counts) == 60
    assert counts == [9, 10, 10, 10, 10, 11]  # 0.1..0.9, 1.0..1.9, …, 5.0..6.0


def _index(ttc) -> WindowIndex:
    ttc = np.asarray(ttc, dtype=np.float32)
    n = len(ttc)
    return WindowIndex(np.zeros(n, np.int64), np.arange(n, dtype=np.int64), ttc, 1, 1)


def test_histogram_buckets_are_half_open_but_the_last_is_closed():
    index = _index([0.0, 0.5, 1.0, 1.0, 2.0, 2.9, 3.0, np.nan, 3.5, -0.1])
    # [0, 1) [1, 2) [2, 3]: an edge value goes up, the top edge stays in, outside is left out
    assert index.histogram([0, 1, 2, 3]) == [(0.0, 1.0, 2), (1.0, 2.0, 2), (2.0, 3.0, 3)]
    assert index.histogram(np.array([0.0, 0.5, 3.5])) == [(0.0, 0.5, 1), (0.5, 3.5, 7)]


def test_histogram_of_float32_targets_at_tenths():
    """Targets are float32 tenths of a second: 0.3 s lands in [0.3, ...), never below it."""
    index = _index(np.arange(1, 61) / 10)
    counts = [c for _, _, c in index.histogram([0, 0.3, 1, 6])]
    assert counts == [2, 7, 51]  # 0.1 0.2 | 0.3 … 0.9 | 1.0 … 6.0


def test_histogram_of_no_targets_is_all_zeros():
    assert _index([]).histogram() == [(float(k), float(k + 1), 0) for k in range(6)]
    assert _index([np.nan, np.nan]).histogram([0, 6]) == [(0.0, 6.0, 0)]


def test_subset_keeps_the_frame_rule():
    index = build_windows([labels_with(30, [20])], num_frames=2, frame_stride=3)
    part = index.subset(index.end_frame % 2 == 0)
    assert len(part) == int((index.end_frame % 2 == 0).sum()) and (part.end_frame % 2 == 0).all()
    assert (part.num_frames, part.frame_stride) == (2, 3)


def test_window_step_takes_every_kth_end_frame():
    every = build_windows([labels_with(40, [30])], num_frames=3, with_targets_only=False)
    third = build_windows(
        [labels_with(40, [30])], num_frames=3, window_step=3, with_targets_only=False
    )
    assert third.end_frame.tolist() == every.end_frame[::3].tolist() == list(range(2, 40, 3))


@pytest.mark.parametrize("bad", [{"num_frames": 0}, {"frame_stride": 0}, {"window_step": 0}])
def test_bad_parameters_fail(bad):
    with pytest.raises(ValueError, match="must be >= 1"):
        build_windows([np.zeros(5)], **bad)
    with pytest.raises(ValueError, match="at least one frame"):
        ttc_targets(np.zeros(5), horizon_s=0.01, fps=10.0)
