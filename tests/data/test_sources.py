"""Data sources: their splits, windows, target statistics, configs and pickling.

Recordings and Videos split by recording; H5Windows by file (and by window for a val share
carved from the training file). SyntheticWorld and Benchmark are tested in tests/world.
"""

from __future__ import annotations

import csv
import dataclasses
import pickle

import numpy as np
import pytest

from tests.conftest import periodic_labels, write_tiny_recording
from tests.data.helpers import TINY_MODEL, write_h5, write_labels, write_video
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.dataset import RecordingFrames
from ttczoo.data.h5 import H5FormatError, H5Frames, read_h5_info
from ttczoo.data.recordings import RecordingError
from ttczoo.data.sources import (
    ClipSource,
    H5Windows,
    Recordings,
    RecordingSource,
    Videos,
    WindowRule,
    split_recordings,
)
from ttczoo.publish import source_from_config

RULE = WindowRule(num_frames=4, frame_stride=1, horizon_s=6.0, fps=10.0)


@pytest.fixture
def unlabelled_videos(tmp_path):
    folder = tmp_path / "videos"
    folder.mkdir()
    write_video(folder / "front.mp4", 30, fps=30.0)  # 10 frames at 10 fps
    write_video(folder / "hall.avi", 14, fps=10.0)
    return folder


@pytest.fixture
def labelled_videos(tmp_path):
    folder = tmp_path / "labelled"
    folder.mkdir()
    for r in range(4):
        write_video(folder / f"walk{r}.avi", 60, fps=10.0)
        labels = np.zeros(60, dtype=np.uint8)
        labels[30 + r : 36 + r] = 1
        write_labels(folder / f"walk{r}.csv", labels)
    return folder


# ----------------------------------------------------------------------- the split by recording


def test_splits_are_by_recording_deterministic_and_disjoint():
    names = [f"rec_{i:02d}" for i in range(20)]
    a = split_recordings(names, val_fraction=0.2, test_fraction=0.2, seed=3)
    assert a == split_recordings(list(reversed(names)), val_fraction=0.2, test_fraction=0.2, seed=3)
    assert a != split_recordings(names, val_fraction=0.2, test_fraction=0.2, seed=4)
    assert len(a["val"]) == 4 and len(a["test"]) == 4 and len(a["train"]) == 12
    assert sorted(a["train"] + a["val"] + a["test"]) == names


def test_a_requested_split_gets_a_recording_when_there_are_enough():
    three = split_recordings(["a", "b", "c"], val_fraction=0.1, test_fraction=0.1, seed=0)
    assert [len(three[s]) for s in ("train", "val", "test")] == [1, 1, 1]
    two = split_recordings(["a", "b"], val_fraction=0.1, test_fraction=0.1, seed=0)
    assert two == {"train": ["a", "b"], "val": [], "test": []}
    none = split_recordings(["a", "b", "c"], val_fraction=0.0, test_fraction=0.0, seed=0)
    assert none["train"] == ["a", "b", "c"]


@pytest.mark.parametrize(("val", "test"), [(0.5, 0.5), (-0.1, 0.2), (0.2, 1.0)])
def test_split_fractions_are_checked(val, test):
    with pytest.raises(ValueError, match=r"val_fraction \+ test_fraction must be in \[0, 1\)"):
        split_recordings(["a", "b"], val_fraction=val, test_fraction=test, seed=0)


def test_a_recording_sources_fractions_are_checked_when_it_is_made(tiny_recordings):
    with pytest.raises(ValueError, match="val_fraction and test_fraction must be in"):
        Recordings(str(tiny_recordings), val_fraction=2.0)
    with pytest.raises(ValueError, match="a sum below 1"):
        Recordings(str(tiny_recordings), val_fraction=0.5, test_fraction=0.5)


# ----------------------------------------------------------------------------- Recordings


def test_recordings_split_by_recording_and_index_windows_of_their_split(tiny_recordings):
    source = Recordings(str(tiny_recordings), val_fraction=0.2, test_fraction=0.2, split_seed=1)
    names = source.recording_names()
    assert names == [f"rec_{r:02d}" for r in range(6)]
    split = source.split_names()
    assert split == split_recordings(names, val_fraction=0.2, test_fraction=0.2, seed=1)
    for name in ("train", "val", "test"):
        windows = source.windows(name, RULE, with_targets_only=True)
        assert len(windows) and {names[r] for r in windows.recording} == set(split[name])
        assert np.isfinite(windows.ttc_s).all()
    every = source.windows("all", RULE, with_targets_only=False)
    assert len(every) == 6 * (80 - 3) and np.isnan(every.ttc_s).any()
    reader = source.frames()
    assert isinstance(reader, RecordingFrames) and reader.cameras(0) == ("left", "right")
    assert source.unlabelled() == []


def test_target_stats_are_those_of_the_training_windows(tiny_recordings):
    source = Recordings(str(tiny_recordings))
    ttc = source.windows("train", RULE, with_targets_only=True).ttc_s
    mean, std = source.target_stats(RULE)
    assert mean == pytest.approx(float(np.mean(ttc))) and std == pytest.approx(float(np.std(ttc)))
    short = dataclasses.replace(RULE, horizon_s=2.0)
    assert source.target_stats(short)[0] < mean  # the rule decides which windows count


def test_no_training_target_means_no_target_mean(tmp_path):
    for r in range(3):
        write_tiny_recording(tmp_path / f"rec_{r}", np.zeros(20, dtype=np.uint8))
    with pytest.raises(ValueError, match="train split has no window with a target"):
        Recordings(str(tmp_path)).target_stats(RULE)


def test_a_missing_or_empty_folder_is_named(tmp_path):
    with pytest.raises(RecordingError, match=r"recordings folder .*nowhere does not exist"):
        Recordings(str(tmp_path / "nowhere")).recording_names()
    (tmp_path / "empty").mkdir()
    with pytest.raises(RecordingError, match=r"no finished recordings under .*empty"):
        Recordings(str(tmp_path / "empty")).split_names()


def test_a_recording_at_another_frame_rate_is_refused(tmp_path):
    write_tiny_recording(tmp_path / "rec_fast", periodic_labels(30), fps=30.0)
    with pytest.raises(RecordingError, match="rec_fast is at 30 fps .* expects fps=10"):
        Recordings(str(tmp_path)).windows("all", RULE, with_targets_only=False)


def test_one_recording_folder_is_a_source_too(tmp_path):
    path = write_tiny_recording(tmp_path / "only", periodic_labels(40))
    assert Recordings(str(path)).recording_names() == ["only"]


def test_describe_names_the_folder_and_after_opening_what_it_holds(tiny_recordings):
    source = Recordings(str(tiny_recordings))
    assert source.describe() == str(tiny_recordings)  # describing opens nothing
    source.recording_names()
    text = source.describe()
    assert text.startswith(f"{tiny_recordings}: 6 recordings, 480 frames, ")
    assert "frames labelled near collision" in text


def test_a_source_pickles_without_its_opened_recordings(tiny_recordings):
    source = Recordings(str(tiny_recordings), split_seed=2)
    split = source.split_names()
    assert source._cache["recordings"]
    copy = pickle.loads(pickle.dumps(source))
    assert copy._cache == {} and copy == source
    assert copy.split_names() == split and len(copy.recordings()) == 6  # reopened on use
    assert source._cache["recordings"], "pickling leaves the original's cache alone"


def test_sources_are_values_their_cache_aside(tiny_recordings):
    a, b = Recordings(str(tiny_recordings)), Recordings(str(tiny_recordings))
    a.recording_names()
    assert a == b and repr(a) == repr(b)
    assert a != Recordings(str(tiny_recordings), val_fraction=0.3)
    assert isinstance(a, RecordingSource) and isinstance(a, ClipSource)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.path = "elsewhere"


@pytest.mark.parametrize(
    "source",
    [
        Recordings("/data/recordings", val_fraction=0.2, test_fraction=0.1, split_seed=3),
        Videos("/data/videos", fps=5.0, source_fps=30.0, store_size=32, allow_truncated=True),
        H5Windows(files={"train": "tr.h5", "test": "te.h5"}, channel_order="bgr"),
        H5Windows(files={"test": "t.h5"}, target_mean_from_file=True, val_fraction=0.0),
    ],
    ids=["Recordings", "Videos", "H5Windows", "H5Windows-test-only"],
)
def test_config_round_trip(source):
    config = source.config()
    assert set(config) == {"class_path", "init_args"}
    assert config["class_path"] == f"ttczoo.data.sources.{type(source).__name__}"
    fields = {f.name for f in dataclasses.fields(source) if f.init}
    assert set(config["init_args"]) == fields  # every argument, nothing private
    assert source_from_config(config) == source
    short = {"class_path": type(source).__name__, "init_args": config["init_args"]}
    assert source_from_config(short) == source  # as a YAML config names it


# ---------------------------------------------------------------------------------- Videos


def test_labelled_videos_train_like_recordings(labelled_videos):
    source = Videos(str(labelled_videos), store_size=16, val_fraction=0.25, test_fraction=0.25)
    source.prepare()
    assert source.recording_names() == [f"walk{r}" for r in range(4)]
    assert [len(v) for v in source.split_names().values()] == [2, 1, 1]
    mean, std = source.target_stats(RULE)
    assert 0 < mean < 6 and std > 0
    assert "4 recordings, 240 frames" in source.describe()
    data = ClipDataModule(source, num_frames=3)
    data.setup("fit")
    batch = next(iter(data.train_dataloader()))
    assert batch["clip"].shape[1:] == (3, 3, 16, 16)  # stored at store_size: served as stored


def test_unlabelled_videos_serve_predict_only(unlabelled_videos):
    source = Videos(str(unlabelled_videos), store_size=16)
    assert source.unlabelled() == ["front", "hall"]
    assert source.target_stats(RULE) == (0.0, 0.0)  # a checkpoint brings its own
    assert "2 unlabelled: predict only" in source.describe()
    data = ClipDataModule(source, num_frames=3)
    for stage in ("fit", "validate", "test"):
        with pytest.raises(ValueError, match=f"cannot {stage}: 2 recording.*serve predict only"):
            data.setup(stage)
    with pytest.raises(ValueError, match=r"front, hall.*label CSV"):
        data.dataset("train")
    data.setup("predict")
    ds = data.dataset("predict")
    assert len(ds) == (10 - 2) + (14 - 2)  # every window of every video, whatever the split
    assert np.isnan(ds.targets).all()


def test_videos_ingest_at_the_source_rate(unlabelled_videos):
    fast = Videos(str(unlabelled_videos), fps=5.0, store_size=8)
    assert [r.num_frames for r in fast.recordings()] == [5, 7]  # 30 fps -> 5, 10 fps -> 5
    assert all(r.fps == 5.0 and r.width == 8 for r in fast.recordings())
    with pytest.raises(RecordingError, match="is at 5 fps but the data module expects fps=10"):
        fast.windows("all", RULE, with_targets_only=False)


# ------------------------------------------------------------------------------- H5Windows


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"files": {}}, r"H5Windows.files maps split names \['train', 'val', 'test'\]"),
        ({"files": {"training": "t.h5"}}, r"to files; got \['training'\]"),
        ({"files": {"test": "t.h5"}, "channel_order": "gbr"}, "channel_order must be 'rgb' or"),
        ({"files": {"train": "t.h5"}, "val_fraction": 1.0}, r"val_fraction .* \[0, 1\), got 1"),
        ({"files": {"train": "t.h5"}, "val_fraction": -0.2}, r"must be in \[0, 1\), got -0.2"),
    ],
)
def test_h5_windows_arguments_are_checked(kwargs, message):
    with pytest.raises(ValueError, match=message):
        H5Windows(**kwargs)


def test_a_test_file_only(tmp_path):
    path = write_h5(tmp_path / "6ImageTest.h5")
    source = H5Windows(files={"test": str(path)})
    assert source.recording_names() == ["6ImageTest"]
    assert source.split_names() == {"train": [], "val": [], "test": ["6ImageTest"]}
    # No training file: the file's Mean (the training labels' mean) and its Variance.
    assert source.target_stats(RULE) == pytest.approx((2.5, 1.2))
    windows = source.windows("test", RULE, with_targets_only=True)
    assert len(windows) == 12 and (windows.recording == 0).all()
    assert windows.end_frame.tolist() == list(range(12)) and windows.num_frames == 4
    assert isinstance(source.frames(), H5Frames)
    assert source.describe() == f".h5 windows (test: {path})"
    with pytest.raises(ValueError, match="no .h5 file for the train split.*add files.train"):
        source.windows("train", RULE, with_targets_only=True)
    with pytest.raises(ValueError, match="predict_split='all' needs recordings"):
        source.windows("all", RULE, with_targets_only=False)
    data = ClipDataModule(source)
    data.setup("test")
    batch = next(iter(data.test_dataloader()))
    assert batch["clip"].shape == (12, 6, 3, 16, 16) and (batch["recording"] == 0).all()


def test_validation_is_carved_from_train_by_window(tmp_path):
    path = write_h5(tmp_path / "train.h5", num_windows=40)
    source = H5Windows(files={"train": str(path)}, val_fraction=0.25)
    train = source.windows("train", RULE, with_targets_only=True).end_frame
    val = source.windows("val", RULE, with_targets_only=True).end_frame
    assert len(val) == 10 and len(train) == 30
    assert sorted(np.concatenate([train, val]).tolist()) == list(range(40))
    again = H5Windows(files={"train": str(path)}, val_fraction=0.25)
    assert again.windows("val", RULE, with_targets_only=True).end_frame.tolist() == val.tolist()
    other = dataclasses.replace(again, split_seed=1)
    assert other.windows("val", RULE, with_targets_only=True).end_frame.tolist() != val.tolist()
    assert source.split_names() == {
        "train": ["train"],
        "val": ["train (25% of windows)"],
        "test": [],
    }
    labels = read_h5_info(path).labels
    mean, std = source.target_stats(RULE)
    assert mean == pytest.approx(float(labels[train].mean()))
    assert std == pytest.approx(float(labels[train].std()))
    from_file = dataclasses.replace(source, target_mean_from_file=True)
    assert from_file.target_stats(RULE) == pytest.approx((2.5, 1.2))
    data = ClipDataModule(source, num_frames=2)
    assert len(data.dataset("train")) == 30 and data.dataset("train").transform is not None
    assert data.dataset("val").transform is None


def test_a_tiny_training_file_still_holds_out_one_window(tmp_path):
    path = write_h5(tmp_path / "train.h5", num_windows=3)
    source = H5Windows(files={"train": str(path)}, val_fraction=0.1)
    assert len(source.windows("val", RULE, with_targets_only=True)) == 1
    none = H5Windows(files={"train": str(path)}, val_fraction=0.0)
    assert len(none.windows("val", RULE, with_targets_only=True)) == 0


def test_train_val_test_files(tmp_path):
    files = {
        s: str(write_h5(tmp_path / f"{s}.h5", num_windows=n))
        for s, n in [("test", 6), ("val", 8), ("train", 20)]
    }
    source = H5Windows(files=files)
    assert source.recording_names() == ["train", "val", "test"]  # by split, whatever the order
    stepped = dataclasses.replace(RULE, window_step=2)
    assert len(source.windows("train", stepped, with_targets_only=True)) == 10
    assert len(source.windows("val", RULE, with_targets_only=True)) == 8
    test = source.windows("test", RULE, with_targets_only=True)
    assert (test.recording == 2).all() and len(test) == 6
    data = ClipDataModule(source, num_frames=3, window_step=2)
    assert int(data.dataset("test")[0]["recording"]) == 2


def test_windows_without_a_label_are_left_out_of_the_targets(tmp_path):
    labels = np.r_[np.full(4, np.nan), np.linspace(1, 2, 6)]
    path = write_h5(tmp_path / "test.h5", num_windows=10, labels=labels)
    source = H5Windows(files={"test": str(path)})
    assert len(source.windows("test", RULE, with_targets_only=True)) == 6
    assert len(source.windows("test", RULE, with_targets_only=False)) == 10


def test_the_rule_must_fit_the_stored_windows(tmp_path):
    path = write_h5(tmp_path / "t.h5", frames=6)
    source = H5Windows(files={"test": str(path)})
    with pytest.raises(ValueError, match=r"num_frames=7 but the file stores 6 frame\(s\)"):
        source.windows("test", dataclasses.replace(RULE, num_frames=7), with_targets_only=True)
    with pytest.raises(ValueError, match="frame_stride must be 1, got 2"):
        source.windows("test", dataclasses.replace(RULE, frame_stride=2), with_targets_only=True)


def test_a_missing_mean_when_one_is_needed(tmp_path):
    path = write_h5(tmp_path / "nomean.h5", mean=None)
    asked = H5Windows(files={"train": str(path)}, target_mean_from_file=True)
    with pytest.raises(H5FormatError, match="nomean.h5: no Mean scalar to take"):
        asked.target_stats(RULE)
    test_only = H5Windows(files={"test": str(path)})
    with pytest.raises(H5FormatError, match="no Mean scalar .*; give files.train"):
        test_only.target_stats(RULE)


def test_without_a_training_file_the_mean_comes_from_a_file_that_has_one(tmp_path):
    val = write_h5(tmp_path / "val.h5", mean=None)
    test = write_h5(tmp_path / "test.h5", mean=3.5, variance=None)
    mean, std = H5Windows(files={"val": str(val), "test": str(test)}).target_stats(RULE)
    assert mean == 3.5 and np.isnan(std)
    no_mean = write_h5(tmp_path / "test2.h5", mean=None)
    both = H5Windows(files={"val": str(val), "test": str(no_mean)})
    with pytest.raises(H5FormatError, match="no training file and no Mean .*give files.train"):
        both.target_stats(RULE)


def test_an_h5_source_pickles_without_its_info(tmp_path):
    path = write_h5(tmp_path / "train.h5", num_windows=10)
    source = H5Windows(files={"train": str(path)})
    source.windows("val", RULE, with_targets_only=True)
    assert source._cache
    copy = pickle.loads(pickle.dumps(source))
    assert copy._cache == {} and copy == source
    assert copy.windows("val", RULE, with_targets_only=True).end_frame.tolist() == (
        source.windows("val", RULE, with_targets_only=True).end_frame.tolist()
    )


# ------------------------------------------------------------------- through the training CLI


def test_the_test_command_on_an_h5_source(tmp_path, monkeypatch, capsys):
    from ttczoo.cli import main

    path = write_h5(tmp_path / "6ImageTest.h5")
    monkeypatch.chdir(tmp_path)
    source = (
        f"{{class_path: H5Windows, init_args: {{files: {{test: {path}}}, channel_order: bgr}}}}"
    )
    main(["test", "--data.source", source, *TINY_MODEL])
    out = capsys.readouterr().out
    assert "MAE ± std" in out and "5-6" in out


def test_predict_on_unlabelled_videos_through_the_cli(
    unlabelled_videos, tmp_path, monkeypatch, capsys
):
    from ttczoo.cli import main

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "pred.csv"
    args = ["--data.source", "Videos", "--data.source.path", str(unlabelled_videos)]
    args += ["--data.source.store_size", "16", *TINY_MODEL]
    main(["predict", *args, "--prediction_writer.output", str(out)])
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 20 and {r["recording"] for r in rows} == {"front", "hall"}
    assert all(r["ttc_s"] == "" and 0 <= float(r["ttc_s_pred"]) <= 6 for r in rows)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:
        main(["fit", *args, "--trainer.max_steps", "1"])
    assert exit_.value.code == 1  # a data error, as one line
    assert "cannot fit: 2 recording" in capsys.readouterr().err


def test_h5_targets_beyond_the_horizon_are_no_targets(tmp_path):
    """As for recordings: a window whose next positive is past the horizon has no target."""
    labels = np.array([0.5, 2.0, 3.0, 3.5, 5.9, 6.0], dtype=np.float32)
    path = write_h5(tmp_path / "w.h5", num_windows=len(labels), labels=labels)
    source = H5Windows(files={"test": str(path)})
    short = WindowRule(num_frames=2, frame_stride=1, horizon_s=3.0, fps=10.0)
    windows = source.windows("test", short, with_targets_only=True)
    np.testing.assert_array_equal(windows.ttc_s, [0.5, 2.0, 3.0])
    everything = source.windows("test", short, with_targets_only=False)
    assert len(everything) == 6 and np.isnan(everything.ttc_s[3:]).all()
