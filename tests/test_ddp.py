"""Lightning DDP on the CPU (gloo, 2 processes): ``fit``, ``test`` and ``predict`` run, and the test
figures and predictions of the two processes together equal one process's on the same checkpoint
and data, exactly (the metrics are sum states, and evaluation gives every window to exactly one
rank)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import QUIET_TRAINER_ARGS, TINY_MODEL_ARGS
from ttczoo.cli import main

REPO = Path(__file__).resolve().parents[1]


def _args(recordings: Path) -> list[str]:
    return [
        "--data.source",
        "Recordings",
        "--data.source.path",
        str(recordings),
        *TINY_MODEL_ARGS,
        "--data.batch_size",
        "4",
        *QUIET_TRAINER_ARGS,
        "--test_plots.enabled",
        "false",
    ]


def _table(out: str) -> list[str]:
    """The printed bucket table, from its header to the MAE line (sample counts included)."""
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("bucket (s)"))
    end = next(i for i, line in enumerate(lines) if line.startswith("MAE ± std"))
    return lines[start : end + 1]


def _ttczoo(args: list[str], *, cwd: Path) -> subprocess.CompletedProcess:
    """``python -m ttczoo ARGS`` in a process of its own (DDP launches its ranks from it)."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "WANDB_MODE": "disabled"}
    done = subprocess.run(
        [sys.executable, "-m", "ttczoo", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def test_ddp_fit_test_and_predict_give_the_single_process_figures(
    tiny_recordings, tmp_path, capsys
):
    fit = [
        "fit",
        *_args(tiny_recordings),
        "--trainer.strategy",
        "ddp",
        "--trainer.devices",
        "2",
        "--trainer.max_epochs",
        "1",
        "--trainer.limit_train_batches",
        "2",
        "--trainer.limit_val_batches",
        "1",
        "--trainer.num_sanity_val_steps",
        "0",
        "--trainer.logger",
        "{class_path: CSVLogger, init_args: {save_dir: runs, name: ddp}}",
        "--test_after_fit",
        "true",
    ]
    done = _ttczoo(fit, cwd=tmp_path)
    run = tmp_path / "runs" / "ddp" / "version_0"
    two = json.loads((run / "test_metrics.json").read_text())
    assert two["model"]["count"] > 0
    # The same checkpoint scored by one process.
    test = ["test", *_args(tiny_recordings), "--ckpt_path", two["checkpoint"]]
    test += ["--test_results.output", str(tmp_path / "one")]
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp_path)
        main(test)
    one = json.loads((tmp_path / "one" / "test_metrics.json").read_text())
    assert two["model"] == one["model"] and two["constant"] == one["constant"]
    # The module's own figures (its metrics' states summed over the ranks): no window twice.
    assert _table(done.stdout) == _table(capsys.readouterr().out)
    with (
        open(run / "test_predictions.csv") as a,
        open(tmp_path / "one" / "test_predictions.csv") as b,
    ):
        assert sorted(a.readlines()) == sorted(b.readlines())  # every window, once
    # predict under DDP: the ranks' windows gathered into one CSV, the one process's exactly.
    predict = ["predict", *_args(tiny_recordings), "--ckpt_path", two["checkpoint"]]
    files = {}
    for name, ddp in (
        ("two", ["--trainer.strategy", "ddp", "--trainer.devices", "2"]),
        ("one", []),
    ):
        files[name] = tmp_path / f"predictions_{name}.csv"
        _ttczoo([*predict, *ddp, "--prediction_writer.output", str(files[name])], cwd=tmp_path)
    lines = files["two"].read_text().splitlines()
    assert len(lines) > 10 and lines == files["one"].read_text().splitlines()
