"""Reading run, sweep and summary folders (ttczoo/report/runs.py)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from tests.report.helpers import DATA, windows, write_run, write_sweep
from ttczoo.report.runs import (
    check_out_dir,
    default_label,
    load_runs,
    parse_input,
    read_errors,
    read_summary,
    summary_json,
)


def test_a_run_folder_its_default_label_and_its_errors(tmp_path):
    write_run(tmp_path / "run", num_frames=3, seed=2, error_s=0.25)
    (run,), notes = load_runs([tmp_path / "run"])
    assert notes == []
    assert (run.label, run.method) == (
        "resnet8+concat+regression",
        "resnet8+concat+regression, 3 frames",
    )
    assert (run.num_frames, run.seed, run.data, run.split) == (3, 2, DATA, "test")
    assert run.model["mae"] == pytest.approx(0.25)
    errors = read_errors(run)
    recs, ends, _ = windows(3)
    assert set(errors) == set(zip(recs, ends.tolist()))
    assert np.allclose(list(errors.values()), 0.25, atol=1e-4)  # the CSV's 4 decimals


def test_default_label_drops_only_the_runs_own_frames():
    assert default_label("resnet8+concat+regression, 6 frames", 6) == "resnet8+concat+regression"
    assert default_label("tiny, 1 frame", 1) == "tiny"
    assert default_label("tiny, 6 frames", 3) == "tiny, 6 frames"
    assert default_label("cv-box", 6) == "cv-box"


def test_label_equals_path_and_paths_with_an_equals_sign(tmp_path, monkeypatch):
    sweep_run = tmp_path / "model.num_frames=2" / "seed0"
    write_run(sweep_run, num_frames=2)
    assert parse_input(str(sweep_run)) == (None, sweep_run)  # it exists: a path
    assert parse_input("ResNet=runs/x") == ("ResNet", Path("runs/x"))
    (run,), _ = load_runs([f"ResNet-8={sweep_run}"])
    assert run.label == "ResNet-8"
    with pytest.raises(ValueError, match="empty label"):
        parse_input("=runs/x")
    with pytest.raises(FileNotFoundError, match="nope: no such file"):
        load_runs(["A=nope"])


def test_a_folder_of_runs_is_read_recursively_in_order(tmp_path):
    for method in ("cv-box", "constant", "cv-oracle"):
        write_run(tmp_path / "baselines" / method, method=method, seed=None)
    (tmp_path / "baselines" / "empty").mkdir()
    runs, _ = load_runs([tmp_path])
    assert [r.label for r in runs] == ["constant", "cv-box", "cv-oracle"]
    with pytest.raises(ValueError, match="no run folder"):
        load_runs([tmp_path / "baselines" / "empty"])


def test_a_sweep_its_labels_and_unfinished_runs(tmp_path):
    sweep = write_sweep(
        tmp_path / "lr_sweep",
        frames=(2, 3),
        seeds=(0, 1),
        extra={"model.optimizer.init_args.lr": 0.001},
        unfinished=("model.num_frames=3,model.optimizer.init_args.lr=0.001/seed1",),
    )
    runs, notes = load_runs([sweep])
    assert [(r.label, r.num_frames, r.seed) for r in runs] == [
        ("lr_sweep model.optimizer.init_args.lr=0.001", 2, 0),
        ("lr_sweep model.optimizer.init_args.lr=0.001", 2, 1),
        ("lr_sweep model.optimizer.init_args.lr=0.001", 3, 0),
    ]
    (note,) = notes
    assert (
        "1 of 4 runs unfinished" in note and "=3,model.optimizer.init_args.lr=0.001/seed1" in note
    )
    (labelled, *_), _ = load_runs([f"fast={sweep}"])
    assert labelled.label == "fast model.optimizer.init_args.lr=0.001"


def test_a_sweep_with_no_finished_run_is_an_error(tmp_path):
    sweep = write_sweep(
        tmp_path / "s", frames=(2,), seeds=(0,), unfinished=("model.num_frames=2/seed0",)
    )
    with pytest.raises(ValueError, match="none of its 1 runs has finished"):
        load_runs([sweep])


def test_runs_must_share_data_horizon_and_buckets(tmp_path):
    a = write_run(tmp_path / "a")
    b = write_run(tmp_path / "b", method="other", data="another world")
    with pytest.raises(ValueError, match=r"runs .*a and .*b differ in data.*allow_mixed_data"):
        load_runs([a, b])
    runs, notes = load_runs([a, b], allow_mixed_data=True)
    assert len(runs) == 2 and "differ in data" in notes[0]
    c = write_run(tmp_path / "c", method="other", horizon_s=5.0, edges=(0, 1, 2, 3, 4, 5))
    with pytest.raises(ValueError, match="differ in horizon_s"):
        load_runs([a, c], allow_mixed_data=True)


def test_data_id_is_the_identity_when_every_run_has_one(tmp_path):
    """The same data at another path (data differs, data_id not) is comparable; other split
    settings (data the same, data_id not) are not; without a data_id on every run, data is."""
    a = write_run(tmp_path / "a", method="a", data="recs at /abs/recs", data_id="0123456789ab")
    b = write_run(tmp_path / "b", method="b", data="recs at ../recs", data_id="0123456789ab")
    runs, notes = load_runs([a, b])
    assert len(runs) == 2 and notes == []
    c = write_run(tmp_path / "c", method="c", data="recs at /abs/recs", data_id="ba9876543210")
    with pytest.raises(
        ValueError,
        match=r"runs .*a and .*c differ in data_id: '0123456789ab' vs 'ba9876543210' \(data "
        r"'recs at /abs/recs' vs 'recs at /abs/recs'\) \(--allow_mixed_data",
    ):
        load_runs([a, c])
    old = write_run(tmp_path / "old", method="old", data="recs at /abs/recs")  # no data_id
    assert len(load_runs([a, old])[0]) == 2
    with pytest.raises(ValueError, match=r"differ in data: 'recs at /abs/recs' vs 'recs at \.\."):
        load_runs([old, b])


def test_a_run_or_sweep_folder_holding_a_runs_json_is_read_as_the_run_or_sweep(tmp_path):
    other = write_run(tmp_path / "other", method="other")
    summary = summary_json(load_runs([other])[0])
    sweep = write_sweep(tmp_path / "s", frames=(2,), seeds=(0,))
    (sweep / "runs.json").write_text(summary)  # a report written into the sweep's folder
    run = write_run(tmp_path / "r", method="mine")
    (run / "runs.json").write_text(summary)
    assert [r.method for r in load_runs([sweep])[0]] == ["resnet8+concat+regression, 2 frames"]
    assert [r.method for r in load_runs([run])[0]] == ["mine, 6 frames"]
    report = tmp_path / "report"
    report.mkdir()
    (report / "runs.json").write_text(summary)
    assert [r.method for r in load_runs([report])[0]] == ["other, 6 frames"]


def test_an_out_dir_that_is_an_input_or_inside_a_run_or_sweep_input_is_refused(tmp_path):
    sweep = write_sweep(tmp_path / "s", frames=(2,), seeds=(0,))
    run = write_run(tmp_path / "runs" / "r", method="mine")
    for inputs, out, message in [
        ([f"A={sweep}"], sweep, f"--out {sweep} is the sweep folder {sweep} given as input"),
        ([sweep], sweep / "report", "is inside the sweep folder"),
        ([run / "test_metrics.json"], run / "rep", f"is inside the run folder {run} given"),
        ([tmp_path / "runs"], tmp_path / "runs", f"is the input {tmp_path / 'runs'}; choose"),
    ]:
        with pytest.raises(ValueError, match=re.escape(message)):
            check_out_dir([str(i) for i in inputs], out)
    check_out_dir([str(tmp_path / "runs")], tmp_path / "runs" / "report")  # a folder of runs
    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "runs.json").write_text("{}")
    check_out_dir([str(tmp_path / "rep")], tmp_path / "rep")  # a summary: re-rendered in place
    check_out_dir([str(tmp_path / "rep" / "runs.json")], tmp_path / "rep")


def test_bad_files_are_named(tmp_path):
    run = write_run(tmp_path / "run")
    doc = json.loads((run / "test_metrics.json").read_text())
    (run / "test_metrics.json").write_text(json.dumps({**doc, "format": "other/1"}))
    with pytest.raises(ValueError, match="test_metrics.json: expected format"):
        load_runs([run])
    del doc["horizon_s"]
    (run / "test_metrics.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="test_metrics.json: no 'horizon_s'"):
        load_runs([run])
    short = write_run(tmp_path / "short")
    lines = (short / "test_predictions.csv").read_text().splitlines()
    (short / "test_predictions.csv").write_text("\n".join(lines[:-1]) + "\n")
    (r,), _ = load_runs([short])
    with pytest.raises(ValueError, match="test_predictions.csv: 179 windows with a target"):
        read_errors(r)


def test_a_summary_round_trips_every_field_but_the_predictions(tmp_path):
    write_sweep(tmp_path / "s", frames=(2, 3), seeds=(0,))
    write_run(tmp_path / "s2" / "cv", method="cv-box", seed=None, error_s=np.nan,  # NaN MAE
              checkpoint="ckpts/best.ckpt", data_id="abcdefabcdef")  # fmt: skip
    runs, _ = load_runs([tmp_path / "s", tmp_path / "s2"])
    (tmp_path / "runs.json").write_text(summary_json(runs))
    back = read_summary(tmp_path / "runs.json")
    assert [r.predictions for r in back] == [None] * 3
    assert back[0].data_id is None and back[0].checkpoint is None
    assert (back[2].data_id, back[2].checkpoint) == ("abcdefabcdef", "ckpts/best.ckpt")
    for a, b in zip(runs, back):
        assert a.to_json() == b.to_json()
    assert np.isnan(back[2].model["mae"])
    assert summary_json(back) == summary_json(runs)
    assert load_runs([tmp_path])[0][0].to_json() == runs[0].to_json()  # the folder: the summary


def test_a_runs_other_test_results_below_it_are_named_not_read(tmp_path):
    """``<run>/test/<checkpoint>/`` (``test`` of another checkpoint) is not the run's result."""
    write_run(tmp_path / "run", error_s=0.25)
    write_run(tmp_path / "run" / "test" / "last", error_s=0.5)
    (run,), notes = load_runs([tmp_path / "run"])
    assert run.model["mae"] == pytest.approx(0.25)
    assert len(notes) == 1 and notes[0].startswith(f"{tmp_path / 'run' / 'test' / 'last'}: test ")
    (again,), notes = load_runs([tmp_path / "run" / "test" / "last"])
    assert again.model["mae"] == pytest.approx(0.5) and notes == []
