"""Fake run and sweep folders with known numbers, as ``test`` and ``sweep`` write them.

A run's windows are those of ``RECORDINGS`` recordings with end frames ``num_frames - 1 ...
LAST_FRAME`` (more frames: a subset, as for real runs); the true TTC is a fixed function of the
window and the prediction is the truth plus the run's ``error_s`` (a number or one per window).
The metrics in test_metrics.json are computed from those predictions, so they agree with the CSV.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ttczoo.plots import bucket_mae

RECORDINGS, LAST_FRAME = 5, 40
DATA = "synthetic world v3 (seed 0, 5 recordings x 4 s, 16 px)"
EDGES = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)


def windows(num_frames: int) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Recording names, end frames and true TTC (0.1 ... 6.0 s) of a run's test windows."""
    recs, ends = [], []
    for r in range(RECORDINGS):
        for end in range(num_frames - 1, LAST_FRAME + 1):
            recs.append(f"rec{r:02d}")
            ends.append(end)
    ends_a = np.array(ends)
    rec_a = np.array([int(r[3:]) for r in recs])
    true = ((rec_a * 7 + ends_a) % 60 + 1) / 10.0
    return recs, ends_a, true


def metrics(pred: np.ndarray, true: np.ndarray, edges=EDGES) -> dict[str, float | None]:
    """A "model" block as HorizonMAE computes it (population std; null for an empty bucket)."""
    err = np.abs(pred - true)
    block = {"mae": float(err.mean()), "std": float(err.std()), "count": float(len(err))}
    counts, maes = bucket_mae(pred, true, edges)
    for lo, hi, c, m in zip(edges[:-1], edges[1:], counts, maes):
        block[f"mae_{lo:g}-{hi:g}"] = float(m)
        block[f"count_{lo:g}-{hi:g}"] = float(c)
    return {k: None if v != v else v for k, v in block.items()}


def write_run(
    folder: Path,
    *,
    method: str = "resnet8+concat+regression",
    num_frames: int = 6,
    seed: int | None = 0,
    error_s: float | np.ndarray = 0.5,
    constant_s: float = 3.0,
    data: str = DATA,
    horizon_s: float = 6.0,
    edges=EDGES,
    predictions: bool = True,
    architecture: dict | None | str = "default",
    checkpoint: str | None = None,
    data_id: str | None = None,
) -> Path:
    """A run folder: test_metrics.json (+ test_predictions.csv) for predictions true + error_s
    (no "data_id" unless given, as from writers before it)."""
    folder.mkdir(parents=True, exist_ok=True)
    recs, ends, true = windows(num_frames)
    if method == "constant":  # the baseline itself: its model block is its constant block
        error_s = constant_s - true
    pred = true + np.broadcast_to(np.asarray(error_s, dtype=np.float64), true.shape)
    if architecture == "default":
        architecture = None if method == "constant" else {"backbone": "resnet8"}
    doc = {
        "format": "ttczoo.test_metrics/1",
        "method": f"{method}, {num_frames} frames" if method != "constant" else method,
        "architecture": architecture,
        "num_frames": num_frames,
        "seed": seed,
        "data": data,
        "split": "test",
        "horizon_s": horizon_s,
        "bucket_edges": list(edges),
        "model": metrics(pred, true, edges),
        "constant": metrics(np.full_like(true, constant_s), true, edges),
        "checkpoint": checkpoint,
        "predictions": "test_predictions.csv" if predictions else None,
        **({} if data_id is None else {"data_id": data_id}),
    }
    (folder / "test_metrics.json").write_text(json.dumps(doc, indent=2))
    if predictions:
        with open(folder / "test_predictions.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["recording", "end_frame", "ttc_s_pred", "ttc_s"])
            for r, e, p, t in zip(recs, ends, pred, true):
                writer.writerow([r, int(e), f"{p:.4f}", f"{t:.4f}"])
    return folder


def noisy_errors(num_frames: int, seed: int | None) -> np.ndarray:
    """Signed errors around ±(1 / frames) s, a different draw per seed."""
    n = len(windows(num_frames)[2])
    rng = np.random.default_rng([num_frames, seed or 0])
    return rng.normal(0.0, 1.0 / num_frames, n) + rng.choice([-1, 1], n) / num_frames


def write_sweep(
    folder: Path,
    frames=(2, 3),
    seeds=(0, 1),
    *,
    extra: dict | None = None,
    unfinished: tuple[str, ...] = (),
    error_s=None,
) -> Path:
    """A sweep folder (sweep.json) over model.num_frames (and ``extra`` fixed grid keys) and
    seeds; runs named in ``unfinished`` get a folder but no test_metrics.json. A run's errors:
    ``error_s(num_frames, seed)`` (default: noise that shrinks with the frames)."""
    error_s = error_s or noisy_errors
    records = []
    for n in frames:
        for seed in seeds:
            point = {"model.num_frames": n, **(extra or {})}
            name = ",".join(f"{k}={v}" for k, v in point.items()) + f"/seed{seed}"
            records.append({"dir": name, "point": point, "seed": seed})
            if name in unfinished:
                (folder / name).mkdir(parents=True)
            else:
                write_run(folder / name, num_frames=n, seed=seed, error_s=error_s(n, seed))
    grid = {"model.num_frames": list(frames), **{k: [v] for k, v in (extra or {}).items()}}
    doc = {
        "format": "ttczoo.sweep/1",
        "configs": ["configs/quickstart.yaml"],
        "overrides": [],
        "grid": grid,
        "seeds": list(seeds),
        "runs": records,
    }
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "sweep.json").write_text(json.dumps(doc, indent=2))
    return folder
