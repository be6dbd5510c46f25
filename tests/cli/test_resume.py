"""Resuming a training run (ttczoo/cli/train.py, ttczoo/callbacks.py TTCCheckpoint): a run killed
with SIGKILL mid-epoch and resumed with ``--ckpt_path last`` ends with the uninterrupted run's
weights and figures, bit for bit, in the same run folder; ``last.ckpt`` is the last step; a full
disk keeps the previous checkpoint; a non-finite loss stops naming where.
"""

from __future__ import annotations

import csv
import errno
import os
import signal
import subprocess
import sys
from pathlib import Path

import lightning as L
import pytest
import torch

from tests.conftest import QUIET_TRAINER_ARGS, TINY_MODEL_ARGS
from ttczoo.cli import main

REPO = Path(__file__).resolve().parents[2]
KILL_AT_STEP = 7  # epoch 1 (4 steps an epoch), after the mid-epoch last.ckpt of step 6


class KillAt(L.Callback):
    """SIGKILLs its own process at the end of training step ``step``: no handler, no cleanup."""

    def __init__(self, step: int) -> None:
        self.step = step

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if trainer.global_step == self.step:
            os.kill(os.getpid(), signal.SIGKILL)


def _fit_args(recordings: Path, runs: Path) -> list[str]:
    """Two epochs of 4 steps, dropout and augmentation on, last.ckpt every 3 steps."""
    return [
        "fit",
        "--data.source",
        "Recordings",
        "--data.source.path",
        str(recordings),
        *TINY_MODEL_ARGS,
        "--model.head_args",
        "{hidden_features: 8, dropout: 0.3}",
        "--model.optimizer",
        "{class_path: torch.optim.AdamW, init_args: {lr: 0.003}}",
        "--model.lr_scheduler",
        "{class_path: torch.optim.lr_scheduler.StepLR, init_args: {step_size: 1, gamma: 0.5}}",
        "--data.batch_size",
        "4",
        "--data.colour_jitter",
        "0.3",
        *QUIET_TRAINER_ARGS,
        "--trainer.max_epochs",
        "2",
        "--trainer.limit_train_batches",
        "4",
        "--trainer.limit_val_batches",
        "2",
        "--trainer.logger",
        f"{{class_path: CSVLogger, init_args: {{save_dir: {runs}, name: r}}}}",
        "--checkpoint.last_every_n_steps",
        "3",
        "--seed_everything",
        "1",
    ]


def _step(path: Path) -> int:
    return torch.load(path, map_location="cpu", weights_only=True)["global_step"]


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=True)["state_dict"]


def _val_mae(run: Path) -> list[tuple[str, str]]:
    with open(run / "metrics.csv", newline="") as f:
        return [(r["epoch"], r["val/mae"]) for r in csv.DictReader(f) if r.get("val/mae")]


@pytest.fixture(scope="module")
def killed_and_resumed(tmp_path_factory):
    """The uninterrupted run, and a run SIGKILLed at step 7 then resumed with --ckpt_path last."""
    from tests.conftest import write_tiny_recordings

    root = tmp_path_factory.mktemp("resume")
    recordings = write_tiny_recordings(root / "recordings")
    env = {**os.environ, "TTCZOO_HOME": str(root / "home"), "PYTHONPATH": str(REPO)}
    env["WANDB_MODE"] = "disabled"
    args = _fit_args(recordings, root / "killed")
    kill = ["--trainer.callbacks", f"{{class_path: {__name__}.KillAt, init_args: {{step: 7}}}}"]
    done = subprocess.run(
        [sys.executable, "-m", "ttczoo", *args, *kill],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    run = root / "killed" / "r" / "version_0"
    at_kill = {"returncode": done.returncode, "last_step": _step(run / "checkpoints" / "last.ckpt")}
    at_kill["val_mae"] = _val_mae(run)
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(root)
        mp.setenv("TTCZOO_HOME", str(root / "home"))
        main([*_fit_args(recordings, root / "straight")])
        main([*args, "--ckpt_path", "last"])
    return {"root": root, "at_kill": at_kill, "stderr": done.stderr}


def test_a_sigkilled_run_resumes_to_the_uninterrupted_run_bit_for_bit(killed_and_resumed):
    root, at_kill = killed_and_resumed["root"], killed_and_resumed["at_kill"]
    assert at_kill["returncode"] == -signal.SIGKILL, killed_and_resumed["stderr"][-2000:]
    assert at_kill["last_step"] == 6  # mid-epoch 1: the kill lost step 7's work
    straight = root / "straight" / "r" / "version_0"
    resumed = root / "killed" / "r" / "version_0"
    assert _val_mae(resumed) == _val_mae(straight)  # every epoch's val/mae, every digit
    a, b = (
        _weights(straight / "checkpoints" / "last.ckpt"),
        _weights(resumed / "checkpoints" / "last.ckpt"),
    )
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_the_resumed_run_goes_on_in_its_own_folder(killed_and_resumed):
    runs = killed_and_resumed["root"] / "killed" / "r"
    assert [p.name for p in runs.iterdir()] == ["version_0"]  # not a new version_1
    # The logs reached the checkpoint before the kill (epoch 0's val/mae) and go on after it.
    assert killed_and_resumed["at_kill"]["val_mae"][0][0] == "0"
    assert [e for e, _ in _val_mae(runs / "version_0")] == ["0", "1"]


def test_last_ckpt_is_the_last_step_and_best_the_best(killed_and_resumed):
    checkpoints = killed_and_resumed["root"] / "straight" / "r" / "version_0" / "checkpoints"
    assert _step(checkpoints / "last.ckpt") == 8  # the final step, not a copy of the best
    best = sorted(checkpoints.glob("best-*.ckpt"))
    assert len(best) == 1 and _step(best[0]) in (4, 8)
    assert not list(checkpoints.glob(".*.partial"))


def test_ckpt_path_last_without_a_run_stops_and_says_so(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    args = _fit_args(tmp_path / "recordings", tmp_path / "runs")
    with pytest.raises(SystemExit) as exit_info:
        main([*args, "--ckpt_path", "last"])
    assert exit_info.value.code == 1
    err = capsys.readouterr().err
    assert f"--ckpt_path last: no last checkpoint under {tmp_path / 'runs' / 'r'}/version_*" in err
    assert "--fresh_if_no_last true" in err and "Traceback" not in err
    assert not (tmp_path / "runs").exists()


def test_fresh_if_no_last_starts_a_new_run(tiny_recordings, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    args = [*_fit_args(tiny_recordings, tmp_path / "runs"), "--trainer.max_steps", "1"]
    main([*args, "--ckpt_path", "last", "--fresh_if_no_last", "true"])
    assert "a new run starts" in capsys.readouterr().out
    assert _step(tmp_path / "runs" / "r" / "version_0" / "checkpoints" / "last.ckpt") == 1


def test_a_full_disk_keeps_the_previous_checkpoint_and_says_what_failed(
    tiny_recordings, tmp_path, monkeypatch, capsys
):
    """The second write of last.ckpt hits ENOSPC half way: the first stays whole."""
    import lightning.fabric.plugins.io.torch_io as torch_io

    real_save, writes = torch_io._atomic_save, []

    def disk_fills(checkpoint, filepath):
        if "last.ckpt" in str(filepath) and writes:
            Path(filepath).write_bytes(b"PK\x03\x04 half a checkpoint")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        writes.append(filepath)
        real_save(checkpoint, filepath)

    monkeypatch.setattr(torch_io, "_atomic_save", disk_fills)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main(_fit_args(tiny_recordings, tmp_path / "runs"))
    assert exit_info.value.code == 1
    err = capsys.readouterr().err
    checkpoints = tmp_path / "runs" / "r" / "version_0" / "checkpoints"
    assert f"could not write checkpoint {checkpoints / 'last.ckpt'}: No space left on device" in err
    assert "last.ckpt is kept as it was" in err and "Traceback" not in err
    assert _step(checkpoints / "last.ckpt") == 3  # the first write, whole
    assert not list(checkpoints.glob(".*.partial"))


def test_a_non_finite_loss_stops_training_naming_the_step_and_the_windows(
    tiny_recordings, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    args = _fit_args(tiny_recordings, tmp_path / "runs")
    args += ["--model.optimizer", "{class_path: torch.optim.SGD, init_args: {lr: 1.0e+30}}"]
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    assert exit_info.value.code == 1
    err = capsys.readouterr().err
    assert "training stopped: the loss is " in err and " at epoch 0, step " in err
    assert "(recording@end frame): rec_0" in err and "lower the learning rate" in err
    assert "Traceback" not in err


def test_a_resumed_run_keeps_its_folder_its_wandb_run_and_its_seed():
    from jsonargparse import Namespace

    from ttczoo.cli.train import continue_run

    def logger(cls: str, **init_args) -> Namespace:
        return Namespace(
            class_path=f"lightning.pytorch.loggers.{cls}", init_args=Namespace(**init_args)
        )

    config = Namespace(
        trainer=Namespace(
            logger=[
                logger("CSVLogger", save_dir="runs", name="x", version=None),
                logger("WandbLogger", save_dir="runs", project="ttczoo", id=None),
            ]
        ),
        seed_everything=True,  # not given: the run's own
    )
    continue_run(config, {"log_dir": "runs/x/version_3", "wandb_id": "k2j4", "seed": 7})
    csv_logger, wandb_logger = config.trainer.logger
    assert csv_logger.init_args.version == "version_3" and wandb_logger.init_args.id == "k2j4"
    assert config.seed_everything == 7
    # A run folder under another logger root is not this logger's: it starts a new version.
    config.trainer.logger[0].init_args.version = None
    continue_run(config, {"log_dir": "elsewhere/x/version_3"})
    assert config.trainer.logger[0].init_args.version is None
