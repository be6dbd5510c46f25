"""Resume after ``kill -9`` and DDP test equality on a quickstart-sized run, in one run.

    python benchmarks/reliability.py [--config configs/quickstart.yaml] [--epochs 2]
                                     [--kill-after-step S] [--out runs/reliability]

1. **Uninterrupted:** ``fit`` of the config for ``--epochs`` epochs (its world, batch size,
   augmentation and loader workers as configured; CSV logger only, ``last.ckpt`` every 20 steps).
2. **Killed and resumed:** the same ``fit`` started again in a new folder; once its ``last.ckpt``
   holds step ``--kill-after-step`` or later (default: the middle of the last epoch), its whole
   process group (trainer and loader workers) gets SIGKILL from outside, as ``kill -9`` would,
   while it trains on. Then ``fit ... --ckpt_path last`` resumes it. The script prints both
   runs' val MAE per epoch, the step of the checkpoint the kill left, and the largest difference
   between the two runs' final weights.
3. **DDP:** ``test`` of the uninterrupted run's ``last.ckpt`` on one process and on two
   (``--trainer.strategy ddp --trainer.devices 2``, gloo on the CPU): MAE, constant baseline
   and every bucket's count and MAE side by side, and whether the prediction files agree.

Nothing is downloaded; the world comes from the cache (generated on first use).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
LAST_EVERY_N_STEPS = 20


def fit_args(config: str, out: Path, name: str, epochs: int) -> list[str]:
    logger = f"{{class_path: CSVLogger, init_args: {{save_dir: {out}, name: {name}}}}}"
    return [
        "fit",
        "--config",
        config,
        "--trainer.max_epochs",
        str(epochs),
        "--trainer.logger",
        logger,
        "--trainer.enable_progress_bar",
        "false",
        "--checkpoint.last_every_n_steps",
        str(LAST_EVERY_N_STEPS),
        "--test_after_fit",
        "false",
    ]


def run(args: list[str], *, log: Path, env: dict[str, str]) -> float:
    """Run ``python -m ttczoo ARGS`` to its end (output to ``log``); seconds taken."""
    start = time.monotonic()
    with open(log, "ab") as sink:
        done = subprocess.run(
            [sys.executable, "-m", "ttczoo", *args], stdout=sink, stderr=subprocess.STDOUT, env=env
        )
    if done.returncode != 0:
        sys.exit(
            f"python -m ttczoo {' '.join(args[:1])} failed (exit {done.returncode}): see {log}"
        )
    return time.monotonic() - start


def step_of(ckpt: Path) -> int | None:
    """The checkpoint's global step, or None while there is none (it is replaced atomically)."""
    try:
        return int(torch.load(ckpt, map_location="cpu", weights_only=True)["global_step"])
    except (FileNotFoundError, RuntimeError, EOFError, KeyError):
        return None


def kill_after(args: list[str], ckpt: Path, step: int, *, log: Path, env: dict[str, str]) -> int:
    """Start the fit, SIGKILL its process group once ``ckpt`` holds ``step`` or later; the step
    the killed process had reached by its last checkpoint."""
    with open(log, "ab") as sink:
        child = subprocess.Popen(
            [sys.executable, "-m", "ttczoo", *args],
            stdout=sink,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
        )
    try:
        while (reached := step_of(ckpt)) is None or reached < step:
            if child.poll() is not None:
                sys.exit(f"the fit to be killed ended by itself (exit {child.returncode}): {log}")
            time.sleep(0.5)
        time.sleep(3.0)  # training goes on past the checkpoint: work the kill loses
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
        child.wait()
    return step_of(ckpt)


def val_mae(run_dir: Path) -> dict[int, str]:
    """Epoch -> val/mae as the CSV logger wrote it (every digit it kept)."""
    with open(run_dir / "metrics.csv", newline="") as f:
        return {int(r["epoch"]): r["val/mae"] for r in csv.DictReader(f) if r.get("val/mae")}


def weights(ckpt: Path) -> dict[str, torch.Tensor]:
    return torch.load(ckpt, map_location="cpu", weights_only=True)["state_dict"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="configs/quickstart.yaml")
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--kill-after-step", type=int, help="default: the middle of the last epoch")
    parser.add_argument("--out", type=Path, default=Path("runs/reliability"))
    opts = parser.parse_args()
    out = opts.out.resolve()
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    env = {**os.environ, "WANDB_MODE": "disabled", "PYTHONPATH": str(REPO)}
    log = out / "log.txt"
    print(f"{opts.config}, {opts.epochs} epochs; output of every command in {log}", flush=True)

    straight_s = run(fit_args(opts.config, out, "straight", opts.epochs), log=log, env=env)
    straight = out / "straight" / "version_0"
    total = step_of(straight / "checkpoints" / "last.ckpt")
    kill_step = opts.kill_after_step or int(total * (opts.epochs - 0.5) / opts.epochs)
    killed_args = fit_args(opts.config, out, "killed", opts.epochs)
    killed = out / "killed" / "version_0"
    last = killed / "checkpoints" / "last.ckpt"
    kill_start = time.monotonic()
    kept_step = kill_after(killed_args, last, kill_step, log=log, env=env)
    killed_s = time.monotonic() - kill_start
    resume_s = run([*killed_args, "--ckpt_path", "last"], log=log, env=env)

    a, b = val_mae(straight), val_mae(killed)
    final = {
        k: weights(p / "checkpoints" / "last.ckpt") for k, p in (("a", straight), ("b", killed))
    }
    steps = [step_of(p / "checkpoints" / "last.ckpt") for p in (straight, killed)]
    diff = max(
        float((final["a"][k].float() - final["b"][k].float()).abs().max()) for k in final["a"]
    )
    print(f"\nuninterrupted fit: {straight_s:.0f} s, {steps[0]} steps")
    print(
        f"killed: SIGKILL to the process group after its last.ckpt of step {kept_step} "
        f"({killed_s:.0f} s in); resumed: {resume_s:.0f} s, ended at step {steps[1]}"
    )
    print("\n| epoch | val MAE uninterrupted | val MAE killed + resumed | equal |")
    print("|---:|---:|---:|:---:|")
    for epoch in sorted(set(a) | set(b)):
        print(f"| {epoch} | {a.get(epoch, '-')} | {b.get(epoch, '-')} | "
              f"{'yes' if a.get(epoch) == b.get(epoch) else 'NO'} |")  # fmt: skip
    print(f"\nlargest |difference| of the final weights: {diff:.3g} ({len(final['a'])} tensors)")

    ckpt = straight / "checkpoints" / "last.ckpt"
    results = {}
    for name, extra in (("1 process", []), ("2 processes (DDP, gloo)", ["--trainer.strategy",
                        "ddp", "--trainer.devices", "2"])):  # fmt: skip
        folder = out / f"test_{len(results) + 1}"
        test = ["test", "--config", opts.config, "--ckpt_path", str(ckpt), "--trainer.devices",
                "1", *extra, "--test_results.output", str(folder),
                "--test_plots.enabled", "false"]  # fmt: skip
        took = run(test, log=log, env=env)
        results[name] = (json.loads((folder / "test_metrics.json").read_text()), folder, took)
    (one, one_dir, one_s), (two, two_dir, two_s) = results.values()
    print(f"\ntest of {ckpt.relative_to(out)}: 1 process {one_s:.0f} s, 2 processes {two_s:.0f} s")
    print("\n| | 1 process | 2 processes | equal |\n|---|---:|---:|:---:|")
    rows = [("windows", one["model"]["count"], two["model"]["count"]),
            ("MAE (s)", one["model"]["mae"], two["model"]["mae"]),
            ("constant MAE (s)", one["constant"]["mae"], two["constant"]["mae"])]  # fmt: skip
    for key in (k[4:] for k in one["model"] if k.startswith("mae_")):
        pair = [(m["model"][f"count_{key}"], m["model"][f"mae_{key}"]) for m in (one, two)]
        rows.append((f"bucket {key} s: windows, MAE", *pair))
    for label, x, y in rows:
        print(f"| {label} | {x} | {y} | {'yes' if x == y else 'NO'} |")
    same = sorted((one_dir / "test_predictions.csv").read_text().splitlines()) == sorted(
        (two_dir / "test_predictions.csv").read_text().splitlines()
    )
    print(f"\ntest_predictions.csv, as sets of rows: {'identical' if same else 'DIFFER'}")


if __name__ == "__main__":
    main()
