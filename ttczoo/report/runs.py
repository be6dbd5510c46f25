"""Run, sweep and summary folders read into :class:`Run` records: what a report is made of.

An input is a run folder (``test_metrics.json``, written by ``test`` or ``fit --test_after_fit
true``, beside ``test_predictions.csv``), a sweep folder (``sweep.json`` of ``python -m ttczoo
sweep``), a ``runs.json`` summary a previous report wrote (no predictions; a folder holding one
is read as a summary only when it is neither a run nor a sweep folder), or any other folder:
every run and sweep folder below it. ``LABEL=PATH`` names the runs under PATH.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from ttczoo.results import METRICS_FILE, METRICS_FORMAT, SWEEP_FILE, SWEEP_FORMAT

__all__ = [
    "METRICS_FILE",
    "SUMMARY_FILE",
    "SWEEP_FILE",
    "InputError",
    "Run",
    "check_comparable",
    "check_out_dir",
    "check_out_of_runs",
    "data_field",
    "load_runs",
    "parse_input",
    "read_errors",
    "read_summary",
    "summary_json",
]

SUMMARY_FILE, SUMMARY_FORMAT = "runs.json", "ttczoo.report_runs/1"
#: Grid keys that set the frames per window: a sweep over them is one Table I series.
FRAME_KEYS = ("model.num_frames", "data.num_frames")
#: The keys of test_metrics.json a report reads.
REQUIRED = (
    "method",
    "num_frames",
    "seed",
    "data",
    "split",
    "horizon_s",
    "bucket_edges",
    "model",
    "constant",
)
#: What must agree between runs of one report besides the data (:func:`data_field`), and
#: whether --allow_mixed_data lets it differ.
COMPARED = (("split", True), ("horizon_s", False), ("bucket_edges", False))


class InputError(ValueError):
    """A problem with the inputs or --out as given, not with the files read: a usage error."""


@dataclass(frozen=True)
class Run:
    """One tested run: its label in the report and its ``test_metrics.json`` (nulls as NaN).

    ``source`` is the run folder as given (or as the summary recorded it); ``predictions`` the
    per-window CSV, None when there is none (a summary's runs). ``data`` describes the test
    data for captions; ``data_id`` (None from older writers) is its identity: a digest of the
    source's kind and content settings without paths, the split, the test recordings' names and
    the window rule. ``checkpoint`` is the tested checkpoint (None: a baseline).
    """

    label: str
    method: str
    num_frames: int
    seed: int | None
    data: str
    split: str
    horizon_s: float
    bucket_edges: tuple[float, ...]
    model: dict[str, float]
    constant: dict[str, float]
    architecture: dict | None
    source: str
    predictions: Path | None = None
    data_id: str | None = None
    checkpoint: str | None = None

    def to_json(self) -> dict:
        """The summary record: everything the tables read, NaN as null."""
        return {
            "label": self.label,
            "method": self.method,
            "num_frames": self.num_frames,
            "seed": self.seed,
            "data": self.data,
            "data_id": self.data_id,
            "split": self.split,
            "horizon_s": self.horizon_s,
            "bucket_edges": list(self.bucket_edges),
            "architecture": self.architecture,
            "checkpoint": self.checkpoint,
            "model": _nulls(self.model),
            "constant": _nulls(self.constant),
            "run": self.source,
        }


def _nulls(block: dict[str, float]) -> dict[str, float | None]:
    return {k: None if v != v else v for k, v in block.items()}


def _block(value, where: str) -> dict[str, float]:
    if not isinstance(value, dict) or "mae" not in value or "count" not in value:
        raise ValueError(f"{where}: expected metrics with 'mae' and 'count', got {value!r}")
    return {k: math.nan if v is None else float(v) for k, v in value.items()}


def _record(doc: dict, where: str, *, label: str, source: str, predictions: Path | None) -> Run:
    """A Run from a test_metrics.json document or a summary record (``where`` names it)."""
    missing = [k for k in REQUIRED if k not in doc]
    if missing:
        raise ValueError(f"{where}: no {missing[0]!r}")
    model = _block(doc["model"], f"{where} 'model'")
    constant = _block(doc["constant"], f"{where} 'constant'")
    try:
        return Run(
            label=label,
            method=str(doc["method"]),
            num_frames=int(doc["num_frames"]),
            seed=None if doc["seed"] is None else int(doc["seed"]),
            data=str(doc["data"]),
            split=str(doc["split"]),
            horizon_s=float(doc["horizon_s"]),
            bucket_edges=tuple(float(e) for e in doc["bucket_edges"]),
            model=model,
            constant=constant,
            architecture=doc.get("architecture"),
            source=source,
            predictions=predictions,
            data_id=None if doc.get("data_id") is None else str(doc["data_id"]),
            checkpoint=None if doc.get("checkpoint") is None else str(doc["checkpoint"]),
        )
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: {e}") from None


def _read_json(path: Path, fmt: str) -> dict:
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not readable JSON ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise ValueError(f"{path}: expected format {fmt!r}, got {got!r}")
    return doc


def default_label(method: str, num_frames: int) -> str:
    """The method without its frames ("resnet8+concat+regression, 6 frames" -> "resnet8+concat+
    regression"), so runs that differ only in frames form one series."""
    return re.sub(rf",\s*{num_frames} frames?$", "", method)


def read_run(folder: Path, *, label: str | None = None, seed: int | None = None) -> Run:
    """The run in ``folder`` (its test_metrics.json); ``seed`` fills a null seed (a sweep's)."""
    path = folder / METRICS_FILE
    doc = _read_json(path, METRICS_FORMAT)
    if doc.get("seed") is None:
        doc = {**doc, "seed": seed}
    predictions = doc.get("predictions")
    run = _record(
        doc,
        str(path),
        label=label or "",
        source=str(folder),
        predictions=folder / predictions if predictions else None,
    )
    return (
        run if label is not None else replace(run, label=default_label(run.method, run.num_frames))
    )


def _value(value) -> str:
    return value if isinstance(value, str) else json.dumps(value)


def read_sweep(folder: Path, *, label: str | None = None) -> tuple[list[Run], list[str]]:
    """The finished runs of the sweep in ``folder`` and a note on the unfinished ones.

    A run's label is ``label`` (default: the sweep folder's name) and its grid point's keys
    other than the frames (``lr_sweep model.optimizer.init_args.lr=0.001``).
    """
    path = folder / SWEEP_FILE
    doc = _read_json(path, SWEEP_FORMAT)
    name = label or folder.resolve().name
    runs, unfinished = [], []
    for record in doc.get("runs", []):
        if not isinstance(record, dict) or not isinstance(record.get("dir"), str):
            raise ValueError(f"{path}: a run without a 'dir': {record!r}")
        run_dir = folder / record["dir"]
        if not (run_dir / METRICS_FILE).is_file():
            unfinished.append(record["dir"])
            continue
        point = record.get("point", {})
        keys = " ".join(f"{k}={_value(v)}" for k, v in point.items() if k not in FRAME_KEYS)
        runs.append(read_run(run_dir, label=f"{name} {keys}".strip(), seed=record.get("seed")))
    if not runs:
        raise ValueError(f"{path}: none of its {len(unfinished)} runs has finished")
    notes = []
    if unfinished:
        notes.append(
            f"{folder}: {len(unfinished)} of {len(unfinished) + len(runs)} runs unfinished, "
            f"left out: {', '.join(unfinished)}"
        )
    return runs, notes


def read_summary(path: Path, *, label: str | None = None) -> list[Run]:
    """The runs of a ``runs.json`` a report wrote (no predictions: no bootstrap), each with its
    recorded label, or ``label`` for all."""
    doc = _read_json(path, SUMMARY_FORMAT)
    runs = []
    for i, record in enumerate(doc.get("runs", [])):
        where = f"{path} run {i}"
        if not isinstance(record, dict):
            raise ValueError(f"{where}: expected an object, got {record!r}")
        runs.append(
            _record(
                record,
                where,
                label=label or str(record.get("label", "")),
                source=str(record.get("run", "")),
                predictions=None,
            )
        )
    if not runs:
        raise ValueError(f"{path}: no runs")
    return runs


def summary_json(runs: Sequence[Run]) -> str:
    """The ``runs.json`` text of ``runs`` (deterministic: the same runs give the same bytes)."""
    doc = {"format": SUMMARY_FORMAT, "runs": [r.to_json() for r in runs]}
    return json.dumps(doc, indent=2, allow_nan=False) + "\n"


def _kind(folder: Path) -> str:
    """``sweep``, ``run``, ``summary`` (a report's folder) or ``folder``, in that order."""
    for kind, name in (("sweep", SWEEP_FILE), ("run", METRICS_FILE), ("summary", SUMMARY_FILE)):
        if (folder / name).is_file():
            return kind
    return "folder"


def _below(folder: Path, label: str | None) -> tuple[list[Run], list[str]]:
    """Every run and sweep folder at or below ``folder`` (sorted; hidden folders skipped)."""
    kind = _kind(folder)
    if kind == "sweep":
        return read_sweep(folder, label=label)
    if kind == "run":
        # A run's own results stand for it; `test` of its other checkpoints writes more below
        # (<run>/test/<checkpoint>/): named, so that they can be given as inputs of their own.
        nested = sorted(p.parent for p in folder.glob(f"*/**/{METRICS_FILE}"))
        notes = [
            f"{path}: test results of another checkpoint of {folder}, not read; give the "
            "folder as an input of its own to report them"
            for path in nested
            if not any(part.startswith(".") for part in path.relative_to(folder).parts)
        ]
        return [read_run(folder, label=label)], notes
    runs, notes = [], []
    for child in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        found, found_notes = _below(child, label)
        runs += found
        notes += found_notes
    return runs, notes


def parse_input(text: str) -> tuple[str | None, Path]:
    """``PATH`` or ``LABEL=PATH`` -> (label or None, path); a path that exists wins (sweep run
    folders have ``=`` in their names)."""
    if Path(text).exists() or "=" not in text:
        return None, Path(text)
    label, path = text.split("=", 1)
    if not label:
        raise InputError(f"{text}: empty label (LABEL=PATH)")
    return label, Path(path)


def read_input(text: str) -> tuple[list[Run], list[str]]:
    """The runs of one input (see the module's docstring) and its notes."""
    label, path = parse_input(text)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    if path.is_file():
        if path.name == METRICS_FILE:
            return [read_run(path.parent, label=label)], []
        return read_summary(path, label=label), []
    if _kind(path) == "summary":
        return read_summary(path / SUMMARY_FILE, label=label), []
    runs, notes = _below(path, label)
    if not runs:
        raise ValueError(f"{path}: no run folder ({METRICS_FILE}) or sweep ({SWEEP_FILE}) in it")
    return runs, notes


def check_out_dir(inputs: Iterable[str | Path], out_dir: str | Path) -> None:
    """Raise ValueError when the report folder ``out_dir`` is an input folder (a summary's
    folder aside: it is read before it is rewritten) or lies inside a run or sweep folder
    given as input (``PATH``, ``LABEL=PATH`` or a run's ``test_metrics.json``)."""
    out = Path(out_dir).resolve()
    for text in inputs:
        _, path = parse_input(str(text))
        folder = path.parent if path.is_file() and path.name == METRICS_FILE else path
        if not folder.is_dir():
            continue  # a runs.json, or nothing (reading it says so)
        kind, where = _kind(folder), folder.resolve()
        if kind in ("sweep", "run") and (out == where or where in out.parents):
            inside = "is" if out == where else "is inside"
            raise InputError(
                f"--out {out_dir} {inside} the {kind} folder {folder} given as input; "
                "choose another --out"
            )
        if out == where and kind != "summary":
            raise InputError(f"--out {out_dir} is the input {folder}; choose another --out")


def _run_and_sweep_folders(run: Run) -> list[tuple[str, Path]]:
    """The folder of ``run`` (when it is on disk: not a summary's record of one gone) and the
    sweep folders above it, as (kind, folder)."""
    folder = Path(run.source)
    if not (folder / METRICS_FILE).is_file():
        return []
    found = [("run", folder)]
    found += [("sweep", p) for p in folder.resolve().parents if (p / SWEEP_FILE).is_file()]
    return found


def check_out_of_runs(runs: Sequence[Run], out_dir: str | Path) -> None:
    """Raise InputError when ``out_dir`` is or lies inside the folder of a run read, or of the
    sweep it belongs to: runs found below an input folder are held to the rule of
    :func:`check_out_dir` too (a report in a run folder would be read as part of the run)."""
    out = Path(out_dir).resolve()
    for run in runs:
        for kind, folder in _run_and_sweep_folders(run):
            where = folder.resolve()
            if out == where or where in out.parents:
                inside = "is" if out == where else "is inside"
                raise InputError(
                    f"--out {out_dir} {inside} the {kind} folder {folder} (of run {run.source}); "
                    "choose another --out"
                )


def check_distinct(found: Sequence[tuple[str, Sequence[Run]]]) -> None:
    """Raise InputError when one run folder is read twice: the same input given twice, or a
    run reached from two inputs (``(input, its runs)`` in order)."""
    first: dict[Path, str] = {}
    for text, runs in found:
        for run in runs:
            if not (Path(run.source) / METRICS_FILE).is_file():
                continue  # a summary's record: no folder to tell apart
            key = Path(run.source).resolve()
            if key not in first:
                first[key] = text
                continue
            earlier = first[key]
            if earlier == text:
                raise InputError(f"input {text} is given twice; give each input once")
            raise InputError(
                f"the run {run.source} is read from two inputs, {earlier} and {text}; "
                "give each run once"
            )


def data_field(runs: Sequence[Run]) -> str:
    """The field that tells whether runs tested the same data: ``data_id`` when every run has
    one (no paths in it; the split settings and window rule are), else ``data``."""
    return "data_id" if all(run.data_id for run in runs) else "data"


def check_comparable(runs: Sequence[Run], *, allow_mixed_data: bool = False) -> list[str]:
    """Raise ValueError naming two runs that differ in data (:func:`data_field`), split,
    horizon or bucket edges; with ``allow_mixed_data`` a data or split difference is a note
    instead (the bucket edges and horizon are the tables' columns: always checked)."""
    notes, first = [], runs[0]
    compared = ((data_field(runs), True), *COMPARED)
    for run in runs:
        for name, may_differ in compared:
            a, b = getattr(first, name), getattr(run, name)
            if a == b:
                continue
            message = f"runs {first.source} and {run.source} differ in {name}: {a!r} vs {b!r}"
            if name == "data_id":
                message += f" (data {first.data!r} vs {run.data!r})"
            if not (may_differ and allow_mixed_data):
                hint = " (--allow_mixed_data true to go on)" if may_differ else ""
                raise ValueError(message + hint)
            notes.append(message + " (mixed data allowed: no bootstrap across it)")
    return notes


def load_runs(
    inputs: Iterable[str | Path], *, allow_mixed_data: bool = False
) -> tuple[list[Run], list[str]]:
    """The runs of ``inputs`` (paths or ``LABEL=PATH``, in order) checked comparable, and the
    notes to print (unfinished sweep runs, mixed data)."""
    runs, notes, per_input = [], [], []
    for text in inputs:
        found, found_notes = read_input(str(text))
        per_input.append((str(text), found))
        runs += found
        notes += found_notes
    check_distinct(per_input)
    if not runs:
        raise ValueError("no inputs")
    return runs, notes + check_comparable(runs, allow_mixed_data=allow_mixed_data)


def read_errors(run: Run) -> dict[tuple[str, int], float]:
    """|predicted − true| TTC per (recording, end frame) of the run's test_predictions.csv."""
    if run.predictions is None:
        raise ValueError(f"{run.source}: no predictions")
    try:
        with open(run.predictions, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        raise ValueError(f"{run.predictions}: {e.strerror}") from None
    if not rows and int(run.model["count"]) > 0:
        raise ValueError(
            f"{run.predictions}: no predictions in it, its {METRICS_FILE} counts "
            f"{int(run.model['count'])} windows"
        )
    errors = {}
    try:
        for row in rows:
            if row["ttc_s"] not in ("", None):
                key = (row["recording"], int(row["end_frame"]))
                errors[key] = abs(float(row["ttc_s_pred"]) - float(row["ttc_s"]))
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(
            f"{run.predictions}: expected columns recording,end_frame,ttc_s_pred,ttc_s ({e})"
        ) from None
    if len(errors) != int(run.model["count"]):
        raise ValueError(
            f"{run.predictions}: {len(errors)} windows with a target, its {METRICS_FILE} "
            f"counts {int(run.model['count'])}"
        )
    return errors
