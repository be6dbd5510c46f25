"""One ``fit`` + ``test`` per point of a grid of config keys (and seed), resumable.

A sweep folder holds ``sweep.json`` (format ``ttczoo.sweep/1``: the configs, the extra
overrides, the grid, the seeds and the runs in the order they run) and one folder per run,
``key=value[,key=value...]`` then ``/seed<k>`` when seeded. A run folder is the run's log dir:
``sweep_run.yaml`` (appended as the last ``--config``: the point, the seed, ``test_after_fit``
and loggers into the folder), ``log.txt`` (the run's output), ``config.yaml``, ``checkpoints/``
and, written last and atomically by the test, ``test_metrics.json``. A run whose
``test_metrics.json`` reads as ``ttczoo.test_metrics/1`` is finished; any other run goes on
from its ``checkpoints/last.ckpt`` (``sweep_run.yaml`` sets ``ckpt_path: last`` with
``fresh_if_no_last``: a run killed before its first checkpoint starts anew), its other outputs
removed, unless ``running.json`` (pid, host, start: written by the sweep that runs it, removed
after) says another sweep runs it now.

Each run is ``python -m ttczoo fit --config C... --config <run>/sweep_run.yaml OVERRIDES...`` in
its own subprocess and process group: a crash or a leak stays in the run, and stopping the sweep
stops the whole run (its data loader workers too).
"""

from __future__ import annotations

import ctypes
import hashlib
import itertools
import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import yaml

from ttczoo.cli import MODEL_TO_DATA

# test_metrics.json is written last, atomically: a run with it is finished
from ttczoo.results import METRICS_FILE, METRICS_FORMAT, SWEEP_FILE, SWEEP_FORMAT

__all__ = [
    "LOCK_FILE",
    "LOG_FILE",
    "RUN_CONFIG",
    "SWEEP_FILE",
    "SWEEP_FORMAT",
    "Lock",
    "Run",
    "Sweep",
    "SweepError",
    "finished_metrics",
    "format_duration",
    "format_value",
    "launch",
    "linked_key",
    "parse_grid",
    "parse_seeds",
    "pending_commands",
    "plan_runs",
    "run_sweep",
]

RUN_CONFIG = "sweep_run.yaml"
LOG_FILE = "log.txt"
#: What an unfinished run keeps for its resume: its checkpoints, the CSV and wandb logs fit goes
#: on writing (trimmed to the checkpoint's step by fit), and its output so far.
RESUMED_FILES = frozenset({"checkpoints", "metrics.csv", "hparams.yaml", "wandb", LOG_FILE})
#: In a run's folder while a sweep runs it: who (pid, host) since when.
LOCK_FILE = "running.json"
#: Keys every run's YAML sets: neither a grid key nor an override may touch them.
SWEEP_OWNED_KEYS = (
    "trainer.logger",
    "seed_everything",
    "test_after_fit",
    "checkpoint.dirpath",
    "test_results",
    "ckpt_path",
    "fresh_if_no_last",
)

_DOTTED_KEY = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)+")
_UNSAFE_IN_NAME = re.compile(r"[^A-Za-z0-9._=+-]")
# YAML 1.1 (PyYAML) reads 1e-3 as a string; a learning rate is meant, as jsonargparse reads it.
_EXPONENT_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


class SweepError(ValueError):
    """A sweep that cannot be planned or resumed; the message names the key, value or file."""


def linked_key(key: str) -> str:
    """``data.num_frames`` -> ``model.num_frames``, and so for every key the data takes from the
    model (``ttczoo.cli.MODEL_TO_DATA``; ``fit`` refuses them under ``data``); others unchanged."""
    section, _, rest = key.partition(".")
    return f"model.{rest}" if section == "data" and rest in MODEL_TO_DATA else key


def format_value(value: Any) -> str:
    """A grid value as YAML writes a scalar (``null``, ``true``, ``0.5``, ``resnet8``)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def _overlapping(key: str, other: str) -> bool:
    return key == other or key.startswith(other + ".") or other.startswith(key + ".")


def parse_grid(specs: Sequence[str]) -> dict[str, list[Any]]:
    """``["model.num_frames=1,2", "model.backbone=resnet8,resnet18"]`` -> ``{key: values}``.

    Values are YAML scalars (``3`` int, ``0.5`` float, ``true`` bool, ``null`` None, other text a
    string); keys are dotted config keys, ``data.<k>`` for k in MODEL_TO_DATA mapped to
    ``model.<k>``. The grid is the product of the keys in the order given.
    """
    grid: dict[str, list[Any]] = {}
    for spec in specs:
        given, sep, text = spec.partition("=")
        given = given.strip()
        if not sep or not _DOTTED_KEY.fullmatch(given):
            hint = " (seeds: --seeds)" if given == "seed_everything" else ""
            raise SweepError(f"--grid {spec!r}: expected a dotted key=V1,V2,... {hint}".rstrip())
        key = linked_key(given)
        if key in grid:
            raise SweepError(f"--grid {given}: the key is given twice")
        clash = [k for k in (*grid, *SWEEP_OWNED_KEYS) if _overlapping(key, k)]
        if clash:
            raise SweepError(f"--grid {given}: overlaps {clash[0]}")
        values, names = [], set()
        for item in text.split(","):
            if not item.strip():
                raise SweepError(f"--grid {given}: an empty value in {text!r} (None is null)")
            try:
                value = yaml.safe_load(item)
            except yaml.YAMLError:
                value = ...
            if isinstance(value, str) and _EXPONENT_FLOAT.fullmatch(item.strip()):
                value = float(value)
            if isinstance(value, (list, dict)) or value is ...:
                raise SweepError(f"--grid {given}: {item.strip()!r} is not a YAML scalar")
            name = format_value(value)
            if name in names:
                raise SweepError(f"--grid {given}: {name} is given twice")
            names.add(name)
            values.append(value)
        grid[key] = values
    return grid


def parse_seeds(text: str) -> list[int]:
    """``"0,1,2"`` -> ``[0, 1, 2]`` (distinct integers)."""
    try:
        seeds = [int(s) for s in text.split(",")]
    except ValueError:
        raise SweepError(f"--seeds {text!r}: expected integers, e.g. 0,1,2") from None
    if len(set(seeds)) != len(seeds):
        raise SweepError(f"--seeds {text!r}: a seed is given twice")
    return seeds


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its grid point, its seed (None: the config's) and its folder (relative
    to the sweep folder)."""

    dir: str
    point: dict[str, Any]
    seed: int | None

    @property
    def label(self) -> str:
        """``model.num_frames=3 seed 1``: the run in a progress line."""
        parts = [f"{k}={format_value(v)}" for k, v in self.point.items()]
        return " ".join(parts + ([] if self.seed is None else [f"seed {self.seed}"]))


def _run_dir(point: dict[str, Any], seed: int | None) -> str:
    name = ",".join(_UNSAFE_IN_NAME.sub("_", f"{k}={format_value(v)}") for k, v in point.items())
    return "/".join(part for part in (name, None if seed is None else f"seed{seed}") if part)


def plan_runs(grid: dict[str, list[Any]], seeds: Sequence[int] | None) -> list[Run]:
    """Every point of ``grid`` (the product, the first key slowest) for every seed.

    The seed is the outer loop: a sweep cut short still holds whole series over the grid.
    """
    if not grid and not seeds:
        raise SweepError("nothing to sweep: give --grid KEY=V1,V2,... or --seeds")
    points = [dict(zip(grid, values)) for values in itertools.product(*grid.values())]
    runs = [
        Run(_run_dir(point, seed), point, seed)
        for seed in (seeds if seeds else [None])
        for point in points
    ]
    seen: dict[str, Run] = {}
    for run in runs:
        if run.dir in seen:
            raise SweepError(
                f"--grid: {seen[run.dir].label} and {run.label} share the folder {run.dir}"
            )
        seen[run.dir] = run
    return runs


def _nested(dotted: dict[str, Any]) -> dict[str, Any]:
    """``{"a.b": 1, "a.c": 2}`` -> ``{"a": {"b": 1, "c": 2}}``."""
    out: dict[str, Any] = {}
    for key, value in dotted.items():
        *parents, leaf = key.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


def _override_keys(overrides: Sequence[str]) -> list[str]:
    """The dotted keys of command-line overrides (``--trainer.max_epochs 3``, ``--a.b=1``); fit's
    short ``-c`` (``-c F``, ``-c=F``, ``-cF``) as ``config``."""
    return [
        a[2:].partition("=")[0] if a.startswith("--") else "config"
        for a in overrides
        if (a.startswith("--") and len(a) > 2) or a.startswith("-c")
    ]


def _sha256(config: str) -> str | None:
    """The hex sha256 of a config file's bytes (None for ``zoo:NAME``: the package's own)."""
    if config.startswith("zoo:"):
        return None
    try:
        return hashlib.sha256(Path(config).read_bytes()).hexdigest()
    except OSError as e:
        raise SweepError(f"--config {config}: {e.strerror}") from None


def finished_metrics(path: Path) -> dict | None:
    """A run's ``test_metrics.json`` when it parses as ``ttczoo.test_metrics/1``, else None."""
    try:
        metrics = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return (
        metrics if isinstance(metrics, dict) and metrics.get("format") == METRICS_FORMAT else None
    )


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's
        return True
    return True


@dataclass(frozen=True)
class Lock:
    """``RUN/running.json``: the sweep process (``pid`` on ``hostname``) running the run since
    ``started`` (local time, ISO 8601)."""

    pid: int
    hostname: str
    started: str

    @classmethod
    def mine(cls) -> Lock:
        return cls(os.getpid(), socket.gethostname(), time.strftime("%Y-%m-%dT%H:%M:%S"))

    @classmethod
    def read(cls, path: Path) -> Lock | None:
        """The lock in ``path``; None when there is none. An unreadable one names pid -1."""
        try:
            doc = json.loads(path.read_text())
            return cls(int(doc["pid"]), str(doc["hostname"]), str(doc["started"]))
        except FileNotFoundError:
            return None
        except (OSError, ValueError, KeyError, TypeError):
            return cls(-1, "?", "?")

    def held(self) -> bool:
        """Whether the run is (or may be) running: a live process of this host, or another
        host's (we cannot tell), or an unreadable lock; False for a process here that ended."""
        if self.pid < 0 or self.hostname != socket.gethostname():
            return True
        return _alive(self.pid)

    def why(self, path: Path) -> str:
        """Why the run is left alone, for a progress line or a note."""
        if self.pid < 0:
            return f"{path} is unreadable: remove it to redo the run"
        if self.hostname != socket.gethostname():
            since = f"{self.hostname} since {self.started}"
            return f"running elsewhere? ({since}): remove {path} to redo it"
        return f"running in process {self.pid} since {self.started} ({path})"

    def write(self, path: Path) -> bool:
        """Create ``path`` holding this lock, atomically; False when a lock is there already."""
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(
            json.dumps({"pid": self.pid, "hostname": self.hostname, "started": self.started}) + "\n"
        )
        try:
            os.link(tmp, path)  # fails when the file exists: no two sweeps both take the run
            return True
        except FileExistsError:
            return False
        finally:
            tmp.unlink(missing_ok=True)


@dataclass(frozen=True)
class Sweep:
    """A sweep: ``fit --config configs... OVERRIDES`` at each grid point and seed, under ``out``.

    Args:
        out: The sweep folder.
        configs: The ``--config`` files (or ``zoo:NAME``), as given (the runs are started from
            the same working directory).
        grid: Dotted key -> values (:func:`parse_grid`).
        seeds: One run per point and seed (``seed_everything``); None: the configs' own seed.
        overrides: Extra command-line arguments for every run, after the configs.
        wandb: Also log each run to an offline wandb run in its folder (group: the sweep's name).
        python: The interpreter that runs ``-m ttczoo fit``.
    """

    out: Path
    configs: tuple[str, ...]
    grid: dict[str, list[Any]]
    seeds: tuple[int, ...] | None = None
    overrides: tuple[str, ...] = ()
    wandb: bool = False
    python: str = sys.executable
    runs: list[Run] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", Path(self.out))
        owned = [k for k in SWEEP_OWNED_KEYS if k != "seed_everything" or self.seeds]
        for key in _override_keys(self.overrides):
            if key == "config":
                raise SweepError(
                    "--config (or -c) among the overrides: give every --config before them"
                )
            if linked_key(key) != key:
                raise SweepError(f"--{key}: the data follows the model, give --{linked_key(key)}")
            clash = [k for k in (*self.grid, *owned) if _overlapping(key, k)]
            if clash:
                raise SweepError(f"--{key}: the sweep sets {clash[0]} itself")
        object.__setattr__(self, "runs", plan_runs(self.grid, self.seeds))

    @property
    def name(self) -> str:
        return self.out.resolve().name

    def record(self) -> dict[str, Any]:
        """The contents of ``sweep.json``."""
        record = {
            "format": SWEEP_FORMAT,
            "configs": list(self.configs),
            "config_sha256": [_sha256(c) for c in self.configs],
            "overrides": list(self.overrides),
            "grid": self.grid,
            "seeds": None if self.seeds is None else list(self.seeds),
            "runs": [{"dir": r.dir, "point": r.point, "seed": r.seed} for r in self.runs],
        }
        return json.loads(json.dumps(record))  # as it reads back (tuples as lists, ...)

    def open(self) -> None:
        """Write ``sweep.json`` into a new (or empty) folder, or check that the one there
        describes this sweep (it is then resumed): the same configs (and their contents), grid
        (keys in the same order), seeds and overrides."""
        path = self.out / SWEEP_FILE
        record = self.record()
        if path.is_file():
            try:
                found = json.loads(path.read_text())
                if found.get("format") != SWEEP_FORMAT:
                    raise ValueError
            except (ValueError, AttributeError):
                raise SweepError(f"{path}: not a {SWEEP_FORMAT} file") from None
            differ = [
                k for k in ("configs", "overrides", "grid", "seeds") if found.get(k) != record[k]
            ]
            if "grid" not in differ and list(found.get("grid") or {}) != list(record["grid"]):
                differ.append("grid's key order")  # the folder names follow it
            if differ:
                raise SweepError(
                    f"{self.out} holds another sweep (its {', '.join(differ)} differ); "
                    "choose another --out"
                )
            # A sweep.json written before the digests were recorded has none to check.
            hashes = found.get("config_sha256") or record["config_sha256"]
            for config, before, now in zip(self.configs, hashes, record["config_sha256"]):
                if before != now:
                    raise SweepError(
                        f"--config {config}: changed since the sweep in {self.out} began; "
                        "restore the file, or give another --out"
                    )
            return
        # Folders but no sweep.json: not a sweep, and its folders are not ours to empty (a lone
        # file is fine: `sweep --print_commands > OUT/commands.txt` creates it first).
        if self.out.is_dir() and any(p.is_dir() for p in self.out.iterdir()):
            raise SweepError(f"{self.out} holds folders but no {SWEEP_FILE}; choose another --out")
        self.out.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record, indent=1) + "\n")

    def folder(self, run: Run) -> Path:
        return self.out / run.dir

    def is_finished(self, run: Run) -> bool:
        """The run's ``test_metrics.json`` reads as ``ttczoo.test_metrics/1``."""
        return finished_metrics(self.folder(run) / METRICS_FILE) is not None

    def is_broken(self, run: Run) -> bool:
        """The run has a ``test_metrics.json`` that is not a finished one."""
        return (self.folder(run) / METRICS_FILE).exists() and not self.is_finished(run)

    def holder(self, run: Run) -> Lock | None:
        """The lock of the sweep that runs ``run`` now, or None (no lock, or a stale one)."""
        lock = Lock.read(self.folder(run) / LOCK_FILE)
        return lock if lock is not None and lock.held() else None

    def run_config(self, run: Run) -> dict[str, Any]:
        """The run's ``sweep_run.yaml``: its point, seed, test after fit, and its loggers,
        checkpoints and test results in its folder (CSVLogger with name and version "" has the
        folder itself as log dir)."""
        folder = str(self.folder(run))
        loggers = [
            {
                "class_path": "lightning.pytorch.loggers.CSVLogger",
                "init_args": {"save_dir": folder, "name": "", "version": ""},
            }
        ]
        if self.wandb:
            loggers.append(
                {
                    "class_path": "lightning.pytorch.loggers.WandbLogger",
                    "init_args": {
                        "save_dir": folder,
                        "project": "ttczoo",
                        "offline": True,
                        "group": self.name,
                        "name": run.dir,
                    },
                }
            )
        config = _nested(run.point)
        if run.seed is not None:
            config["seed_everything"] = run.seed
        config["test_after_fit"] = True
        # A run that did not finish goes on from its last step (fit's own resume).
        config["ckpt_path"] = "last"
        config["fresh_if_no_last"] = True
        config.setdefault("trainer", {})["logger"] = loggers
        config["checkpoint"] = {"dirpath": str(Path(folder) / "checkpoints")}
        config["test_results"] = {"enabled": True, "output": None}
        return config

    def command(self, run: Run) -> list[str]:
        """The run's command line (from the sweep's working directory)."""
        configs = [
            a for c in (*self.configs, str(self.folder(run) / RUN_CONFIG)) for a in ("--config", c)
        ]
        return [self.python, "-m", "ttczoo", "fit", *configs, *self.overrides]

    def write_run_config(self, run: Run) -> None:
        """Write the run's ``sweep_run.yaml`` (through a rename: a fit reading it sees all)."""
        folder = self.folder(run)
        folder.mkdir(parents=True, exist_ok=True)
        text = yaml.safe_dump(self.run_config(run), sort_keys=False)
        tmp = folder / f".{RUN_CONFIG}.{os.getpid()}.tmp"
        tmp.write_text(f"# written by python -m ttczoo sweep: {run.label}\n{text}")
        os.replace(tmp, folder / RUN_CONFIG)

    def claim(self, run: Run) -> Lock | None:
        """Take ``run`` for this process: write its lock (removing a stale one, of a process
        here that ended), remove what its folder holds but the lock and what the run's resume
        needs (:data:`RESUMED_FILES`), and write its ``sweep_run.yaml``.

        Returns None, or the lock of the sweep that runs it now (the folder is left alone).
        """
        folder = self.folder(run)
        folder.mkdir(parents=True, exist_ok=True)
        path, mine = folder / LOCK_FILE, Lock.mine()
        for _ in range(3):
            if mine.write(path):
                break
            if (other := self.holder(run)) is not None:
                return other
            path.unlink(missing_ok=True)  # its sweep has ended: take the run
        else:
            raise SweepError(f"{path}: cannot take the run (another sweep keeps taking it)")
        for child in folder.iterdir():
            if child.name == LOCK_FILE or child.name.startswith(f".{LOCK_FILE}."):
                continue  # ours, or another sweep's lock being written
            if child.name in RESUMED_FILES:
                continue
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
        self.write_run_config(run)
        return None

    def release(self, run: Run) -> None:
        """Remove the run's lock if it is this process's."""
        path = self.folder(run) / LOCK_FILE
        lock = Lock.read(path)
        if lock is not None and (lock.pid, lock.hostname) == (os.getpid(), socket.gethostname()):
            path.unlink(missing_ok=True)


def pending_commands(sweep: Sweep) -> tuple[list[str], list[str]]:
    """Open the sweep, write each unfinished run's ``sweep_run.yaml`` and give their
    shell-quoted command lines (for a scheduler: each runs as is from the sweep's working
    directory), and notes. Nothing is removed: a fit overwrites what a folder holds; a run
    that a sweep runs now is left out (noted)."""
    sweep.open()
    commands, notes = [], []
    for run in sweep.runs:
        if sweep.is_finished(run):
            continue
        if (lock := sweep.holder(run)) is not None:
            notes.append(f"{run.dir}: left out, {lock.why(sweep.folder(run) / LOCK_FILE)}")
            continue
        if sweep.is_broken(run):
            notes.append(f"{run.dir}: its {METRICS_FILE} is not {METRICS_FORMAT}: run again")
        sweep.write_run_config(run)
        commands.append(shlex.join(sweep.command(run)))
    return commands, notes


def _die_with_parent() -> Callable[[], None] | None:
    """What the child runs before exec: die when the sweep dies, even by SIGKILL, so that no
    orphan writes into a folder the next sweep redoes (Linux only; elsewhere None)."""
    if not sys.platform.startswith("linux"):
        return None
    prctl = ctypes.CDLL(None, use_errno=True).prctl  # loaded here: the child only calls it
    parent = os.getpid()

    def set_death_signal() -> None:
        prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # the sweep died before the line above
            os._exit(1)

    return set_death_signal


def launch(command: Sequence[str], log: Path, *, echo: bool = False) -> int:
    """Run ``command`` in its own process group, its stdout and stderr appended to ``log`` (and
    to our stdout with ``echo``); its exit status. On KeyboardInterrupt the group is killed first.
    """
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}  # log.txt as it happens
    with open(log, "ab") as sink:  # a resumed run's log goes on after the killed attempt's
        child = subprocess.Popen(
            list(command),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=_die_with_parent(),
            env=env,
        )
        try:
            while chunk := os.read(child.stdout.fileno(), 1 << 16):
                sink.write(chunk)
                sink.flush()
                if echo:
                    sys.stdout.buffer.write(chunk)
                    sys.stdout.flush()
            return child.wait()
        except BaseException:
            # SIGKILL, not SIGINT: Lightning turns SIGINT into a graceful stop, after which
            # test_after_fit would test (and mark finished) a half-trained model.
            try:
                os.killpg(child.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            child.wait()
            raise
        finally:
            child.stdout.close()


def format_duration(seconds: float) -> str:
    """``45 s``, ``2 min 10 s``, ``1 h 5 min``."""
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60} s"
    return f"{s // 3600} h {s % 3600 // 60} min"


def _finished_text(path: Path, *, with_ratio: bool) -> str:
    """``MAE 0.934 s (0.61x constant)`` from a run's test_metrics.json."""
    try:
        metrics = finished_metrics(path) or {}
        mae = metrics["model"]["mae"]
        constant = (metrics.get("constant") or {}).get("mae")
    except (KeyError, TypeError, AttributeError):
        return f"{path.name} without a model MAE"
    if not isinstance(mae, (int, float)):
        return "MAE -"
    ratio = (
        f" ({mae / constant:.2f}x constant)"
        if with_ratio and isinstance(constant, (int, float)) and constant > 0
        else ""
    )
    return f"MAE {mae:.3f} s{ratio}"


def _tail(path: Path, lines: int = 5) -> list[str]:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return []
    return [line for line in text.replace("\r", "\n").splitlines() if line.strip()][-lines:]


def run_sweep(
    sweep: Sweep,
    *,
    verbose: bool = False,
    launcher: Callable[..., int] = launch,
    out: TextIO | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> int:
    """Run the sweep's unfinished runs in order, a progress line each; the number that failed.

    Each run is taken (:meth:`Sweep.claim`) when its turn comes: one that another sweep runs now
    is skipped, so two sweeps of one folder share its runs. A failed run does not stop the sweep.
    KeyboardInterrupt stops the running one (it goes on from its last checkpoint next time), says
    which, and propagates.

    Args:
        launcher: ``launcher(command, log_path, echo=verbose) -> exit status`` (:func:`launch`).
        out: Where the progress lines go (default stdout).
    """
    out = out or sys.stdout
    sweep.open()
    n, failed, skipped = len(sweep.runs), 0, 0
    done = sum(sweep.is_finished(run) for run in sweep.runs)
    print(f"sweep {sweep.out}: {n} runs, {done} finished before", file=out, flush=True)
    for i, run in enumerate(sweep.runs, 1):
        head = f"[{i}/{n}] {run.label}: "
        metrics, log = sweep.folder(run) / METRICS_FILE, sweep.folder(run) / LOG_FILE
        if sweep.is_finished(run):
            print(f"{head}finished before ({_finished_text(metrics, with_ratio=False)})", file=out)
            continue
        broken = sweep.is_broken(run)
        if (lock := sweep.claim(run)) is not None:
            skipped += 1
            print(f"{head}skipped, {lock.why(sweep.folder(run) / LOCK_FILE)}", file=out, flush=True)
            continue
        if broken:
            print(f"{head}its {METRICS_FILE} was not {METRICS_FORMAT}: run again", file=out)
        # The line is completed when the run ends; with the run's output streamed, repeated.
        print(
            f"{head}running, log {log}" if verbose else head,
            end="\n" if verbose else "",
            file=out,
            flush=True,
        )
        head = head if verbose else ""
        start = clock()
        try:
            status = launcher(sweep.command(run), log, echo=verbose)
        except KeyboardInterrupt:
            print(f"{head}interrupted; it resumes next time", file=out, flush=True)
            raise
        finally:
            sweep.release(run)
        took = format_duration(clock() - start)
        if sweep.is_finished(run):
            note = "" if status == 0 else f" (but exit {status})"
            text = _finished_text(metrics, with_ratio=True)
            print(f"{head}{text} in {took}{note}", file=out, flush=True)
            continue
        failed += 1
        why = (
            f"exit {status}"
            if status
            else f"exit 0, its {METRICS_FILE} not {METRICS_FORMAT}"
            if metrics.exists()
            else f"exit 0 without {METRICS_FILE}"
        )
        print(f"{head}failed ({why}) after {took}, see {log}", file=out)
        for line in _tail(log):
            print(f"    {line}", file=out)
        out.flush()
    others = f", {skipped} skipped (running elsewhere)" if skipped else ""
    print(
        f"{n} runs: {n - failed - skipped} finished, {failed} failed{others}", file=out, flush=True
    )
    return failed
