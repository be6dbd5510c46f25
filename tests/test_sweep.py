"""ttczoo/sweep.py: the grid, the run folders, each run's YAML and command, and resuming, with a
fake launcher that writes a run's files as fit + test would (the real fit: tests/cli)."""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from ttczoo.results import write_run_results
from ttczoo.sweep import (
    LOCK_FILE,
    RUN_CONFIG,
    SWEEP_FILE,
    Lock,
    Sweep,
    SweepError,
    format_duration,
    launch,
    parse_grid,
    parse_seeds,
    pending_commands,
    plan_runs,
    run_sweep,
)


def write_test_metrics(folder: Path, mae: float, constant: float = 2.0) -> Path:
    """A finished run's files (the parts the sweep reads, with known numbers)."""
    record = {
        "format": "ttczoo.test_metrics/1",
        "model": {"mae": mae, "std": 0.1, "count": 1},
        "constant": {"mae": constant, "std": 0.2, "count": 1},
    }
    return write_run_results(folder, record, [("rec_00", 9, 1.0 + mae, 1.0)])


class FakeFit:
    """A launcher: records each command and, unless told to fail, writes the run's
    test_metrics.json (MAE = 0.1 * model.num_frames) into the folder of its last --config."""

    def __init__(self, fail: set[int] = frozenset()) -> None:
        self.commands: list[list[str]] = []
        self.fail = fail

    def __call__(self, command, log: Path, *, echo: bool = False) -> int:
        self.commands.append(list(command))
        run_yaml = Path(next(a for a in command if a.endswith(RUN_CONFIG)))
        config = yaml.safe_load(run_yaml.read_text())
        frames = config["model"]["num_frames"]
        with log.open("a") as sink:  # as launch() does
            sink.write("".join(f"line {i}\n" for i in range(8)) + "Traceback: boom\n")
        if frames in self.fail:
            return 1
        write_test_metrics(run_yaml.parent, 0.1 * frames)
        return 0


def _config(tmp_path: Path, name: str = "base.yaml") -> str:
    """A config file (its path): the sweep records its sha256."""
    path = tmp_path / name
    if not path.exists():
        path.write_text("model: {num_frames: 3}\n")
    return str(path)


def _sweep(tmp_path: Path, **kwargs) -> Sweep:
    options = {"grid": {"model.num_frames": [1, 2, 3]}, "seeds": None, "overrides": ()}
    configs = (_config(tmp_path),)
    return Sweep(out=tmp_path / "sw", configs=configs, **{**options, **kwargs})


# --- the grid ---------------------------------------------------------------------------------


def test_grid_values_are_yaml_scalars():
    grid = parse_grid(["model.a=3,0.5,true,null,resnet8,'7',1e-3,'1e-4'"])
    assert grid == {"model.a": [3, 0.5, True, None, "resnet8", "7", 0.001, "1e-4"]}
    types = [int, float, bool, type(None), str, str, float, str]
    assert [type(v) for v in grid["model.a"]] == types


def test_the_data_keys_the_model_owns_sweep_the_model():
    grid = parse_grid(["data.num_frames=1,2", "data.horizon_s=4.0", "data.batch_size=8"])
    assert list(grid) == ["model.num_frames", "model.horizon_s", "data.batch_size"]


def test_two_keys_make_a_product_the_first_key_slowest_seed_by_seed():
    grid = parse_grid(["model.num_frames=1,2", "model.fuser=concat,lstm"])
    runs = plan_runs(grid, [0, 1])
    assert [(r.point["model.num_frames"], r.point["model.fuser"], r.seed) for r in runs] == [
        (1, "concat", 0),
        (1, "lstm", 0),
        (2, "concat", 0),
        (2, "lstm", 0),
        (1, "concat", 1),
        (1, "lstm", 1),
        (2, "concat", 1),
        (2, "lstm", 1),
    ]
    assert runs[1].dir == "model.num_frames=1,model.fuser=lstm/seed0"
    assert runs[1].label == "model.num_frames=1 model.fuser=lstm seed 0"


def test_folder_names_are_key_value_with_unsafe_characters_replaced():
    runs = plan_runs(parse_grid(["data.source.init_args.path=/data/a b,null"]), None)
    assert [r.dir for r in runs] == [
        "data.source.init_args.path=_data_a_b",
        "data.source.init_args.path=null",
    ]
    assert [r.dir for r in plan_runs({}, [3, 4])] == ["seed3", "seed4"]


@pytest.mark.parametrize(
    ("specs", "message"),
    [
        (["model.num_frames="], r"^--grid model.num_frames: an empty value"),
        (["model.num_frames=1,,2"], r"^--grid model.num_frames: an empty value"),
        (["model.num_frames=1", "model.num_frames=2"], r"^--grid model.num_frames: .* twice"),
        (["data.num_frames=1", "model.num_frames=2"], r"^--grid model.num_frames: .* twice"),
        (["num_frames=1,2"], r"^--grid 'num_frames=1,2': expected a dotted key"),
        (["model.num_frames"], r"^--grid 'model.num_frames': expected a dotted key"),
        (["seed_everything=1,2"], r"\(seeds: --seeds\)$"),
        (["model.num_frames=1,2,1"], r"^--grid model.num_frames: 1 is given twice"),
        (["model.x=1,'1'"], r"^--grid model.x: 1 is given twice"),  # one folder name
        (["model.x={a: 1"], r"^--grid model.x: '\{a: 1' is not a YAML scalar"),
        (["model.x=[1]"], r"is not a YAML scalar"),
        (["trainer.logger=false"], r"^--grid trainer.logger: overlaps trainer.logger"),
        (["model.a=1", "model.a.b=2"], r"^--grid model.a.b: overlaps model.a"),
    ],
)
def test_grid_errors_name_the_key(specs, message):
    with pytest.raises(SweepError, match=message):
        parse_grid(specs)


def test_seeds_are_distinct_integers():
    assert parse_seeds("0,1,2") == [0, 1, 2]
    with pytest.raises(SweepError, match=r"^--seeds '0,x': expected integers"):
        parse_seeds("0,x")
    with pytest.raises(SweepError, match=r"twice"):
        parse_seeds("1,1")


def test_nothing_to_sweep_and_folders_that_collide_are_refused():
    with pytest.raises(SweepError, match="nothing to sweep"):
        plan_runs({}, None)
    with pytest.raises(SweepError, match="share the folder model.p=a_b"):
        plan_runs({"model.p": ["a/b", "a b"]}, None)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["--model.num_frames", "4"], r"^--model.num_frames: the sweep sets model.num_frames"),
        (["--trainer.logger=false"], r"sets trainer.logger itself"),
        (["--trainer.logger.init_args.save_dir", "x"], r"sets trainer.logger itself"),
        (["--test_after_fit", "false"], r"sets test_after_fit itself"),
        (["--seed_everything", "3"], r"sets seed_everything itself"),
        (["--data.num_frames", "3"], r"^--data.num_frames: the data follows the model"),
        (["--trainer.max_epochs", "1", "-c", "x.yaml"], r"^--config \(or -c\) among the"),
        (["-c=x.yaml"], r"^--config \(or -c\) among the overrides"),
        (["-cx.yaml"], r"^--config \(or -c\) among the overrides"),
        (["--config=x.yaml"], r"^--config \(or -c\) among the overrides"),
    ],
)
def test_overrides_that_would_undo_the_sweep_are_refused(tmp_path, overrides, message):
    with pytest.raises(SweepError, match=message):
        _sweep(tmp_path, seeds=(0,), overrides=tuple(overrides))


def test_without_seeds_the_configs_seed_may_be_overridden(tmp_path):
    sweep = _sweep(tmp_path, overrides=("--seed_everything", "3"))
    assert "seed_everything" not in sweep.run_config(sweep.runs[0])


# --- a run's YAML and command -----------------------------------------------------------------


def test_a_runs_yaml_sets_its_point_seed_and_logs_into_its_folder(tmp_path):
    sweep = _sweep(tmp_path, grid={"model.num_frames": [2], "data.source.init_args.seed": [5]},
                   seeds=(1,), overrides=("--trainer.max_epochs", "3"))  # fmt: skip
    run = sweep.runs[0]
    folder = str(tmp_path / "sw" / "model.num_frames=2,data.source.init_args.seed=5" / "seed1")
    config = sweep.run_config(run)
    assert config["model"] == {"num_frames": 2}
    assert config["data"] == {"source": {"init_args": {"seed": 5}}}
    assert config["seed_everything"] == 1 and config["test_after_fit"] is True
    assert config["trainer"]["logger"] == [
        {
            "class_path": "lightning.pytorch.loggers.CSVLogger",
            "init_args": {"save_dir": folder, "name": "", "version": ""},
        }
    ]
    assert config["checkpoint"]["dirpath"] == f"{folder}/checkpoints"
    command = sweep.command(run)
    assert command[:4] == [sys.executable, "-m", "ttczoo", "fit"]
    assert command[4:] == ["--config", str(tmp_path / "base.yaml"), "--config",
                           f"{folder}/{RUN_CONFIG}", "--trainer.max_epochs", "3"]  # fmt: skip


def test_wandb_adds_an_offline_logger_grouped_by_sweep(tmp_path):
    sweep = _sweep(tmp_path, wandb=True)
    wandb = sweep.run_config(sweep.runs[1])["trainer"]["logger"][1]
    assert wandb["class_path"] == "lightning.pytorch.loggers.WandbLogger"
    assert wandb["init_args"] == {
        "save_dir": str(tmp_path / "sw" / "model.num_frames=2"),
        "project": "ttczoo",
        "offline": True,
        "group": "sw",
        "name": "model.num_frames=2",
    }


# --- running and resuming ---------------------------------------------------------------------


def test_a_sweep_runs_every_point_in_order_and_records_itself(tmp_path):
    sweep, fit, out = _sweep(tmp_path), FakeFit(), io.StringIO()
    clock = iter(range(0, 1000, 65)).__next__  # each run "takes" 65 s
    assert run_sweep(sweep, launcher=fit, out=out, clock=clock) == 0
    assert [c[-1] for c in fit.commands] == [
        str(tmp_path / "sw" / f"model.num_frames={n}" / RUN_CONFIG) for n in (1, 2, 3)
    ]
    lines = out.getvalue().splitlines()
    assert lines[0] == f"sweep {tmp_path / 'sw'}: 3 runs, 0 finished before"
    assert lines[1] == "[1/3] model.num_frames=1: MAE 0.100 s (0.05x constant) in 1 min 5 s"
    assert lines[-1] == "3 runs: 3 finished, 0 failed"
    record = json.loads((tmp_path / "sw" / SWEEP_FILE).read_text())
    assert record == {
        "format": "ttczoo.sweep/1",
        "configs": [str(tmp_path / "base.yaml")],
        "config_sha256": [hashlib.sha256(b"model: {num_frames: 3}\n").hexdigest()],
        "overrides": [],
        "grid": {"model.num_frames": [1, 2, 3]},
        "seeds": None,
        "runs": [
            {"dir": f"model.num_frames={n}", "point": {"model.num_frames": n}, "seed": None}
            for n in (1, 2, 3)
        ],
    }


def test_a_resumed_sweep_keeps_finished_runs_and_the_others_go_on_from_their_checkpoint(
    tmp_path,
):
    sweep = _sweep(tmp_path)
    sweep.open()
    done = write_test_metrics(tmp_path / "sw" / "model.num_frames=1", 0.5)
    half = tmp_path / "sw" / "model.num_frames=2"
    (half / "checkpoints").mkdir(parents=True)
    for name in ("checkpoints/last.ckpt", "metrics.csv", "log.txt", "bucket_mae.png"):
        (half / name).write_text("half a run\n")
    before = done.stat().st_mtime_ns
    fit, out = FakeFit(), io.StringIO()
    assert run_sweep(sweep, launcher=fit, out=out) == 0
    assert [c[-1].split("/")[-2] for c in fit.commands] == [
        "model.num_frames=2",
        "model.num_frames=3",
    ]
    assert done.stat().st_mtime_ns == before and json.loads(done.read_text())["model"]["mae"] == 0.5
    # What fit's resume needs is kept (fit goes on from last.ckpt: ckpt_path last), the rest
    # removed before the run; its log goes on after the killed attempt's.
    assert (half / "checkpoints" / "last.ckpt").read_text() == "half a run\n"
    assert (half / "metrics.csv").read_text() == "half a run\n"
    assert not (half / "bucket_mae.png").exists()
    assert (half / "log.txt").read_text().startswith("half a run\n")
    config = yaml.safe_load((half / RUN_CONFIG).read_text())
    assert config["ckpt_path"] == "last" and config["fresh_if_no_last"] is True
    lines = out.getvalue().splitlines()
    assert lines[0].endswith("3 runs, 1 finished before")
    assert lines[1] == "[1/3] model.num_frames=1: finished before (MAE 0.500 s)"
    assert lines[2].startswith("[2/3] model.num_frames=2: MAE 0.200 s (0.10x constant) in ")
    write_test_metrics(tmp_path / "sw" / "model.num_frames=1", float("nan"))  # written as null
    run_sweep(sweep, launcher=fit, out=out)
    assert "[1/3] model.num_frames=1: finished before (MAE -)\n" in out.getvalue()


def test_a_failed_run_does_not_stop_the_sweep_and_shows_its_log(tmp_path):
    sweep, out = _sweep(tmp_path), io.StringIO()
    assert run_sweep(sweep, launcher=FakeFit(fail={2}), out=out) == 1
    text = out.getvalue()
    log = tmp_path / "sw" / "model.num_frames=2" / "log.txt"
    assert f"[2/3] model.num_frames=2: failed (exit 1) after 0 s, see {log}\n" in text
    assert "    line 4\n    line 5\n    line 6\n    line 7\n    Traceback: boom\n" in text
    assert "    line 3" not in text  # the last 5 lines
    assert "[3/3] model.num_frames=3: MAE 0.300 s" in text
    assert text.endswith("3 runs: 2 finished, 1 failed\n")
    # ... and the next sweep redoes only that run.
    fit = FakeFit()
    assert run_sweep(sweep, launcher=fit, out=io.StringIO()) == 0
    assert len(fit.commands) == 1 and "model.num_frames=2" in fit.commands[0][-1]


def test_verbose_streams_the_runs_output_after_a_line_naming_its_log(tmp_path):
    echoed = []

    def fit(command, log, *, echo):
        echoed.append(echo)
        return FakeFit()(command, log)

    out = io.StringIO()
    run_sweep(_sweep(tmp_path, grid={"model.num_frames": [4]}), launcher=fit, out=out, verbose=True)
    log = tmp_path / "sw" / "model.num_frames=4" / "log.txt"
    assert out.getvalue().splitlines()[1:3] == [
        f"[1/1] model.num_frames=4: running, log {log}",
        "[1/1] model.num_frames=4: MAE 0.400 s (0.20x constant) in 0 s",
    ]
    assert echoed == [True]


def test_a_run_that_exits_0_without_test_metrics_failed(tmp_path):
    sweep, out = _sweep(tmp_path, grid={"model.num_frames": [1]}), io.StringIO()
    assert run_sweep(sweep, launcher=lambda command, log, echo: 0, out=out) == 1
    assert "[1/1] model.num_frames=1: failed (exit 0 without test_metrics.json)" in out.getvalue()


def test_an_interrupted_run_is_named_and_the_interrupt_goes_on(tmp_path):
    def interrupted(command, log, echo):
        raise KeyboardInterrupt

    out = io.StringIO()
    with pytest.raises(KeyboardInterrupt):
        run_sweep(_sweep(tmp_path), launcher=interrupted, out=out)
    assert out.getvalue().splitlines()[-1] == (
        "[1/3] model.num_frames=1: interrupted; it resumes next time"
    )


@pytest.mark.parametrize(
    ("change", "differ"),
    [
        ({"grid": {"model.num_frames": [1, 2]}}, "grid"),
        ({"seeds": (0, 1)}, "seeds"),
        ({"overrides": ("--trainer.max_epochs", "2")}, "overrides"),
        ({"configs": ("other.yaml",)}, "configs"),
    ],
)
def test_a_folder_holding_another_sweep_is_refused(tmp_path, change, differ):
    _sweep(tmp_path).open()
    if "configs" in change:
        change = {"configs": (_config(tmp_path, "other.yaml"),)}
    other = Sweep(**{"out": tmp_path / "sw", "configs": (_config(tmp_path),),
                     "grid": {"model.num_frames": [1, 2, 3]}, **change})  # fmt: skip
    with pytest.raises(SweepError, match=rf"holds another sweep \(its {differ} differ\); choose"):
        other.open()
    _sweep(tmp_path).open()  # the same sweep resumes


def test_the_grid_keys_order_is_part_of_the_sweep(tmp_path):
    """--grid a --grid b names the folders a=..,b=..: not the sweep of --grid b --grid a."""
    _sweep(tmp_path, grid={"model.num_frames": [1, 2], "model.fuser": ["concat"]}).open()
    swapped = _sweep(tmp_path, grid={"model.fuser": ["concat"], "model.num_frames": [1, 2]})
    with pytest.raises(SweepError, match=r"holds another sweep \(its grid's key order differ\)"):
        swapped.open()


def test_a_config_whose_contents_changed_is_refused(tmp_path):
    sweep = _sweep(tmp_path)
    sweep.open()
    Path(sweep.configs[0]).write_text("model: {num_frames: 4}\n")
    with pytest.raises(
        SweepError,
        match=rf"^--config {tmp_path}/base.yaml: changed since the sweep in {tmp_path}/sw began; "
        "restore the file, or give another --out$",
    ):
        _sweep(tmp_path).open()
    Path(sweep.configs[0]).write_text("model: {num_frames: 3}\n")
    _sweep(tmp_path).open()  # restored: it resumes


def test_a_sweep_json_without_digests_still_resumes(tmp_path):
    """Written before the digests were recorded: the configs' paths are all there is to check."""
    sweep = _sweep(tmp_path)
    sweep.open()
    path = tmp_path / "sw" / SWEEP_FILE
    record = json.loads(path.read_text())
    del record["config_sha256"]
    path.write_text(json.dumps(record))
    _sweep(tmp_path).open()


@pytest.mark.parametrize(
    "text",
    ['{"model": {"mae": 0.5}', "{}", '{"format": "ttczoo.test_metrics/0", "model": {"mae": 1}}'],
)
def test_a_broken_test_metrics_json_is_not_finished_and_the_run_is_redone(tmp_path, text):
    sweep = _sweep(tmp_path, grid={"model.num_frames": [1, 2]})
    sweep.open()
    write_test_metrics(tmp_path / "sw" / "model.num_frames=2", 0.5)
    broken = tmp_path / "sw" / "model.num_frames=1" / "test_metrics.json"
    broken.parent.mkdir(parents=True)
    broken.write_text(text)
    assert not sweep.is_finished(sweep.runs[0]) and sweep.is_finished(sweep.runs[1])
    fit, out = FakeFit(), io.StringIO()
    assert run_sweep(sweep, launcher=fit, out=out) == 0
    assert len(fit.commands) == 1 and "model.num_frames=1" in fit.commands[0][-1]
    lines = out.getvalue().splitlines()
    assert lines[0].endswith("2 runs, 1 finished before")
    assert lines[1] == "[1/2] model.num_frames=1: its test_metrics.json was not " + (
        "ttczoo.test_metrics/1: run again"
    )
    assert json.loads(broken.read_text())["model"]["mae"] == pytest.approx(0.1)


def test_a_run_that_writes_a_broken_test_metrics_json_failed(tmp_path):
    def fit(command, log, echo):
        Path(command[-1]).with_name("test_metrics.json").write_text("{")
        return 0

    sweep, out = _sweep(tmp_path, grid={"model.num_frames": [1]}), io.StringIO()
    assert run_sweep(sweep, launcher=fit, out=out) == 1
    assert "failed (exit 0, its test_metrics.json not ttczoo.test_metrics/1)" in out.getvalue()


# --- locks: a run another sweep runs now ------------------------------------------------------


def _dead_pid() -> int:
    """The pid of a process of this host that has ended (and was reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def _lock(folder: Path, pid: int, hostname: str | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    lock = Lock(pid, hostname or socket.gethostname(), "2024-05-01T10:00:00")
    assert lock.write(folder / LOCK_FILE)
    (folder / "checkpoints").mkdir()
    (folder / "checkpoints" / "last.ckpt").write_text("being written by the other sweep")
    return folder / LOCK_FILE


def test_the_lock_names_this_sweep_while_its_run_runs_and_goes_after(tmp_path):
    seen = []

    def fit(command, log, echo):
        seen.append(json.loads((log.parent / LOCK_FILE).read_text()))
        if len(seen) == 2:
            raise KeyboardInterrupt
        return 1

    sweep = _sweep(tmp_path, grid={"model.num_frames": [1, 2]})
    with pytest.raises(KeyboardInterrupt):
        run_sweep(sweep, launcher=fit, out=io.StringIO())
    assert [(s["pid"], s["hostname"]) for s in seen] == [(os.getpid(), socket.gethostname())] * 2
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d", seen[0]["started"])
    assert not list((tmp_path / "sw").glob(f"*/{LOCK_FILE}"))  # after a failure, an interrupt


def test_a_run_a_live_sweep_of_this_host_runs_is_skipped_and_its_folder_kept(tmp_path):
    sweep = _sweep(tmp_path)
    sweep.open()
    other = os.getppid()  # a live process that is not this one
    lock = _lock(tmp_path / "sw" / "model.num_frames=2", other)
    fit, out = FakeFit(), io.StringIO()
    assert run_sweep(sweep, launcher=fit, out=out) == 0
    assert [c[-1].split("/")[-2] for c in fit.commands] == [
        "model.num_frames=1",
        "model.num_frames=3",
    ]
    assert lock.is_file() and (lock.parent / "checkpoints" / "last.ckpt").is_file()
    lines = out.getvalue().splitlines()
    assert lines[2] == (
        f"[2/3] model.num_frames=2: skipped, running in process {other} since "
        f"2024-05-01T10:00:00 ({lock})"
    )
    assert lines[-1] == "3 runs: 2 finished, 0 failed, 1 skipped (running elsewhere)"
    # --print_commands leaves it out too, and says why.
    commands, notes = pending_commands(sweep)
    assert commands == [] and notes == [
        f"model.num_frames=2: left out, running in process {other} since 2024-05-01T10:00:00 "
        f"({lock})"
    ]


def test_another_hosts_lock_is_skipped_with_a_hint(tmp_path):
    sweep = _sweep(tmp_path, grid={"model.num_frames": [1]})
    sweep.open()
    lock = _lock(tmp_path / "sw" / "model.num_frames=1", os.getpid(), "node-17.cluster")
    out = io.StringIO()
    assert run_sweep(sweep, launcher=FakeFit(), out=out) == 0
    assert out.getvalue().splitlines()[1] == (
        "[1/1] model.num_frames=1: skipped, running elsewhere? (node-17.cluster since "
        f"2024-05-01T10:00:00): remove {lock} to redo it"
    )
    assert lock.is_file() and (lock.parent / "checkpoints" / "last.ckpt").is_file()


def test_the_stale_lock_of_a_sweep_that_died_is_removed_and_the_run_resumed(tmp_path):
    sweep = _sweep(tmp_path, grid={"model.num_frames": [1]})
    sweep.open()
    lock = _lock(tmp_path / "sw" / "model.num_frames=1", _dead_pid())
    commands, notes = pending_commands(sweep)  # not running: printed (and the lock kept)
    assert len(commands) == 1 and notes == [] and lock.is_file()
    fit, out = FakeFit(), io.StringIO()
    assert run_sweep(sweep, launcher=fit, out=out) == 0
    assert len(fit.commands) == 1 and not lock.exists()
    # the dead sweep's checkpoint is kept for the run's resume
    assert (lock.parent / "checkpoints" / "last.ckpt").is_file()
    assert sweep.is_finished(sweep.runs[0])


def test_two_sweeps_cannot_both_take_a_run(tmp_path):
    sweep = _sweep(tmp_path, grid={"model.num_frames": [1]})
    sweep.open()
    run = sweep.runs[0]
    assert sweep.claim(run) is None
    (sweep.folder(run) / "log.txt").write_text("the first sweep's run")
    other = Lock(-7, "?", "?")  # what a second sweep of this host finds: the first one's lock
    assert not other.write(sweep.folder(run) / LOCK_FILE)
    assert sweep.claim(run) == Lock.read(sweep.folder(run) / LOCK_FILE)  # held (by us: alive)
    assert (sweep.folder(run) / "log.txt").is_file()
    sweep.release(run)
    assert not (sweep.folder(run) / LOCK_FILE).exists()


def test_a_folder_of_folders_without_sweep_json_is_refused_a_lone_file_is_not(tmp_path):
    (tmp_path / "sw").mkdir()
    (tmp_path / "sw" / "commands.txt").write_text("made by the shell's > before the sweep ran")
    _sweep(tmp_path).open()
    (tmp_path / "sw" / SWEEP_FILE).unlink()
    (tmp_path / "sw" / "other_run").mkdir()
    with pytest.raises(SweepError, match=r"sw holds folders but no sweep.json; choose another"):
        _sweep(tmp_path).open()


# --- print_commands ---------------------------------------------------------------------------


def test_pending_commands_are_the_unfinished_runs_each_with_its_yaml(tmp_path):
    sweep = _sweep(tmp_path, seeds=(0,), overrides=("--trainer.max_epochs", "1 or 2"))
    sweep.open()
    write_test_metrics(tmp_path / "sw" / "model.num_frames=2" / "seed0", 0.4)
    lines, notes = pending_commands(sweep)
    commands = [shlex.split(line) for line in lines]
    assert notes == []
    assert [c[-3] for c in commands] == [
        str(tmp_path / "sw" / f"model.num_frames={n}" / "seed0" / RUN_CONFIG) for n in (1, 3)
    ]
    for command in commands:
        assert command[-2:] == ["--trainer.max_epochs", "1 or 2"]
        assert yaml.safe_load(Path(command[-3]).read_text())["seed_everything"] == 0


def test_pending_commands_remove_nothing(tmp_path):
    """A printed command may be running (a SLURM array job): its folder is not emptied."""
    sweep = _sweep(tmp_path, grid={"model.num_frames": [1, 2]})
    sweep.open()
    folder = tmp_path / "sw" / "model.num_frames=1"
    (folder / "checkpoints").mkdir(parents=True)
    (folder / "checkpoints" / "last.ckpt").write_text("a running job's")
    (folder / "test_metrics.json").write_text("{")  # broken: printed again, and noted
    lines, notes = pending_commands(sweep)
    assert len(lines) == 2 and (folder / "checkpoints" / "last.ckpt").is_file()
    assert (folder / "test_metrics.json").read_text() == "{"
    assert notes == ["model.num_frames=1: its test_metrics.json is not ttczoo.test_metrics/1: "
                     "run again"]  # fmt: skip
    assert yaml.safe_load((folder / RUN_CONFIG).read_text())["model"] == {"num_frames": 1}
    assert [p.name for p in folder.iterdir() if p.name.startswith(".")] == []  # no temp file


# --- launch: a real child process -------------------------------------------------------------


def test_launch_logs_the_childs_output_and_gives_its_exit_status(tmp_path, capsys):
    log = tmp_path / "log.txt"
    code = "import sys; print('out'); print('err', file=sys.stderr); sys.exit(3)"
    assert launch([sys.executable, "-c", code], log) == 3
    assert sorted(log.read_text().split()) == ["err", "out"]
    assert capsys.readouterr().out == ""
    assert launch([sys.executable, "-c", "print('shown')"], log, echo=True) == 0
    assert capsys.readouterr().out == "shown\n"


def _alive(pid: int) -> bool:
    """Running (a zombie nobody reaped yet is dead)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_ctrl_c_kills_the_childs_whole_process_group(tmp_path):
    """The child starts a grandchild; both are gone once the interrupt reaches the caller."""
    log = tmp_path / "log.txt"
    code = (
        "import subprocess, sys, time\n"
        "g = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])\n"
        "print(g.pid, flush=True)\n"
        "time.sleep(60)\n"
    )

    def grandchild_started() -> bool:
        # launch() creates the log; the thread may look before it exists.
        return log.exists() and bool(log.read_text().strip())

    def interrupt_once_the_grandchild_runs():
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not grandchild_started():
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGINT)

    # A shell starts background jobs with SIGINT ignored, and Python then keeps it ignored;
    # the test needs Ctrl-C's usual meaning whoever started pytest.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        threading.Thread(target=interrupt_once_the_grandchild_runs, daemon=True).start()
        with pytest.raises(KeyboardInterrupt):
            launch([sys.executable, "-c", code], log)
    finally:
        signal.signal(signal.SIGINT, previous)
    grandchild = int(log.read_text())
    deadline = time.monotonic() + 5
    while _alive(grandchild) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(grandchild)


def test_durations_read_as_minutes_and_hours():
    assert [format_duration(s) for s in (4.4, 130, 3725)] == ["4 s", "2 min 10 s", "1 h 2 min"]
