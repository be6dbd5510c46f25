"""``python -m ttczoo report`` (ttczoo/cli/report.py): every file, printed tables, errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from tests.report.helpers import write_run, write_sweep
from ttczoo.cli import main


@pytest.fixture
def inputs(tmp_path):
    sweep = write_sweep(
        tmp_path / "frames",
        frames=(2, 3, 4),
        seeds=(0, 1),
        unfinished=("model.num_frames=4/seed1",),
    )
    for method, error_s in (("constant", None), ("cv-box", 0.8)):
        write_run(tmp_path / "baselines" / method, method=method, seed=None, error_s=error_s or 0.0)
    return [f"ResNet-8={sweep}", str(tmp_path / "baselines")]


def _picture(path) -> np.ndarray:
    with Image.open(path) as image:
        assert image.format == "PNG"
        return np.asarray(image.convert("RGB"))


def test_writes_every_file_and_prints_the_tables(inputs, tmp_path, capsys):
    out = tmp_path / "report"
    main(["report", *inputs, "--out", str(out), "--bootstrap", "100"])
    printed = capsys.readouterr().out
    files = {
        "table_i.md", "table_i.csv", "table_i.png", "table_ii.md", "table_ii.csv",
        "table_iii.md", "table_iii.csv", "table_iii.png", "bootstrap.md", "bootstrap.csv",
        "runs.json",
    }  # fmt: skip
    assert {p.name for p in out.iterdir()} == files
    for name in ("table_i", "table_ii", "table_iii"):
        assert (out / f"{name}.md").read_text() in printed
    assert "note: " in printed and "1 of 6 runs unfinished" in printed
    assert printed.rstrip().splitlines()[-1].startswith(f"wrote 11 files into {out}: table_i.md")
    assert "| ResNet-8 (4 frames) | 4 |" in (out / "table_ii.md").read_text()
    assert len(json.loads((out / "runs.json").read_text())["runs"]) == 5 + 2
    for png in ("table_i.png", "table_iii.png"):
        pixels = _picture(out / png)
        assert pixels.shape[0] > 300 and pixels.shape[1] > 600
        assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50  # lines, bars, text


def test_a_summary_rerenders_without_a_bootstrap_and_stale_files_go(inputs, tmp_path, capsys):
    out = tmp_path / "report"
    main(["report", *inputs, "--out", str(out), "--bootstrap", "20"])
    first = (out / "table_ii.md").read_text()
    capsys.readouterr()
    main(["report", str(out / "runs.json"), "--out", str(out)])
    printed = capsys.readouterr().out
    assert (out / "table_ii.md").read_text() == first
    assert not (out / "bootstrap.md").exists() and not (out / "bootstrap.csv").exists()
    assert printed.count("note: ") == 1 and "no predictions (a runs.json holds none)" in printed
    new = write_run(tmp_path / "new", method="new", num_frames=3, error_s=0.2)
    main(["report", str(out / "runs.json"), str(new), "--out", str(out), "--bootstrap", "20"])
    printed = capsys.readouterr().out
    assert "note: cv-box: no predictions, no bootstrap" in printed
    assert "note: ResNet-8 (2 frames): no predictions, no bootstrap" in printed
    assert not (out / "bootstrap.md").exists()  # one row with predictions: no pair


def test_mixed_data_is_an_error_unless_allowed(tmp_path, capsys):
    write_run(tmp_path / "a", method="a")
    write_run(tmp_path / "b", method="b", data="another world")
    with pytest.raises(SystemExit, match=r"^error: runs .*a and .*b differ in data"):
        main(["report", str(tmp_path), "--out", str(tmp_path / "r")])
    main(["report", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "r"),
          "--allow_mixed_data", "true"])  # fmt: skip
    printed = capsys.readouterr().out
    assert "a and b: different data, no bootstrap" in printed
    assert (
        "test split of synthetic world v3" in printed and "test split of another world" in printed
    )


def test_usage_errors_exit_2(tmp_path, capsys):
    for argv in (["report", str(tmp_path / "missing")], ["report", "x", "--bootstrap", "-1"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2
    assert "missing: no such file or folder" in capsys.readouterr().err


def test_an_out_inside_a_sweep_given_as_input_exits_2_writing_nothing(tmp_path, capsys):
    sweep = write_sweep(tmp_path / "frames", frames=(2, 3), seeds=(0,))
    with pytest.raises(SystemExit) as e:
        main(["report", str(sweep), "--out", str(sweep / "report")])
    assert e.value.code == 2
    assert f"--out {sweep / 'report'} is inside the sweep folder {sweep}" in capsys.readouterr().err
    assert not (sweep / "report").exists()


def test_reading_runs_needs_neither_torch_nor_lightning():
    code = (
        "import sys, ttczoo.cli.report, ttczoo.report;"
        "print(sorted(m for m in ('torch', 'lightning') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


def _exit(argv: list[str], capsys) -> tuple[int, str]:
    """The exit status of ``main(argv)``, which must fail, and its error line(s)."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    if isinstance(e.value.code, str):  # SystemExit("error: ..."): Python prints it, exit 1
        return 1, e.value.code
    return e.value.code, capsys.readouterr().err


def test_bad_arguments_are_one_line_without_the_usage_block(tmp_path, capsys):
    code, err = _exit(["report", str(tmp_path), "--bootstrap", "x"], capsys)
    assert code == 2 and err.startswith("error: python -m ttczoo report: argument --bootstrap")
    assert "usage:" not in err


def test_an_out_that_cannot_be_written_exits_2_before_reading(inputs, tmp_path, capsys):
    (tmp_path / "file").write_text("")
    for out, message in (
        (tmp_path / "file", f"--out {tmp_path / 'file'}: is a file, not a folder"),
        ("/proc/x", "--out /proc/x: cannot write in /proc"),
    ):
        code, err = _exit(["report", *inputs, "--out", str(out)], capsys)
        assert code == 2 and err.startswith(f"error: {message}")


@pytest.mark.parametrize("bootstrap", ["0", "20"])
@pytest.mark.parametrize("broken", ["empty", "missing"])
def test_a_run_without_its_predictions_is_a_data_error_writing_nothing(
    tmp_path, capsys, broken, bootstrap
):
    write_run(tmp_path / "a", method="a")
    predictions = write_run(tmp_path / "b", method="b") / "test_predictions.csv"
    if broken == "empty":
        predictions.write_text("")
    else:
        predictions.unlink()
    out = tmp_path / "report"
    argv = ["report", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(out)]
    code, err = _exit([*argv, "--bootstrap", bootstrap], capsys)
    assert code == 1 and err.startswith(f"error: {predictions}: ")
    assert not out.exists()  # no table_ii/table_iii without runs.json


def test_a_failure_while_writing_leaves_the_previous_report(inputs, tmp_path, monkeypatch, capsys):
    import ttczoo.report.compose

    out = tmp_path / "report"
    main(["report", *inputs, "--out", str(out), "--bootstrap", "0"])
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def broken_plot(rows, path):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ttczoo.report.compose, "plot_buckets", broken_plot)
    with pytest.raises(SystemExit):
        main(["report", *inputs[:1], "--out", str(out), "--bootstrap", "0"])
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # no hidden folder left


def test_an_out_inside_a_run_found_below_an_input_exits_2_writing_nothing(tmp_path, capsys):
    write_run(tmp_path / "rr" / "constant", method="constant", seed=None)
    write_run(tmp_path / "rr" / "cv-box", method="cv-box", seed=None, error_s=0.8)
    sweep = write_sweep(tmp_path / "rr" / "frames", frames=(2, 3), seeds=(0,))
    for out, kind, folder in (
        (tmp_path / "rr" / "constant", "is the run", tmp_path / "rr" / "constant"),
        (tmp_path / "rr" / "cv-box" / "r", "is inside the run", tmp_path / "rr" / "cv-box"),
        (sweep / "report", "is inside the sweep", sweep),
    ):
        code, err = _exit(["report", str(tmp_path / "rr"), "--out", str(out)], capsys)
        assert code == 2 and err.startswith(f"error: --out {out} {kind} folder {folder}")
    assert sorted(p.name for p in (tmp_path / "rr" / "constant").iterdir()) == [
        "test_metrics.json",
        "test_predictions.csv",
    ]
    assert not (tmp_path / "rr" / "cv-box" / "r").exists() and not (sweep / "report").exists()


def test_a_run_given_twice_is_named_as_such(tmp_path, capsys):
    run = write_run(tmp_path / "rr" / "a", method="a")
    out = str(tmp_path / "report")
    code, err = _exit(["report", str(run), str(run), "--out", out], capsys)
    assert code == 2 and err.startswith(f"error: input {run} is given twice")
    code, err = _exit(["report", str(tmp_path / "rr"), str(run), "--out", out], capsys)
    assert code == 2
    assert err.startswith(f"error: the run {run} is read from two inputs, {tmp_path / 'rr'} and")
    assert not (tmp_path / "report").exists()
