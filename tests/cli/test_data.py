"""``python -m ttczoo data``: what a data configuration yields, read as ``fit`` reads it (the
data follows ``model.num_frames`` / ``model.horizon_s``), and its text summary."""

from __future__ import annotations

import dataclasses
import errno
import re

import numpy as np
import pytest

from tests.conftest import periodic_labels, write_tiny_recording
from tests.data.helpers import write_h5, write_video
from ttczoo.cli import main as ttczoo_main
from ttczoo.cli.data import describe, main
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.sources import H5Windows, Recordings, Videos
from ttczoo.world import WORLD_VERSION, SyntheticWorld
from ttczoo.world.benchmark import BENCHMARKS, DataBenchmark


def rows(out: str) -> dict[str, list[str]]:
    """The split table: split -> [recordings, windows, samples, mean ttc_s]."""
    return {
        m.group(1): m.group(2).split()
        for m in re.finditer(r"^(train|val|test) +(.*)$", out, flags=re.MULTILINE)
    }


def buckets(out: str) -> dict[str, list[int]]:
    """The histogram: bucket label -> counts per split shown."""
    return {
        m.group(1): [int(c) for c in m.group(2).split()]
        for m in re.finditer(r"^ *(\d+-\d+) +([\d ]+)$", out, flags=re.MULTILINE)
    }


@pytest.fixture
def recordings(tmp_path):
    """Six recordings whose early frames have targets: the window count depends on num_frames."""
    root = tmp_path / "recordings"
    for r in range(6):
        write_tiny_recording(root / f"rec_{r}", periodic_labels(40, period=10), seed=r)
    return root


def test_the_h5_source_and_the_model_frames(tmp_path, capsys):
    path = write_h5(tmp_path / "train.h5", num_windows=20)
    ttczoo_main(
        [
            "data",
            "--data.source",
            f"{{class_path: H5Windows, init_args: {{files: {{train: {path}}}}}}}",
            "--model.num_frames",
            "2",
        ]
    )
    out = capsys.readouterr().out
    # 15% of the 20 windows are held out for validation (the file has no recordings)
    table = rows(out)
    assert table["train"][:3] == ["1", "17", "17"] and table["val"][:3] == ["1", "3", "3"]
    assert table["test"] == ["0", "-", "-", "-"]
    assert sum(c[0] for c in buckets(out).values()) == 17
    assert f".h5 windows (train: {path}); target mean" in out


def test_a_config_as_fit_reads_it_with_overrides(recordings, tmp_path, capsys):
    config = tmp_path / "data.yaml"
    config.write_text(
        "model:\n  num_frames: 4\n  horizon_s: 3.0\n"
        f"data:\n  source:\n    class_path: Recordings\n    init_args: {{path: {recordings}}}\n"
    )
    source = Recordings(str(recordings))

    def expected(**kwargs) -> dict[str, int]:
        data = ClipDataModule(dataclasses.replace(source, **kwargs.pop("source", {})), **kwargs)
        return {s: len(data.windows(s)) for s in ("train", "val", "test")}

    def shown() -> dict[str, int]:
        return {s: int(v[1]) for s, v in rows(capsys.readouterr().out).items()}

    main(["--config", str(config)])
    assert shown() == expected(num_frames=4, horizon_s=3.0)
    main(["--config", str(config), "--model.num_frames", "7"])  # the command line wins
    assert shown() == expected(num_frames=7, horizon_s=3.0) != expected(num_frames=4, horizon_s=3.0)
    main(
        [
            "--config",
            str(config),
            "--data.eval_window_step",
            "2",
            "--data.source.val_fraction",
            "0.4",
        ]
    )
    assert shown() == expected(
        num_frames=4, horizon_s=3.0, eval_window_step=2, source={"val_fraction": 0.4}
    )


def test_another_source_on_the_command_line_replaces_the_configured_one(
    recordings, tmp_path, capsys
):
    config = tmp_path / "paper.yaml"
    config.write_text(
        "data:\n  source:\n    class_path: H5Windows\n"
        "    init_args: {files: {test: missing.h5}, channel_order: bgr}\n"
    )
    main(
        [
            "--config",
            str(config),
            "--data.source",
            "Recordings",
            "--data.source.path",
            str(recordings),
        ]
    )
    assert f"{recordings}: 6 recordings, 240 frames" in capsys.readouterr().out


def test_the_histogram_covers_the_horizon(recordings, capsys):
    main(
        [
            "--data.source",
            "Recordings",
            "--data.source.path",
            str(recordings),
            "--model.horizon_s",
            "2.5",
        ]
    )
    out = capsys.readouterr().out
    assert list(buckets(out)) == ["0-1", "1-2", "2-3"]  # whole seconds up to the horizon
    data = ClipDataModule(Recordings(str(recordings)), horizon_s=2.5)
    counts = buckets(out)
    for k, split in enumerate(("train", "val", "test")):
        assert [counts[b][k] for b in counts] == [
            c for _, _, c in data.windows(split).histogram([0, 1, 2, 3])
        ]


#: A busy, careless crowd: near collisions in every few seconds.
BUSY = {"encounter_rate_hz": 2.0, "lateral_offset_m": (0.0, 1.0), "react_p": 0.2}


@pytest.fixture
def tiny_world(tmp_path, monkeypatch):
    """A tiny world, generated in this test's TTCZOO_HOME (serially: no worker processes)."""
    monkeypatch.setenv("TTCZOO_HOME", str(tmp_path / "home"))
    world = SyntheticWorld(num_recordings=4, duration_s=3.0, image_size=16, **BUSY)
    world.generate(progress=False, workers=1)
    return world


def test_the_default_source_is_the_synthetic_world(tiny_world, capsys):
    main(
        [
            "--data.source.num_recordings",
            "4",
            "--data.source.duration_s",
            "3.0",
            "--data.source.image_size",
            "16",
            "--data.source.encounter_rate_hz",
            "2.0",
            "--data.source.lateral_offset_m",
            "[0.0, 1.0]",
            "--data.source.react_p",
            "0.2",
        ]
    )
    out = capsys.readouterr().out
    assert f"synthetic world {tiny_world.cache_key()} (seed 0): 4 recordings, 120 frames" in out


def test_a_benchmark_fixes_the_split_and_scores_every_test_window(tiny_world, monkeypatch, capsys):
    split = dataclasses.replace(tiny_world, val_fraction=0.25, test_fraction=0.25)
    bench = DataBenchmark("tiny-synth", 1, split, WORLD_VERSION)
    monkeypatch.setitem(BENCHMARKS, bench.label, bench)
    args = ["--data.source", "Benchmark", "--data.source.name", "tiny-synth"]
    main([*args, "--data.eval_window_step", "3", "--model.num_frames", "2"])
    table = rows(capsys.readouterr().out)
    every = ClipDataModule(split, num_frames=2)
    assert int(table["test"][1]) == len(every.windows("test"))
    assert int(table["val"][1]) < len(every.windows("val"))
    err = error_of(capsys, *args, "--data.source.test_fraction", "0.5", code=2)
    assert "Option 'test_fraction' is not accepted" in err


def test_summary_of_an_h5_source(tmp_path):
    path = write_h5(tmp_path / "6ImageTest.h5")
    text = describe(ClipDataModule(H5Windows(files={"test": str(path)})))
    assert rows(text)["test"] == ["1", "12", "12", "3.050"]
    assert rows(text)["train"] == ["0", "-", "-", "-"]
    assert buckets(text) == {f"{k}-{k + 1}": [2] for k in range(6)}
    assert text.endswith(f".h5 windows (test: {path}); target mean 2.500 s, std 1.200 s (train)")


def test_summary_of_stereo_recordings_counts_samples(recordings):
    data = ClipDataModule(Recordings(str(recordings)), num_frames=2)
    table = rows(describe(data))
    windows = int(table["train"][1])
    assert int(table["train"][2]) == 2 * windows  # the right camera doubles training samples
    assert table["val"][1] == table["val"][2]
    mean = np.mean(data.windows("train").ttc_s)
    assert table["train"][3] == f"{mean:.3f}"


def test_summary_of_unlabelled_videos(tmp_path):
    write_video(tmp_path / "front.avi", 10, fps=10.0)
    write_video(tmp_path / "hall.avi", 14, fps=10.0)
    text = describe(ClipDataModule(Videos(str(tmp_path), store_size=16), num_frames=3))
    assert "2 recordings, 24 frames" in text and "(2 unlabelled: predict only)" in text
    assert "target mean 0.000 s" in text


def test_some_unlabelled_videos_are_summarised_not_a_traceback(tmp_path, capsys):
    """A video without a label CSV among labelled ones serves predict only; the summary says so."""
    from tests.data.helpers import write_labels

    folder = tmp_path / "videos"
    folder.mkdir()
    for r in range(3):
        write_video(folder / f"walk{r}.avi", 60, fps=10.0)
        labels = np.zeros(60, dtype=np.uint8)
        labels[30 + r : 36 + r] = 1
        write_labels(folder / f"walk{r}.csv", labels)
    write_video(folder / "street.avi", 30, fps=10.0)  # no CSV
    main(["--data.source", "Videos", "--data.source.path", str(folder), "--model.num_frames", "2"])
    out = capsys.readouterr().out
    assert "(1 unlabelled: predict only)" in out
    assert re.search(r"^train\s+\d+\s+\d+\s+-", out, re.M)  # windows counted, no samples


def test_configs_compose_as_in_fit_and_training_options_are_left_out(recordings, tmp_path, capsys):
    """A later config that names another source class replaces the first one's (init_args of
    the old class do not leak into the new); -c, --trainer.* and --model.* are fit's."""
    first = tmp_path / "world.yaml"
    first.write_text("data:\n  source:\n    class_path: SyntheticWorld\n    init_args: {seed: 3}\n")
    second = tmp_path / "recs.yaml"
    second.write_text(
        f"data:\n  source:\n    class_path: Recordings\n    init_args: {{path: {recordings}}}\n"
    )
    main(
        ["-c", str(first), "--config", str(second), "--trainer.max_epochs", "3",
         "--model.backbone", "vgg16", "--model.num_frames", "2"]
    )  # fmt: skip
    out = capsys.readouterr().out
    assert f"{recordings}:" in out and "synthetic world" not in out


def test_summary_counts_the_windows_without_a_near_collision(recordings):
    data = ClipDataModule(Recordings(str(recordings)), num_frames=2)
    text = describe(data)
    assert "windows without a near collision (served with --data.event_free_windows true)" in text
    found = {
        m.group(1): [int(m.group(2)), int(m.group(3))]
        for m in re.finditer(r"^  (train|val|test) +(\d+) +(\d+)$", text, flags=re.MULTILINE)
    }
    for split in ("train", "val", "test"):
        every = data.windows(split, with_targets_only=False)
        assert found[split] == [int(every.event_free.sum()), int(every.censored.sum())]
    assert sum(c for _, c in found.values()) > 0  # 40-frame recordings end in censored windows
    assert rows(text)["train"][1] == str(len(data.windows("train")))  # the split table is intact


# ------------------------------------------------------------------ bad input, as one message


def error_of(capsys, *args: str, code: int) -> str:
    """``data ARGS`` must fail with ``code``, in one short message; its stderr."""
    with pytest.raises(SystemExit) as info:
        ttczoo_main(["data", *args])
    err = capsys.readouterr().err
    assert info.value.code == code, err
    err = err[err.find("error: ") :]  # after the progress bars of what ran
    assert err.startswith("error: ") and len(err.strip().splitlines()) <= 2, err
    assert "Traceback" not in err and "usage:" not in err
    return err


def recordings_source(path) -> list[str]:
    return ["--data.source", "Recordings", "--data.source.path", str(path)]


def h5_source(path) -> list[str]:
    return ["--data.source", f"{{class_path: H5Windows, init_args: {{files: {{train: {path}}}}}}}"]


def test_a_missing_recordings_folder(tmp_path, capsys):
    err = error_of(capsys, *recordings_source(tmp_path / "nowhere"), code=1)
    assert f"recordings folder {tmp_path / 'nowhere'} does not exist" in err and "hint:" in err
    (tmp_path / "file").write_text("x")
    err = error_of(capsys, *recordings_source(tmp_path / "file"), code=1)
    assert f"recordings folder {tmp_path / 'file'} is a file, not a folder" in err


def test_a_horizon_shorter_than_a_frame_is_a_usage_error(recordings, capsys):
    err = error_of(capsys, *recordings_source(recordings), "--data.horizon_s=-1", code=2)
    assert "data.horizon_s must span at least one frame (1/fps = 0.1 s), got -1.0" in err


def test_an_incomplete_recording_is_reported_not_left_out(recordings, capsys):
    (recordings / "rec_3" / "meta.json").unlink()
    err = error_of(capsys, *recordings_source(recordings), code=1)
    assert "1 incomplete recording folder(s): rec_3: meta.json is missing" in err
    assert "hint: an interrupted write or copy?" in err


def test_a_binary_label_file(recordings, capsys):
    (recordings / "rec_2" / "labels.csv").write_bytes(bytes(range(256)))
    err = error_of(capsys, *recordings_source(recordings), code=1)
    assert f"{recordings / 'rec_2' / 'labels.csv'}: not a text CSV" in err


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"skip": ("labels",)}, "missing dataset(s) ['labels']; found keys"),
        ({"rgb": np.zeros((12, 6, 16, 16), np.uint8)}, "rgb has shape (12, 6, 16, 16), expected"),
    ],
)
def test_an_h5_file_without_a_dataset_or_with_the_wrong_shapes(tmp_path, capsys, kwargs, message):
    path = write_h5(tmp_path / "paper.h5", **kwargs)
    err = error_of(capsys, *h5_source(path), code=1)
    assert f"{path}: {message}" in err and "hint: an .h5 window file holds rgb" in err


def test_a_file_that_is_not_hdf5(tmp_path, capsys):
    path = tmp_path / "paper.h5"
    path.write_text("windows")
    assert f"{path}: not a readable HDF5 file" in error_of(capsys, *h5_source(path), code=1)


def test_a_file_that_is_not_a_video(tmp_path, capsys):
    (tmp_path / "walk.mp4").write_text("not a video")
    args = ["--data.source", "Videos", "--data.source.path", str(tmp_path)]
    assert f"{tmp_path / 'walk.mp4'}: OpenCV cannot open it" in error_of(capsys, *args, code=1)
    args[-1] = str(write_h5(tmp_path / "paper.h5"))
    assert "paper.h5: not a video file" in error_of(capsys, *args, code=1)


def test_a_truncated_video_names_the_frame_and_leaves_no_cache_entry(tmp_path, capsys):
    from ttczoo.cache import ttczoo_home

    video = write_video(tmp_path / "cut.avi", 40, fps=10.0)
    video.write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    args = ["--data.source", "Videos", "--data.source.path", str(video)]
    err = error_of(capsys, *args, "--data.source.store_size", "16", code=1)
    assert re.search(r"cut\.avi: decoding stopped at frame \d+ of the 40 the container", err)
    assert "hint: copy or re-encode it again; allow_truncated: true" in err
    assert list((ttczoo_home() / "videos").iterdir()) == []


def test_a_full_disk_says_what_failed_and_what_to_free(recordings, tmp_path, capsys, monkeypatch):
    import ttczoo.data.recordings as recordings_module

    def full_disk(*args):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(recordings_module, "_write_labels", full_disk)
    world = "{class_path: SyntheticWorld, init_args: {num_recordings: 1, duration_s: 1.0}}"
    world = world.replace("}}", ", image_size: 16, stereo: false}}")
    err = error_of(capsys, "--data.source", world, code=1)
    assert re.search(r"rec_0000: writing labels\.csv failed: No space left on device", err)
    assert "hint: free space on that disk" in err


def test_bad_options_and_values_are_usage_errors_named_before_anything_is_read(tmp_path, capsys):
    good, bad = tmp_path / "good.yaml", tmp_path / "bad.yaml"
    good.write_text(f"data:\n  source: {{class_path: Recordings, init_args: {{path: {tmp_path}}}}}")
    bad.write_text("data:\n  source:\n    init_args: {val_fraktion: 0.2}\n")
    err = error_of(capsys, "--config", str(good), "--config", str(bad), code=2)
    assert err.startswith(f"error: {bad}: ") and "'val_fraktion' is not accepted" in err
    assert "hint: see python -m ttczoo data --help" in err
    assert "must be >= 1, got 0" in error_of(capsys, "--data.num_frames", "0", code=2)
    assert "Got value: many" in error_of(capsys, "--data.num_frames", "many", code=2)
    recs = recordings_source(tmp_path)  # never the default world, if an error is missed
    assert "--data.batchsize" in error_of(capsys, *recs, "--data.batchsize", "4", code=2)
    bad.write_text("data: {source: [\n")
    err = error_of(capsys, "--config", str(bad), code=2)
    assert f"--config {bad}: not valid YAML: " in err and "line 2" in err
    missing = tmp_path / "gone.yaml"
    assert f"--config {missing}: no such file" in error_of(capsys, "-c", str(missing), code=2)
    bad.write_text("hello\n")  # YAML, but no mapping of options: once read as {hello: None}
    assert f"--config {bad}: not a YAML mapping" in error_of(capsys, "-c", str(bad), code=2)
    bad.write_text("")
    assert f"--config {bad}: empty" in error_of(capsys, "-c", str(bad), code=2)
