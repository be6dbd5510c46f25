"""``python -m ttczoo baseline`` (ttczoo/cli/baseline.py): the methods table on a config's data."""

from __future__ import annotations

import pytest

from tests.data.helpers import write_h5
from tests.world.helpers import TINY_WORLD
from ttczoo.cli import main


@pytest.fixture
def world_home(tmp_path_factory, monkeypatch):
    home = tmp_path_factory.mktemp("home")
    TINY_WORLD.generate(
        home / "worlds" / f"synth-{TINY_WORLD.cache_key()}", progress=False, workers=1
    )
    monkeypatch.setenv("TTCZOO_HOME", str(home))
    return home


def _world_args() -> list[str]:
    args = ["--data.source", "SyntheticWorld"]
    for key, value in TINY_WORLD.params().items():
        if key in (
            "seed",
            "num_recordings",
            "duration_s",
            "image_size",
            "encounter_rate_hz",
            "lateral_offset_m",
            "react_p",
        ):
            args += [f"--data.source.{key}", str(value)]
    return args


def _usage_error(argv: list[str], capsys) -> str:
    """The stderr of ``main(argv)``, which must exit 2."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--detection", "maybe"], "argument --detection: expected true or false"),
        (["--person_height_m", "-1"], "argument --person_height_m: must be positive, got -1"),
        (["--min_iou", "5"], "argument --min_iou: must be in [0, 1], got 5"),
        (["--distance_noise_m", "-0.1"], "argument --distance_noise_m: must be 0 or more"),
        (["--split", "dev"], "argument --split: invalid choice: 'dev'"),
        (["--methods", "cv-boxx"], "--methods cv-boxx: unknown method; choose from constant,"),
        (["--models", "resnet8_concat6.synht"], "--models resnet8_concat6.synht: unknown zoo"),
    ],
)
def test_bad_values_are_usage_errors_naming_the_option_before_any_data(args, message, capsys):
    err = _usage_error(["baseline", "--data.source", "SyntheticWorld", *args], capsys)
    assert err.startswith("error: ") and message in err
    assert "usage:" not in err  # one line, not argparse's usage block
    if "cv-boxx" in args:
        assert "hint: did you mean cv-box?" in err
    if "--models" in args:
        assert "did you mean resnet8_concat6.synth" in err


def test_without_a_data_source_it_says_how_to_give_one(capsys):
    err = _usage_error(["baseline", "--methods", "constant"], capsys)
    assert err.startswith("error: no data given")
    assert "--config" in err and "--data.source" in err


def test_an_out_that_cannot_be_written_exits_2_before_any_work(tmp_path, capsys):
    source = ["baseline", "--data.source", "SyntheticWorld"]  # no world: it fails first
    (tmp_path / "file").write_text("")
    (tmp_path / "bo").mkdir()
    (tmp_path / "bo" / "cv-box").write_text("")  # a later method's folder is a file
    for out, message in (
        ("/proc/x", "--out /proc/x: cannot write in /proc"),
        (tmp_path / "file", f"--out {tmp_path / 'file'}: is a file, not a folder"),
        (tmp_path / "file" / "x", f"{tmp_path / 'file'} is a file, not a folder"),
        (tmp_path / "bo", f"{tmp_path / 'bo' / 'cv-box'} (cv-box's run folder) is a file"),
    ):
        assert message in _usage_error([*source, "--out", str(out)], capsys)
    assert [p.name for p in (tmp_path / "bo").iterdir()] == ["cv-box"]  # no constant/ made


def test_every_method_is_a_row_beside_the_constant_baseline(world_home, capsys):
    main(["baseline", *_world_args(), "--model.num_frames", "3"])
    out = capsys.readouterr().out
    assert "3 frames a window" in out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[3:]}
    assert set(rows) == {"constant", "cv-box", "cv-lidar", "cv-oracle"}
    assert rows["constant"][5] == "1.00"  # the ratio to itself
    assert len({r[1] for r in rows.values()}) == 1  # the same windows for every method


def test_out_writes_a_run_folder_per_method_with_the_printed_figures(world_home, tmp_path, capsys):
    import csv
    import json

    main(["baseline", *_world_args(), "--model.num_frames", "3", "--out", str(tmp_path / "b")])
    out = capsys.readouterr().out
    printed = {line.split()[0]: float(line.split()[2]) for line in out.splitlines()[3:7]}
    for method, mae in printed.items():
        metrics = json.loads((tmp_path / "b" / method / "test_metrics.json").read_text())
        assert metrics["method"] == method and metrics["num_frames"] == 3
        assert metrics["architecture"] is None and metrics["seed"] is None
        assert (
            metrics["data_id"]
            == json.loads((tmp_path / "b" / "constant" / "test_metrics.json").read_text())[
                "data_id"
            ]
        )
        assert metrics["model"]["mae"] == pytest.approx(mae, abs=5e-4)  # printed to 3 decimals
        assert metrics["constant"]["mae"] == pytest.approx(printed["constant"], abs=5e-4)
        with open(tmp_path / "b" / method / "test_predictions.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        assert len(rows) == metrics["model"]["count"]
        errors = [abs(float(r["ttc_s_pred"]) - float(r["ttc_s"])) for r in rows]
        assert sum(errors) / len(errors) == pytest.approx(metrics["model"]["mae"], abs=1e-4)


def test_a_chosen_method_and_its_errors(world_home, tmp_path, capsys):
    main(["baseline", *_world_args(), "--methods", "cv-box"])
    assert [line.split()[0] for line in capsys.readouterr().out.splitlines()[3:]] == ["cv-box"]
    with pytest.raises(SystemExit) as e:
        main(["baseline", *_world_args(), "--methods", "cv-magic"])
    assert e.value.code == 2 and "--methods cv-magic: unknown method" in capsys.readouterr().err
    path = write_h5(tmp_path / "w.h5")
    source = ["--data.source", "H5Windows", "--data.source.files", f"{{test: {path}}}"]
    with pytest.raises(SystemExit, match="needs recordings with person boxes"):
        main(["baseline", *source, "--methods", "cv-lidar", "--model.num_frames", "2"])


def test_zoo_entries_are_rows_on_the_same_windows(world_home, tmp_path, monkeypatch, capsys):
    from tests.zoo.helpers import write_tiny_entry

    zoo = tmp_path / "zoo"
    zoo.mkdir()
    write_tiny_entry(zoo)  # a tiny 2-frame TTCNet (random weights): a row like any method
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(zoo))
    args = [*_world_args(), "--model.num_frames", "2", "--methods", "constant"]
    main(["baseline", *args, "--models", "resnet8_concat2.tiny"])
    rows = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines()[3:]}
    assert set(rows) == {"constant", "resnet8_concat2.tiny"}
    assert rows["constant"][1] == rows["resnet8_concat2.tiny"][1]  # the same windows
    with pytest.raises(SystemExit, match="reads 2 frames, the table's windows have 3"):
        main(
            [
                "baseline",
                *_world_args(),
                "--model.num_frames",
                "3",
                "--models",
                "resnet8_concat2.tiny",
            ]
        )
    with pytest.raises(SystemExit, match="needs --data.source Benchmark"):
        main(["baseline", *args, "--models", "benchmark"])


def test_an_entry_is_scored_on_the_benchmark_rendered_at_its_input_size(world_home, monkeypatch):
    import dataclasses
    from types import SimpleNamespace

    from ttczoo.cli.baseline import entry_frames
    from ttczoo.data.datamodule import ClipDataModule
    from ttczoo.world import WORLD_VERSION, Benchmark
    from ttczoo.world.benchmark import BENCHMARKS, DataBenchmark

    tiny = DataBenchmark("tiny-synth", 3, TINY_WORLD, world_version=WORLD_VERSION)
    monkeypatch.setitem(BENCHMARKS, tiny.label, tiny)
    data = ClipDataModule(Benchmark("tiny-synth"), num_frames=2)
    data.prepare_data()
    windows = data.windows("test")

    def net(size):
        return SimpleNamespace(input_spec=SimpleNamespace(image_size=(size, size)))

    own = entry_frames(net(16), data).read(windows, 0, "left")
    larger = entry_frames(net(24), data).read(windows, 0, "left")  # generated on first use
    assert own.shape[-3:-1] == (16, 16) and larger.shape[-3:-1] == (24, 24)
    assert own.shape[0] == larger.shape[0] == 2
    # other sources: their own frames, whatever the net's size
    world = ClipDataModule(dataclasses.replace(TINY_WORLD), num_frames=2)
    assert entry_frames(net(24), world).read(windows, 0, "left").shape[-3:-1] == (16, 16)


def test_detection_scores_trackers_by_their_alarm_rule_on_every_window(world_home, capsys):
    import numpy as np

    from ttczoo.baselines import evaluate_detection, forecasts
    from ttczoo.data.datamodule import ClipDataModule

    main(["baseline", *_world_args(), "--methods", "cv-oracle", "--detection", "true"])
    out = capsys.readouterr().out
    assert "near-collision detection within 6 s, every window of the test split" in out
    detection_table = out.split("near-collision detection")[1]
    row = next(r.split() for r in detection_table.splitlines() if r.startswith("cv-oracle "))
    data = ClipDataModule(TINY_WORLD)
    found = evaluate_detection(data, ["cv-oracle"])["cv-oracle"]
    windows = data.windows("test", with_targets_only=False)
    predicted, _ = forecasts(data, "cv-oracle", every_window=True)
    event = windows.event
    # An alarm is any crossing forecast within the horizon (a forecast of the horizon is none).
    recall = float(np.mean(predicted[event] < 6.0))
    assert found["recall"] == pytest.approx(recall) and found["positives"] == event.sum()
    assert found["negatives"] == windows.event_free.sum()
    assert row[1] == str(int(event.sum())) and row[5] == f"{recall:.3f}"
    with pytest.raises(ValueError, match="not a detector"):
        evaluate_detection(data, ["constant"])
