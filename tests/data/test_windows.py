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


def test_window_step_takes_the_end_frames_on_a_grid_shared_by_every_num_frames():
    labels = [labels_with(40, [30])]
    third = build_windows(labels, num_frames=3, window_step=3, with_targets_only=False)
    # Multiples of 3 with two frames of history: 3, 6, ..., 39 (not 2, 5, ...).
    assert third.end_frame.tolist() == list(range(3, 40, 3))
    one = build_windows(labels, num_frames=1, window_step=3, with_targets_only=False)
    six = build_windows(labels, num_frames=6, window_step=3, with_targets_only=False)
    assert one.end_frame.tolist() == list(range(0, 40, 3))
    # More frames a window: a subset of the same end frames, so runs compare window by window.
    assert set(six.end_frame.tolist()) < set(third.end_frame.tolist()) < set(one.end_frame.tolist())
    every = build_windows(labels, num_frames=3, with_targets_only=False)
    assert every.end_frame.tolist() == list(range(2, 40))


@pytest.mark.parametrize("bad", [{"num_frames": 0}, {"frame_stride": 0}, {"window_step": 0}])
def test_bad_parameters_fail(bad):
    with pytest.raises(ValueError, match="must be >= 1"):
        build_windows([np.zeros(5)], **bad)
    with pytest.raises(ValueError, match="at least one frame"):
        ttc_targets(np.zeros(5), horizon_s=0.01, fps=10.0)


# --- event-free and censored windows (hand-computed) -----------------------------------------


def test_observed_seconds_count_the_labels_left():
    from ttczoo.data.windows import observed_seconds

    seen = observed_seconds(70, horizon_s=6.0, fps=10.0)
    assert seen[0] == pytest.approx(6.0) and seen[9] == pytest.approx(6.0)  # 60 labels ahead
    assert seen[10] == pytest.approx(5.9)  # frames 11..69: 59 labels
    assert seen[68] == pytest.approx(0.1) and seen[69] == 0.0  # the last frame sees nothing


def test_a_recording_without_any_event_gives_event_free_then_censored_windows():
    index = build_windows([np.zeros(80, np.uint8)], num_frames=3, with_targets_only=False)
    assert np.isnan(index.ttc_s).all() and not index.event.any()
    # end frames 2..79; frame n sees min(60, 79 - n) labels
    assert index.event_free.tolist() == [n <= 19 for n in range(2, 80)]
    censored = index.end_frame[index.censored]
    assert censored.tolist() == list(range(20, 80))
    np.testing.assert_allclose(index.observed_s[index.censored], (79 - censored) / 10, atol=1e-6)


def test_an_event_at_the_last_label_is_an_event_and_the_windows_after_it_are_censored():
    labels = labels_with(50, [49])  # the recording's last frame is positive
    index = build_windows([labels], num_frames=1, with_targets_only=False)
    ttc = dict(zip(index.end_frame.tolist(), index.ttc_s.tolist()))
    assert ttc[48] == pytest.approx(0.1) and ttc[0] == pytest.approx(4.9)  # all events
    assert index.event[:49].all()
    assert index.censored.tolist() == [False] * 49 + [True]  # frame 49 sees no label
    assert index.observed_s[-1] == 0.0
    # an event 6 s ahead at the horizon's last label, seen by a window with exactly 60 labels
    edge = build_windows([labels_with(61, [60])], num_frames=1, with_targets_only=False)
    assert edge.ttc_s[0] == pytest.approx(6.0) and edge.observed_s[0] == pytest.approx(6.0)


def test_censoring_with_frame_strides_and_window_steps_keeps_the_end_frame_rule():
    labels = labels_with(40, [5])
    index = build_windows(
        [labels], num_frames=3, frame_stride=4, window_step=3, with_targets_only=False
    )
    assert index.end_frame.tolist() == list(range(9, 40, 3))  # multiples of 3 past 8 = (3 - 1) * 4
    assert not index.event.any()  # the only positive is before every end frame
    np.testing.assert_allclose(index.observed_s, np.minimum(39 - index.end_frame, 60) / 10)
    assert index.censored.all()  # 40 frames: no window sees 60 labels


def test_censoring_at_another_frame_rate_counts_labels_at_that_rate():
    labels = labels_with(30, [25])
    index = build_windows([labels], num_frames=1, fps=5.0, horizon_s=2.0, with_targets_only=False)
    observed = dict(zip(index.end_frame.tolist(), index.observed_s.tolist()))
    ttc = dict(zip(index.end_frame.tolist(), index.ttc_s.tolist()))
    assert observed[0] == pytest.approx(2.0) and observed[27] == pytest.approx(0.4)  # 2 labels
    assert ttc[15] == pytest.approx(2.0) and np.isnan(ttc[14])  # 10 labels = 2 s at 5 fps
    assert index.event_free[index.end_frame == 14].all()  # no positive in 15..24, all seen
    assert index.censored[index.end_frame == 27].all()  # 28, 29: no positive, then the end
    assert index.horizon_s == 2.0


def test_subset_keeps_what_the_labels_reach():
    index = build_windows([labels_with(90, [70])], num_frames=2, with_targets_only=False)
    kept = index.subset(index.censored)
    assert len(kept) == index.censored.sum() and kept.censored.all()
    assert kept.horizon_s == index.horizon_s
