"""ClipDataModule: arguments, windows by split, cameras, loaders, and the errors it explains."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import periodic_labels, write_tiny_recording
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.recordings import RecordingError
from ttczoo.data.sources import Recordings, WindowRule


@pytest.fixture
def source(tiny_recordings) -> Recordings:
    return Recordings(str(tiny_recordings), val_fraction=0.2, test_fraction=0.2)


def test_the_source_must_be_a_source():
    for given in ("recordings/", {"class_path": "Recordings"}, None):
        with pytest.raises(TypeError, match=r"source must be a ClipSource \(Recordings, Videos"):
            ClipDataModule(given)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"num_frames": 0}, r"data.num_frames must be >= 1, got 0"),
        ({"frame_stride": 0}, r"data.frame_stride must be >= 1"),
        ({"window_step": -1}, r"data.window_step must be >= 1, got -1"),
        ({"eval_window_step": 0}, r"data.eval_window_step must be >= 1"),
        ({"batch_size": 0}, r"data.batch_size must be >= 1"),
        ({"image_size": 0}, r"data.image_size must be a positive side or null, got 0"),
    ],
)
def test_arguments_are_checked_at_construction(source, kwargs, message):
    with pytest.raises(ValueError, match=message):
        ClipDataModule(source, **kwargs)


def test_hyperparameters_hold_the_source_as_a_config(source):
    data = ClipDataModule(source, num_frames=3, image_size=8)
    assert data.hparams["source"] == source.config()
    assert data.hparams["num_frames"] == 3 and data.hparams["image_size"] == 8
    assert data.source is source and source._cache == {}  # constructing opens nothing


def test_the_window_rule_follows_the_arguments(source):
    data = ClipDataModule(
        source, num_frames=3, frame_stride=2, horizon_s=4.0, window_step=5, eval_window_step=2
    )
    assert data.rule("train") == WindowRule(3, 2, 4.0, 10.0, 5)
    assert data.rule("val") == data.rule("test") == WindowRule(3, 2, 4.0, 10.0, 2)
    every = ClipDataModule(source, num_frames=3, frame_stride=2, horizon_s=4.0)
    assert len(data.windows("train")) < len(every.windows("train"))
    assert set(data.windows("test").end_frame % 2) == {0}  # end frames 4, 6, … of each recording


def test_frames_are_served_as_stored_unless_resized(source):
    stored = ClipDataModule(source, num_frames=2, batch_size=5)
    assert next(iter(stored.val_dataloader()))["clip"].shape == (5, 2, 3, 16, 16)
    small = ClipDataModule(source, num_frames=2, batch_size=5, image_size=8)
    assert next(iter(small.val_dataloader()))["clip"].shape == (5, 2, 3, 8, 8)


def test_stereo_samples_never_cross_splits(source):
    data = ClipDataModule(source, num_frames=4, stereo=True)
    split = data.split_names()
    names = data.recording_names()
    train = data.dataset("train")
    recs = [names[r] for r in train.windows.recording]
    assert set(recs) == set(split["train"])
    assert len(train) == 2 * len(data.windows("train"))
    right = [train[i] for i in range(len(train) // 2, len(train), 7)]
    assert {int(x["camera"]) for x in right} == {1}
    assert {names[int(x["recording"])] for x in right} <= set(split["train"])
    for stage in ("val", "test"):
        ds = data.dataset(stage)
        assert len(ds) == len(data.windows(stage)) and ds.transform is None
        assert {names[r] for r in ds.windows.recording} <= set(split[stage])
        assert {int(ds[i]["camera"]) for i in range(0, len(ds), 5)} == {0}


def test_mono_training_and_no_flip(source):
    data = ClipDataModule(source, num_frames=4, stereo=False, flip_p=0.0)
    train = data.dataset("train")
    assert len(train) == len(data.windows("train")) and train.transform is None
    assert data.dataset("train") is train  # built once


def test_target_mean_comes_from_the_training_split(source):
    data = ClipDataModule(source, num_frames=4)
    ttc = data.windows("train").ttc_s
    assert data.target_mean == pytest.approx(float(np.mean(ttc)))
    assert data.target_std == pytest.approx(float(np.std(ttc))) and data.target_std > 0


def test_loader_batches(source):
    data = ClipDataModule(source, num_frames=4, batch_size=5)
    data.setup("fit")
    batch = next(iter(data.train_dataloader()))
    assert batch["clip"].shape == (5, 4, 3, 16, 16) and batch["ttc_s"].shape == (5,)
    assert set(batch) == {"clip", "ttc_s", "observed_s", "recording", "end_frame", "camera"}
    assert not batch["ttc_s"].isnan().any()  # the paper's task: event windows only


def test_event_free_windows_are_served_on_request_with_what_their_labels_reach(source):
    plain = ClipDataModule(source, num_frames=4)
    every = ClipDataModule(source, num_frames=4, event_free_windows=True)
    for split in ("train", "val", "test"):
        events = plain.dataset(split).windows
        served = every.dataset(split).windows
        assert served.event.sum() == len(events) and len(served) > len(events)
        assert served.event_free.any() or served.censored.any()
    train = every.dataset("train")
    item = train[int(np.flatnonzero(~train.windows.event[train._window])[0])]
    assert item["ttc_s"].isnan() and 0.0 <= float(item["observed_s"]) <= 6.0
    assert every.target_mean == pytest.approx(plain.target_mean)  # from event windows only


def test_a_lone_last_training_sample_is_dropped_and_only_then(source):
    """A training batch of one breaks BatchNorm on 1x1 maps; other remainders stay."""
    size = len(ClipDataModule(source, num_frames=3).dataset("train"))
    for batch_size, dropped in ((size - 1, True), (size - 2, False), (size, False)):
        loader = ClipDataModule(source, num_frames=3, batch_size=batch_size).train_dataloader()
        assert loader.drop_last is dropped
        assert min(len(b["ttc_s"]) for b in loader) > 1


def test_predict_covers_the_chosen_split_with_or_without_targets(source):
    data = ClipDataModule(source, num_frames=4)
    test_names = data.split_names()["test"]
    predict = data.dataset("predict")
    assert len(predict) == len(test_names) * (80 - 3)  # every window, target or not
    assert np.isnan(predict.targets).any()
    everything = ClipDataModule(source, num_frames=4, predict_split="all").dataset("predict")
    assert len(everything) == 6 * (80 - 3)
    assert set(everything.windows.recording.tolist()) == set(range(6))


def test_predict_takes_the_eval_window_step_whatever_its_split(source):
    """Training windows are thinned by window_step; predicting on the train split is evaluation."""
    data = ClipDataModule(
        source, num_frames=4, window_step=4, eval_window_step=1, predict_split="train"
    )
    train_names = data.split_names()["train"]
    assert len(data.dataset("predict")) == len(train_names) * (80 - 3)
    assert len(data.dataset("train")) < len(data.dataset("predict"))


def test_an_empty_split_says_so(tmp_path):
    for r in range(2):
        write_tiny_recording(tmp_path / f"rec_{r}", periodic_labels(60))
    data = ClipDataModule(Recordings(str(tmp_path), val_fraction=0.3, test_fraction=0.3))
    assert data.split_names()["train"] == []
    with pytest.raises(ValueError, match="train split of .* is empty; add data or change"):
        data.dataset("train")
    # predict on an empty split says that, not that there is no near collision
    empty = ClipDataModule(
        Recordings(str(tmp_path), val_fraction=0.0, test_fraction=0.0), predict_split="test"
    )
    with pytest.raises(ValueError, match="test split of .* is empty"):
        empty.dataset("predict")


def test_no_window_with_a_target_says_so(tmp_path):
    for r in range(4):
        write_tiny_recording(tmp_path / f"rec_{r}", np.zeros(30, dtype=np.uint8))
    source = Recordings(str(tmp_path), val_fraction=0.25, test_fraction=0.25)
    data = ClipDataModule(source, num_frames=2, horizon_s=3.0)
    with pytest.raises(ValueError, match="no window with a near collision within 3 s"):
        data.dataset("train")


def test_a_missing_folder_or_another_frame_rate_is_named(tmp_path):
    with pytest.raises(RecordingError, match=r"nowhere does not exist"):
        ClipDataModule(Recordings(str(tmp_path / "nowhere"))).setup("fit")
    write_tiny_recording(tmp_path / "rec_fast", periodic_labels(30), fps=30.0)
    with pytest.raises(RecordingError, match="rec_fast is at 30 fps"):
        ClipDataModule(Recordings(str(tmp_path))).dataset("train")
    assert ClipDataModule(Recordings(str(tmp_path)), fps=30.0).windows("train").num_frames == 6
