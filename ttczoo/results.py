"""A run folder's test results: the two files ``test`` and ``baseline --out`` write and
``report`` and ``sweep`` read.

    test_predictions.csv   recording, end_frame, ttc_s_pred, ttc_s: one row per window with a target
    test_metrics.json      format ttczoo.test_metrics/1: method, architecture, num_frames, seed,
                           data, split, horizon_s, bucket_edges, model and constant (HorizonMAE
                           results), checkpoint, predictions

Both go through a temporary file and a rename, the JSON last, so a folder holding
``test_metrics.json`` holds a finished test and never half of one.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "METRICS_FILE",
    "METRICS_FORMAT",
    "PREDICTIONS_FILE",
    "SWEEP_FILE",
    "SWEEP_FORMAT",
    "data_identity",
    "json_ready",
    "test_record",
    "write_run_results",
]

METRICS_FILE, PREDICTIONS_FILE = "test_metrics.json", "test_predictions.csv"
METRICS_FORMAT = "ttczoo.test_metrics/1"
#: A sweep folder's list of its runs (``python -m ttczoo sweep`` writes it, ``report`` reads it).
SWEEP_FILE, SWEEP_FORMAT = "sweep.json", "ttczoo.sweep/1"


def test_record(
    datamodule,
    *,
    method: str,
    architecture: dict | None,
    seed: int | None,
    bucket_edges: Sequence[float],
    model: dict,
    constant: dict | None,
    checkpoint: str | None,
    split: str = "test",
) -> dict:
    """The ``test_metrics.json`` record of ``method`` scored on ``datamodule``'s ``split``
    (``model`` and ``constant``: :class:`~ttczoo.metrics.HorizonMAE` results on its windows)."""
    description, identity = data_identity(datamodule, split)
    return {
        "format": METRICS_FORMAT,
        "method": method,
        "architecture": architecture,
        "num_frames": datamodule.num_frames,
        "seed": seed,
        "data": description,
        "data_id": identity,
        "split": split,
        "horizon_s": float(datamodule.horizon_s),
        "bucket_edges": [float(e) for e in bucket_edges],
        "model": model,
        "constant": constant,
        "checkpoint": checkpoint,
        "predictions": PREDICTIONS_FILE,
    }


def data_identity(datamodule, split: str = "test") -> tuple[str, str]:
    """The data's description without folders above its own, and a 12-hex-digit identity.

    The identity covers what decides a split's windows and nothing of where the files lie: the
    source's kind and settings (paths left out), the split's recording names and the window
    rule. Two runs with the same identity scored the same windows (up to ``num_frames``: more
    frames a window, a subset of the end frames).
    """
    source = datamodule.source
    config = source.config() if hasattr(source, "config") else {}
    paths: list[str] = []
    settings = _without_paths(config.get("init_args", {}), paths)
    description = source.describe()
    for path in sorted(paths, key=len, reverse=True):  # /a/b/c before /a/b
        description = description.replace(path, Path(path).name)
    windows = datamodule.windows(split, with_targets_only=False)
    names = datamodule.recording_names()
    blob = {
        "source": str(config.get("class_path", type(source).__name__)).rsplit(".", 1)[-1],
        "settings": settings,
        "recordings": sorted({names[r] for r in set(windows.recording.tolist())}),
        "frame_stride": int(windows.frame_stride),
        "window_step": int(getattr(datamodule, "eval_window_step", 1)),
        "fps": float(datamodule.fps),
        "horizon_s": float(datamodule.horizon_s),
    }
    digest = hashlib.sha1(json.dumps(json_ready(blob), sort_keys=True).encode()).hexdigest()
    return description, digest[:12]


#: Source settings that name files or folders: where the data lies, not what it is.
_PATH_KEYS = ("path", "paths", "file", "files", "root", "folder")


def _without_paths(value: Any, paths: list[str]) -> Any:
    """``value`` without its file paths (strings under a key of :data:`_PATH_KEYS` or holding
    a separator, and mappings under such a key); the paths go to ``paths``."""
    if isinstance(value, dict):
        kept = {}
        for k, v in value.items():
            if str(k) in _PATH_KEYS or (isinstance(v, str) and os.sep in v):
                paths.extend(_strings(v))
            else:
                kept[k] = _without_paths(v, paths)
        return kept
    if isinstance(value, (list, tuple)):
        return [_without_paths(v, paths) for v in value]
    return value


def _strings(value: Any) -> list[str]:
    if isinstance(value, str):
        return [value]
    if isinstance(value, dict):
        value = list(value.values())
    if isinstance(value, (list, tuple)):
        return [s for v in value for s in _strings(v)]
    return []


def write_run_results(
    folder: str | Path, metrics: dict, rows: Iterable[tuple[Any, int, float, float]]
) -> Path:
    """Write ``rows`` (recording, end_frame, predicted s, true s) and then ``metrics`` into
    ``folder``; returns the path of ``test_metrics.json``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(["recording", "end_frame", "ttc_s_pred", "ttc_s"])
    writer.writerows([r, int(e), f"{p:.4f}", f"{t:.4f}"] for r, e, p, t in rows)
    _write_atomic(folder / PREDICTIONS_FILE, text.getvalue())
    path = folder / METRICS_FILE
    _write_atomic(path, json.dumps(json_ready(metrics), indent=1) + "\n")
    return path


def json_ready(value: Any) -> Any:
    """Plain JSON values: NaN and infinities as None, tuples as lists, tensors and numpy
    scalars as numbers, anything else as its string."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if hasattr(value, "tolist"):  # tensors, numpy arrays and scalars
        return json_ready(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (bool, int, str)):
        return value
    return str(value)


def _write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that no reader ever sees half of it."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
