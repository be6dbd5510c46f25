"""ClipDataset over ttczoo recordings (RecordingFrames): item format, cameras, resizing."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.conftest import periodic_labels, write_tiny_recording
from ttczoo.data.dataset import ClipDataset, RecordingFrames, resize_frames
from ttczoo.data.recordings import Recording, find_recordings
from ttczoo.data.transforms import train_transform
from ttczoo.data.windows import build_windows


def _dataset(root, num_frames: int = 4, **kwargs) -> ClipDataset:
    recordings = [Recording(p) for p in find_recordings(root)]
    windows = build_windows([r.labels for r in recordings], num_frames=num_frames)
    return ClipDataset(RecordingFrames(recordings), windows, **kwargs)


def test_clips_are_uint8_time_channel_height_width_with_seconds(tiny_recordings):
    ds = _dataset(tiny_recordings)
    item = ds[0]
    assert set(item) == {"clip", "ttc_s", "observed_s", "recording", "end_frame", "camera"}
    assert float(item["observed_s"]) == pytest.approx(float(ds.windows.observed_s[0]))
    assert item["clip"].dtype == torch.uint8 and item["clip"].shape == (4, 3, 16, 16)
    end = int(item["end_frame"])
    # frame numbers are stamped in pixel (0, 0): oldest first, ending at end_frame
    assert item["clip"][:, 0, 0, 0].tolist() == [end - 3, end - 2, end - 1, end]
    assert item["ttc_s"].dtype == torch.float32 and 0.1 <= float(item["ttc_s"]) <= 6.0
    assert item["recording"].dtype == item["end_frame"].dtype == torch.int64
    assert float(item["ttc_s"]) == pytest.approx(ds.windows.ttc_s[0])
    np.testing.assert_array_equal(ds.targets, ds.windows.ttc_s)


def test_the_window_index_decides_recording_and_frames(tmp_path):
    for r in range(2):
        write_tiny_recording(tmp_path / f"rec_{r}", periodic_labels(30, period=10), seed=r)
    recordings = [Recording(p) for p in find_recordings(tmp_path)]
    windows = build_windows([r.labels for r in recordings], num_frames=3, frame_stride=2)
    ds = ClipDataset(RecordingFrames(recordings), windows)
    for i in (0, len(ds) - 1):
        item = ds[i]
        rec = recordings[int(item["recording"])]
        expected = rec.frames("left", windows.frame_numbers(i))
        np.testing.assert_array_equal(item["clip"].permute(0, 2, 3, 1).numpy(), expected)
    assert {int(ds[i]["recording"]) for i in range(len(ds))} == {0, 1}


def test_frames_as_stored_unless_a_size_is_asked_for(tiny_recordings):
    assert _dataset(tiny_recordings)[0]["clip"].shape == (4, 3, 16, 16)
    assert _dataset(tiny_recordings, image_size=8)[0]["clip"].shape == (4, 3, 8, 8)
    assert _dataset(tiny_recordings, image_size=(8, 12))[0]["clip"].shape == (4, 3, 8, 12)


def test_resize_frames_averages_areas_and_keeps_a_matching_size():
    frames = np.zeros((2, 4, 4, 3), np.uint8)
    frames[:, :2, :2] = 200  # the top-left quarter
    small = resize_frames(frames, (2, 2))
    assert small.shape == (2, 2, 2, 3) and small[0, 0, 0, 0] == 200 and small[0, 1, 1, 0] == 0
    assert resize_frames(frames, (4, 4)) is frames


def test_a_transform_applies_to_the_whole_clip(tiny_recordings):
    plain = _dataset(tiny_recordings)
    flipped = _dataset(tiny_recordings, transform=train_transform(1.0))
    torch.testing.assert_close(flipped[3]["clip"], plain[3]["clip"].flip(-1))


def test_stereo_adds_the_right_camera_with_the_same_targets(tiny_recordings):
    left = _dataset(tiny_recordings)
    both = _dataset(tiny_recordings, cameras=("left", "right"))
    assert len(both) == 2 * len(left)
    np.testing.assert_array_equal(both.targets, np.tile(left.targets, 2))
    right = both[len(left)]
    assert int(right["camera"]) == 1 and int(left[0]["camera"]) == 0
    assert float(right["ttc_s"]) == float(left[0]["ttc_s"])
    assert right["clip"][-1, 0, 0, 0] == 255 - int(right["end_frame"])


def test_a_camera_a_recording_lacks_is_skipped_for_it(tmp_path):
    write_tiny_recording(tmp_path / "rec_0", periodic_labels(30, period=10), stereo=True)
    write_tiny_recording(tmp_path / "rec_1", periodic_labels(30, period=10), stereo=False)
    left = _dataset(tmp_path, num_frames=2)
    both = _dataset(tmp_path, num_frames=2, cameras=("left", "right"))
    on_rec0 = int((left.windows.recording == 0).sum())
    assert len(both) == len(left) + on_rec0
    rights = [both[i] for i in range(len(left), len(both))]
    assert {int(x["recording"]) for x in rights} == {0}


def test_an_unknown_camera_is_refused(tiny_recordings):
    with pytest.raises(ValueError, match=r"unknown camera\(s\) \['middle'\]; choose from"):
        _dataset(tiny_recordings, cameras=("left", "middle"))
