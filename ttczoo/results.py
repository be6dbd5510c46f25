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
import io
import json
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = [
    "METRICS_FILE",
    "METRICS_FORMAT",
    "PREDICTIONS_FILE",
    "SWEEP_FILE",
    "SWEEP_FORMAT",
    "json_ready",
    "write_run_results",
]

METRICS_FILE, PREDICTIONS_FILE = "test_metrics.json", "test_predictions.csv"
METRICS_FORMAT = "ttczoo.test_metrics/1"
#: A sweep folder's list of its runs (``python -m ttczoo sweep`` writes it, ``report`` reads it).
SWEEP_FILE, SWEEP_FORMAT = "sweep.json", "ttczoo.sweep/1"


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
