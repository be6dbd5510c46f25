import numpy as np
import pytest
import torch

from tests.conftest import periodic_labels, write_tiny_recording
from ttczoo.data.datamodule import ClipDataModule, split_recordings
from ttczoo.data.dataset import ClipDataset
from ttczoo.data.recordings import Recording, find_recordings
from ttczoo.data.transforms import train_transform
from ttczoo.data.windows import build_windows


def _dataset(root, **kwargs):
    recordings = [Recording(p) for p in find_recordings(root)]
    windows = build_windows([r.labels for r in recordings], num_frames=4)
    return ClipDataset(recordings, windows, **kwargs)


def test_clips_are_uint8_time_channel_height_width_with_seconds(tiny_recordings):
    ds = _dataset(tiny_recordings)
    item = ds[0]
    assert item["clip"].dtype == torch.uint8 and item["clip"].shape == (4, 3, 16, 16)
    end = int(item["end_frame"])
    # frame numbers are stamped in pixel (0, 0): oldest first, ending at end_frame
    assert item["clip"][:, 0, 0, 0].tolist() == [end - 3, end - 2, end - 1, end]
    assert 0.1 <= float(item["ttc_s"]) <= 6.0


def test_resize_to_the_requested_size(tiny_recordings):
    assert _dataset(tiny_recordings, image_size=8)[0]["clip"].shape == (4, 3, 8, 8)


def test_a_flip_is_the_same_for_every_frame_of_a_clip(tiny_recordings):
    plain = _dataset(tiny_recordings)
    flipped = _dataset(tiny_recordings, transform=train_transform(1.0))
    torch.testing.assert_close(flipped[3]["clip"], plain[3]["clip"].flip(-1))
    torch.manual_seed(0)
    half = _dataset(tiny_recordings, transform=train_transform(0.5))
    outcomes = set()
    for i in range(40):
        clip, ref = half[i]["clip"], plain[i]["clip"]
        per_frame = [bool(torch.equal(c, r.flip(-1))) for c, r in zip(clip, ref)]
        assert len(set(per_frame)) == 1, "frames of one clip flipped differently"
        if not per_frame[0]:
            torch.testing.assert_close(clip, ref)
        outcomes.add(per_frame[0])
    assert outcomes == {True, False}


def test_stereo_adds_the_right_camera_with_the_same_targets(tiny_recordings):
    left = _dataset(tiny_recordings)
    both = _dataset(tiny_recordings, cameras=("left", "right"))
    assert len(both) == 2 * len(left)
    right = both[len(left)]
    assert int(right["camera"]) == 1
    assert float(right["ttc_s"]) == float(left[0]["ttc_s"])
    assert right["clip"][-1, 0, 0, 0] == 255 - int(right["end_frame"])


def test_splits_are_by_recording_deterministic_and_disjoint():
    names = [f"rec_{i:02d}" for i in range(20)]
    a = split_recordings(names, val_fraction=0.2, test_fraction=0.2, seed=3)
    assert a == split_recordings(list(reversed(names)), val_fraction=0.2, test_fraction=0.2, seed=3)
    assert a != split_recordings(names, val_fraction=0.2, test_fraction=0.2, seed=4)
    assert len(a["val"]) == 4 and len(a["test"]) == 4 and len(a["train"]) == 12
    assert sorted(a["train"] + a["val"] + a["test"]) == names


def test_stereo_samples_never_cross_splits(tiny_recordings):
    data = ClipDataModule(
        recordings=str(tiny_recordings),
        num_frames=4,
        image_size=16,
        val_fraction=0.2,
        test_fraction=0.2,
        stereo=True,
    )
    split = data.split_names()
    train = data.dataset("train")
    names = data.recording_names()
    train_recs = {names[int(train[i]["recording"])] for i in range(len(train))}
    assert train_recs == set(split["train"])
    right_recs = {
        names[int(train[i]["recording"])] for i in range(len(train)) if int(train[i]["camera"]) == 1
    }
    assert right_recs and right_recs <= set(split["train"])
    for stage in ("val", "test"):
        ds = data.dataset(stage)
        assert {int(ds[i]["camera"]) for i in range(len(ds))} == {0}
        assert {names[int(ds[i]["recording"])] for i in range(len(ds))} <= set(split[stage])
    assert len(train) == 2 * len(data.windows("train"))


def test_target_mean_comes_from_the_training_split(tiny_recordings):
    data = ClipDataModule(recordings=str(tiny_recordings), num_frames=4, image_size=16)
    assert data.target_mean == pytest.approx(float(np.mean(data.windows("train").ttc_s)))
    assert data.target_std > 0


def test_loader_batches(tiny_recordings):
    data = ClipDataModule(
        recordings=str(tiny_recordings), num_frames=4, image_size=16, batch_size=5
    )
    data.setup("fit")
    batch = next(iter(data.train_dataloader()))
    assert batch["clip"].shape == (5, 4, 3, 16, 16) and batch["ttc_s"].shape == (5,)


def test_a_lone_last_training_sample_is_dropped_and_only_then(tiny_recordings):
    """A training batch of one breaks BatchNorm on 1x1 maps; other remainders stay."""
    kwargs = {"recordings": tiny_recordings, "num_frames": 3, "image_size": 8}
    size = len(ClipDataModule(**kwargs).dataset("train"))
    for batch_size, dropped in ((size - 1, True), (size - 2, False), (size, False)):
        loader = ClipDataModule(**kwargs, batch_size=batch_size).train_dataloader()
        assert loader.drop_last is dropped
        assert min(len(b["ttc_s"]) for b in loader) > 1


def test_an_empty_split_says_so(tmp_path):
    for r in range(2):
        write_tiny_recording(tmp_path / f"rec_{r}", periodic_labels(60))
    data = ClipDataModule(
        recordings=str(tmp_path), num_frames=2, val_fraction=0.3, test_fraction=0.3
    )
    assert data.split_names()["train"] == []
    with pytest.raises(ValueError, match="train split is empty"):
        data.dataset("train")


def test_no_window_with_a_target_says_so(tmp_path):
    for r in range(4):
        write_tiny_recording(tmp_path / f"rec_{r}", np.zeros(30, dtype=np.uint8))
    data = ClipDataModule(
        recordings=str(tmp_path), num_frames=2, val_fraction=0.25, test_fraction=0.25
    )
    with pytest.raises(ValueError, match="no window with a near collision"):
        data.dataset("train")


def test_a_recording_at_another_frame_rate_is_refused(tmp_path):
    write_tiny_recording(tmp_path / "rec_fast", periodic_labels(30), fps=30.0)
    with pytest.raises(ValueError, match="rec_fast is at 30 fps"):
        ClipDataModule(recordings=str(tmp_path)).setup("fit")


def test_both_sources_at_once_is_an_error(tiny_recordings):
    from ttczoo.data.world import SyntheticWorld

    with pytest.raises(ValueError, match="not both"):
        ClipDataModule(recordings=str(tiny_recordings), world=SyntheticWorld())
