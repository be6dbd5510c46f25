"""``python -m ttczoo sweep``: the options and their errors, --print_commands, exit statuses, and
one real sweep of two tiny fits that is killed after its first run and resumed."""

from __future__ import annotations

import functools
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml

import ttczoo.cli.sweep as sweep_cli
from tests.test_sweep import FakeFit, write_test_metrics
from ttczoo.cli import main
from ttczoo.sweep import RUN_CONFIG, run_sweep

#: The tiny net of tests/conftest.py (TINY_MODEL_ARGS) and its quiet CPU trainer, as a config,
#: so that the grid may sweep model.num_frames; one epoch of 2 batches.
TINY_CONFIG = """
model:
  backbone: resnet8
  backbone_args: {in_channels: 3, image_size: 16}
  head_args: {hidden_features: 8}
  num_frames: 3
data:
  source: {class_path: Recordings, init_args: {path: RECORDINGS}}
  batch_size: 4
trainer:
  accelerator: cpu
  enable_progress_bar: false
  enable_model_summary: false
  max_epochs: 1
  limit_train_batches: 2
  limit_val_batches: 2
test_plots: {enabled: false}
"""


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("base.yaml").write_text("model: {num_frames: 3}\n")
    return tmp_path


@pytest.fixture
def fake_fits(monkeypatch):
    """The command's sweep runs with FakeFit (no real fit); the fake is returned."""
    fit = FakeFit(fail={2})
    monkeypatch.setattr(sweep_cli, "run_sweep", functools.partial(run_sweep, launcher=fit))
    return fit


def test_help_shows_an_example(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "python -m ttczoo sweep --config configs/quickstart.yaml --grid model.num_frames=" in out
    assert "--print_commands" in out
    assert "running.json" in out and "removes nothing" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--config", "missing.yaml", "--grid", "model.a=1"],
            "--config missing.yaml: no such file",
        ),
        (["--config", "base.yaml", "--grid", "model.a="], "--grid model.a: an empty value"),
        (["--config", "base.yaml", "--grid", "model.a=1", "--seeds", "1,a"], "--seeds '1,a'"),
        (["--config", "base.yaml"], "nothing to sweep"),
        (["--config", "base.yaml", "--seeds", "0", "stray"], "unexpected argument 'stray'"),
        (["--config", "base.yaml", "--seeds", "0", "--trainer.logger", "false"], "sets trainer"),
        (["--config", "base.yaml", "--seeds", "0", "--ckpt_path", "x.ckpt"], "sets ckpt_path"),
        (["--config", "base.yaml", "--seeds", "0", "--a.b", "1", "-c", "x.yaml"], "(or -c)"),
    ],
)
def test_usage_errors_exit_2_naming_the_option(in_tmp, capsys, args, message):
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", *args])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err
    assert not (in_tmp / "runs").exists()  # nothing launched or written


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--config", "text.txt"], "error: --config text.txt: not a YAML mapping of options"),
        (["--config", "empty.csv"], "error: --config empty.csv: empty (a YAML mapping"),
        (["--config", "list.yaml"], "error: --config list.yaml: not a YAML mapping of options"),
        (["--config", "bad.yaml"], "error: --config bad.yaml: not valid YAML: "),
        (["--config", "."], "error: --config .: is a folder"),
        (["--config", "zoo:nosuch"], "error: --config zoo:nosuch: unknown zoo entry 'nosuch'"),
        (["--config", "base.yaml", "--out", "/proc/x"], "error: --out /proc/x: cannot write in"),
        (["--config", "base.yaml", "--out", "text.txt"], "error: --out text.txt: is a file"),
        (["--config", "base.yaml", "--out", "text.txt/sw"], "error: --out text.txt/sw: text.txt"),
        (
            ["--config", "base.yaml", "--grid", "model.num_frames=2", "--grid", "model.bogus=1,2"],
            "error: --grid model.bogus: fit refuses the sweep's first run "
            "(model.num_frames=2 model.bogus=1): Subcommand 'fit' does not accept option "
            "'model.bogus'",
        ),
        (
            ["--config", "base.yaml", "--seeds", "0", "--model.bogus", "1"],
            "error: --model.bogus: fit refuses the sweep's first run (seed 0): unrecognized",
        ),
        (["--grid", "model.a=1"], "error: python -m ttczoo sweep: the following arguments are"),
    ],
)
def test_configs_outs_and_keys_fit_refuses_exit_2_before_the_sweep_folder(
    in_tmp, capsys, args, message
):
    Path("text.txt").write_text("hello\n")
    Path("empty.csv").write_text("")
    Path("list.yaml").write_text("- model.num_frames: 2\n")
    Path("bad.yaml").write_text("model: [1\n")
    given = "--grid" in args or "--seeds" in args
    args = [*args, "--print_commands", *([] if given else ["--grid", "model.num_frames=1"])]
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", *args])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and "usage:" not in err
    assert not (in_tmp / "runs").exists() and not list(in_tmp.glob("**/sweep.json"))


def test_print_commands_prints_one_runnable_line_per_unfinished_run(in_tmp, capsys):
    args = ["sweep", "--config", "./base.yaml", "--grid", "data.num_frames=1,2", "--seeds", "0,1"]
    main([*args, "--print_commands", "--trainer.max_epochs", "2"])
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert len(lines) == 4
    out = Path("runs", "sweeps", "base")  # the default: the last config's stem
    for line, (seed, frames) in zip(lines, [(0, 1), (0, 2), (1, 1), (1, 2)]):
        command = shlex.split(line)
        run_yaml = out / f"model.num_frames={frames}" / f"seed{seed}" / RUN_CONFIG
        assert command[1:] == ["-m", "ttczoo", "fit", "--config", "base.yaml", "--config",
                               str(run_yaml), "--trainer.max_epochs", "2"]  # fmt: skip
        config = yaml.safe_load(run_yaml.read_text())
        assert config["model"] == {"num_frames": frames} and config["seed_everything"] == seed
    assert "note: --grid data.num_frames sweeps model.num_frames" in captured.err
    assert "4 of 4 runs unfinished" in captured.err
    # A run finished by its scheduled command is left out next time; a broken one is not.
    write_test_metrics(out / "model.num_frames=2" / "seed0", 0.5)
    (out / "model.num_frames=1" / "seed1" / "test_metrics.json").write_text("{}")
    main([*args, "--print_commands", "--trainer.max_epochs", "2"])
    captured = capsys.readouterr()
    assert len(captured.out.splitlines()) == 3
    assert "note: model.num_frames=1/seed1: its test_metrics.json is not " in captured.err


def test_a_failed_run_makes_exit_status_1_and_another_sweep_in_the_folder_is_refused(
    in_tmp, fake_fits, capsys
):
    args = ["sweep", "--config", "base.yaml", "--grid", "model.num_frames=1,2,3", "--out", "sw"]
    with pytest.raises(SystemExit) as exit_:
        main(args)
    assert exit_.value.code == 1
    assert capsys.readouterr().out.endswith("3 runs: 2 finished, 1 failed\n")
    with pytest.raises(SystemExit, match=r"^error: sw holds another sweep \(its grid differ\)"):
        main([*args[:-3], "model.num_frames=1,2", "--out", "sw"])


def test_an_interrupted_sweep_exits_130(in_tmp, monkeypatch, capsys):
    def interrupted(command, log, echo):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_cli, "run_sweep", functools.partial(run_sweep, launcher=interrupted))
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", "--config", "base.yaml", "--seeds", "0", "--out", "sw"])
    assert exit_.value.code == 130
    assert "[1/1] seed 0: interrupted" in capsys.readouterr().out


def _processes_running(needle: str) -> list[int]:
    """The processes whose command line holds ``needle``."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and needle.encode() in (proc / "cmdline").read_bytes():
                found.append(int(proc.name))
        except OSError:
            pass
    return found


def _wait_for(condition, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while not (result := condition()):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)
    return result


def test_a_real_sweep_killed_after_its_first_run_resumes_with_the_rest(
    tiny_recordings, tmp_path, monkeypatch, capsys
):
    """Two tiny fits, each in its own process; the sweep is SIGKILLed while the second runs (its
    fit dies with it), and the rerun keeps the first run's files and finishes the second."""
    monkeypatch.chdir(tmp_path)
    Path("tiny.yaml").write_text(TINY_CONFIG.replace("RECORDINGS", str(tiny_recordings)))
    args = ["sweep", "--config", "tiny.yaml", "--grid", "model.num_frames=2,3", "--out", "sw",
            "--trainer.limit_test_batches", "2"]  # fmt: skip
    first, second = Path("sw", "model.num_frames=2"), Path("sw", "model.num_frames=3")
    with open("sweep.out", "wb") as out:
        killed = subprocess.Popen(
            [sys.executable, "-m", "ttczoo", *args],
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    try:
        _wait_for((first / "test_metrics.json").is_file, 120, "the first run's test")
        _wait_for(lambda: _processes_running(str(second / RUN_CONFIG)), 30, "the second fit")
    finally:
        os.killpg(killed.pid, signal.SIGKILL)
        killed.wait()
    assert "[1/2] model.num_frames=2: MAE " in Path("sweep.out").read_text()
    # The second fit is in a process group of its own, yet it does not outlive the sweep.
    _wait_for(lambda: not _processes_running(str(second / RUN_CONFIG)), 10, "the orphan's end")
    assert not (second / "test_metrics.json").exists()
    # The dead sweep's lock is left behind; the rerun finds its process gone and takes the run.
    assert json.loads((second / "running.json").read_text())["pid"] == killed.pid
    metrics_mtime = (first / "test_metrics.json").stat().st_mtime_ns
    checkpoints = sorted((first / "checkpoints").iterdir())

    main(args)

    out = capsys.readouterr().out
    assert "sweep sw: 2 runs, 1 finished before" in out
    assert "[1/2] model.num_frames=2: finished before (MAE " in out
    assert "[2/2] model.num_frames=3: MAE " in out and "x constant) in " in out
    assert out.endswith("2 runs: 2 finished, 0 failed\n")
    assert not list(Path("sw").glob("*/running.json"))
    assert (first / "test_metrics.json").stat().st_mtime_ns == metrics_mtime
    assert sorted((first / "checkpoints").iterdir()) == checkpoints
    for folder, frames in ((first, 2), (second, 3)):
        metrics = json.loads((folder / "test_metrics.json").read_text())
        assert metrics["num_frames"] == frames and metrics["model"]["count"] > 0
        assert (folder / "config.yaml").is_file() and (folder / "log.txt").stat().st_size > 0
        assert list((folder / "checkpoints").glob("best-*.ckpt"))
    record = json.loads(Path("sw", "sweep.json").read_text())
    assert [r["dir"] for r in record["runs"]] == [first.name, second.name]
    assert record["overrides"] == ["--trainer.limit_test_batches", "2"]
    # Killed after training, before its test wrote test_metrics.json: the rerun goes on from
    # the run's last.ckpt (trains nothing more) and tests it.
    (second / "test_metrics.json").unlink()
    weights = torch.load(second / "checkpoints" / "last.ckpt", weights_only=True)["state_dict"]
    main(args)
    assert "[2/2] model.num_frames=3: MAE " in capsys.readouterr().out
    log = (second / "log.txt").read_text()
    assert f"resuming from {second / 'checkpoints' / 'last.ckpt'} (epoch 0, step 2)" in log
    resumed = torch.load(second / "checkpoints" / "last.ckpt", weights_only=True)
    assert resumed["global_step"] == 2  # nothing trained again
    assert all(torch.equal(resumed["state_dict"][k], v) for k, v in weights.items())
    assert json.loads((second / "test_metrics.json").read_text())["model"]["count"] > 0
