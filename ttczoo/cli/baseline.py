"""``python -m ttczoo baseline``: the paper's baselines on a config's data, scored like a model.

    python -m ttczoo baseline --config configs/quickstart.yaml [--methods constant,cv-box]
    python -m ttczoo baseline --data.source Benchmark          # ttc-synth's test split
    python -m ttczoo baseline --data.source Benchmark --models benchmark   # + its zoo entries

The data comes as for ``fit`` and ``data`` (configs, ``--data.*`` overrides, ``--model.num_frames``
and ``--model.horizon_s``), and must be named: a ``--config`` or a ``--data.source`` (the default
world is ``--data.source SyntheticWorld``). Each method forecasts every window with a target of
the split and is scored by MAE and MAE per horizon bucket. Methods: ``constant`` (the training
mean), ``cv-oracle`` (the synthetic world's exact distances, people known), ``cv-lidar`` (boxes
tracked by overlap, each box's LIDAR distance), ``cv-box`` (boxes tracked, distance from box
height). Bad options, methods and zoo names, and an ``--out`` that cannot be written, are usage
errors (exit 2) before any data is read.
``--models`` adds zoo entries as rows, scored on the same windows (``benchmark``: every entry
whose manifest reports on the data's benchmark).

``--out DIR`` also writes each method's results as a run folder, ``DIR/<method>/``
(``test_metrics.json`` and ``test_predictions.csv``, as ``test`` writes them), for
``python -m ttczoo report``.

``--detection true`` adds a second table over *every* window of the split: each method as a
detector of "a near collision within the horizon" (AUROC and average precision over event vs
event-free windows, censored ones left out; recall and false alarms per minute of event-free
video at its alarm rule). A tracking method alarms when it forecasts a crossing within the
horizon and ranks windows by how soon; a zoo entry with an event output (the ``hazard`` head)
ranks by P(event) and alarms at its manifest's validation threshold.
"""

from __future__ import annotations

import argparse
import difflib
from pathlib import Path

from ttczoo.cli.arguments import (
    CommandParser,
    fraction,
    non_negative_float,
    output_folder,
    positive_float,
)
from ttczoo.cli.errors import DATA, USAGE, UserError
from ttczoo.metrics import bucket_label, whole_second_edges

__all__ = ["entry_event_probability", "format_detection_table", "format_methods_table", "main"]

PROG = "python -m ttczoo baseline"
DEFAULT_METHODS = "constant,cv-box,cv-lidar,cv-oracle"
_TRUE, _FALSE = ("true", "yes", "1"), ("false", "no", "0")


def format_methods_table(results: dict[str, dict[str, float]], edges, constant: str = "constant"):
    """Methods as rows: MAE ± std, the ratio to the constant baseline, MAE per bucket."""
    labels = [bucket_label(lo, hi) for lo, hi in zip(edges[:-1], edges[1:])]
    head = f"{'method':<12} {'windows':>7} {'MAE ± std (s)':>15} {'/ const':>7} " + " ".join(
        f"{label:>6}" for label in labels
    )
    width = max([12, *map(len, results)])
    head = f"{'method':<{width}}" + head[12:]
    lines = [head, "-" * len(head)]
    base = results.get(constant, {}).get("mae")
    for name, r in results.items():
        ratio = f"{r['mae'] / base:.2f}" if base else "-"
        buckets = " ".join(f"{r['mae_' + label]:>6.3f}" for label in labels)
        lines.append(
            f"{name:<{width}} {int(r['count']):>7} {r['mae']:>7.3f} ± {r['std']:<5.3f} "
            f"{ratio:>7} " + buckets
        )
    return "\n".join(lines)


def format_detection_table(results: dict[str, dict[str, float]]) -> str:
    """Detectors as rows: event / event-free windows, AUROC, AP, recall, false alarms/min."""
    width = max([12, *map(len, results)])
    head = (
        f"{'method':<{width}} {'events':>7} {'event-free':>10} {'AUROC':>6} {'AP':>6} "
        f"{'recall':>6} {'alarms/min':>10}"
    )
    lines = [head, "-" * len(head)]

    def f(x: float, spec: str) -> str:
        return "-" if x != x else format(x, spec)

    for name, r in results.items():
        lines.append(
            f"{name:<{width}} {int(r['positives']):>7} {int(r['negatives']):>10} "
            f"{f(r['auroc'], '.3f'):>6} {f(r['average_precision'], '.3f'):>6} "
            f"{f(r['recall'], '.3f'):>6} {f(r['false_alarms_per_min'], '.2f'):>10}"
        )
    return "\n".join(lines)


def entry_event_probability(name: str, data, split: str):
    """Zoo entry ``name``'s P(near collision within the horizon) for every window of ``split``,
    in the order of ``data.windows(split, with_targets_only=False)``; None for an entry whose
    head gives no event probability."""
    import torch
    from torch.utils.data import DataLoader

    import ttczoo.zoo
    from ttczoo.data.dataset import ClipDataset

    net = ttczoo.zoo.load(name, progress=False)
    if not net.head.has_event:
        return None
    windows = data.windows(split, with_targets_only=False)
    dataset = ClipDataset(entry_frames(net, data), windows, cameras=("left",))
    loader = DataLoader(dataset, batch_size=data.batch_size, num_workers=data.num_workers)
    with torch.inference_mode():
        out = [net.head.event_probability(net(b["clip"])) for b in loader]
    return torch.cat(out)


def score_entry_detection(name: str, data, split: str) -> dict[str, float] | None:
    """EventDetection of zoo entry ``name`` over every window of ``split`` at its manifest's
    threshold (None: the entry has no event output)."""
    import torch

    import ttczoo.zoo
    from ttczoo.event_metrics import EventDetection

    p_event = entry_event_probability(name, data, split)
    if p_event is None:
        return None
    windows = data.windows(split, with_targets_only=False)
    threshold = ttczoo.zoo.info(name).model.get("event_threshold")
    metric = EventDetection(horizon_s=data.horizon_s, fps=data.fps, threshold=threshold)
    metric.update(
        p_event,
        torch.from_numpy(windows.ttc_s),
        torch.from_numpy(windows.observed_s),
        torch.from_numpy(windows.recording),
        torch.from_numpy(windows.end_frame),
    )
    return metric.compute()


def entry_frames(net, data):
    """What reads the frames a zoo entry is scored on: on a benchmark, its rendering at the
    net's input size (the same windows; generated on first use), else the data's own."""
    at_size = getattr(data.source, "at_size", None)
    if at_size is None:
        return data.source.frames()
    source = at_size(net.input_spec.image_size[0])
    source.prepare()
    return source.frames()


def benchmark_entries(data) -> list[str]:
    """Zoo entries (TTCNets) whose manifests report on the benchmark ``data`` reads."""
    import ttczoo.zoo

    definition = getattr(data.source, "definition", None)
    if definition is None:
        raise SystemExit("error: --models benchmark needs --data.source Benchmark")
    names = []
    for name in ttczoo.zoo.list():
        m = ttczoo.zoo.info(name)
        if m.kind == "ttcnet" and (m.metrics or {}).get("benchmark") == definition.label:
            names.append(name)
    return names


def entry_forecasts(name: str, data, split: str):
    """Zoo entry ``name``'s TTC (s) for each window with a target of ``split``, in the order of
    ``data.windows(split)`` (left camera, no augmentation)."""
    import torch
    from torch.utils.data import DataLoader

    import ttczoo.zoo
    from ttczoo.data.dataset import ClipDataset

    net = ttczoo.zoo.load(name, progress=False)
    if net.num_frames != data.num_frames:
        raise SystemExit(
            f"error: zoo entry {name} reads {net.num_frames} frames, the table's windows have "
            f"{data.num_frames} (--model.num_frames)"
        )
    dataset = ClipDataset(entry_frames(net, data), data.windows(split), cameras=("left",))
    loader = DataLoader(dataset, batch_size=data.batch_size, num_workers=data.num_workers)
    with torch.inference_mode():
        out = [net.predict_seconds(b["clip"]) for b in loader]  # in [0, horizon_s]
    return torch.cat(out)


def write_method_runs(out, data, forecasts: dict, results: dict, split: str, edges) -> list:
    """Each scored method (a baseline or a zoo entry) as a run folder ``out/<method>/`` holding
    ``test_metrics.json`` and ``test_predictions.csv`` (``forecasts``: method -> its seconds on
    ``data.windows(split)``); returns the JSON paths."""
    from pathlib import Path

    from ttczoo.baselines import forecasts as baseline_forecasts
    from ttczoo.baselines import score
    from ttczoo.results import test_record, write_run_results

    windows = data.windows(split)
    names = data.recording_names()
    constant = results.get("constant") or score(
        baseline_forecasts(data, "constant", split)[0], windows.ttc_s, edges
    )
    paths = []
    for method, predicted in forecasts.items():
        record = test_record(
            data,
            method=method,
            architecture=None,
            seed=None,
            bucket_edges=edges,
            model=results[method],
            constant=constant,
            checkpoint=None,
            split=split,
        )
        rows = zip(
            (names[r] for r in windows.recording.tolist()),
            windows.end_frame.tolist(),
            predicted.tolist(),
            windows.ttc_s.tolist(),
        )
        paths.append(write_run_results(Path(out) / method, record, rows))
    return paths


def _boolean(text: str) -> bool:
    """argparse type: true/false, yes/no or 1/0 (any case)."""
    value = text.strip().lower()
    if value not in _TRUE + _FALSE:
        raise argparse.ArgumentTypeError(f"expected true or false (yes/no, 1/0), got {text!r}")
    return value in _TRUE


def _parser() -> CommandParser:
    """The options of ``baseline`` itself; the data's options go on to jsonargparse."""
    from ttczoo.baselines import BaselineOptions

    own = CommandParser(prog=PROG, add_help=False)
    own.add_argument("--methods", default=DEFAULT_METHODS, help="comma-separated")
    own.add_argument("--split", default="test", choices=("train", "val", "test"))
    own.add_argument(
        "--models",
        default="",
        help="zoo entries scored as rows too (comma-separated; benchmark: the benchmark's own)",
    )
    own.add_argument(
        "--detection",
        type=_boolean,
        default=False,
        help="true: also score detection of a near collision within the horizon, every window",
    )
    own.add_argument(
        "--out", default=None, help="write DIR/<method>/test_metrics.json (+ predictions) per row"
    )
    own.add_argument(
        "--person_height_m", type=positive_float, default=BaselineOptions.person_height_m
    )
    own.add_argument(
        "--distance_noise_m", type=non_negative_float, default=BaselineOptions.distance_noise_m
    )
    own.add_argument("--min_iou", type=fraction, default=BaselineOptions.min_iou)
    return own


def _names(text: str) -> list[str]:
    return [name.strip() for name in text.split(",") if name.strip()]


def check_methods(methods: list[str]) -> None:
    """Raise a usage error naming a method that is not a baseline, with the closest ones."""
    from ttczoo.baselines import METHODS

    known = ["constant", *METHODS]
    for method in methods:
        if method not in known:
            close = difflib.get_close_matches(method, known, n=2, cutoff=0.6)
            raise UserError(
                f"--methods {method}: unknown method; choose from {', '.join(known)}",
                hint=f"did you mean {' or '.join(close)}?" if close else None,
                code=USAGE,
            )


def check_models(models: list[str]) -> None:
    """Raise a usage error for a name that is no zoo entry (the zoo's own message, with its
    close matches), before any data is read; ``benchmark`` is resolved with the data."""
    import ttczoo.zoo

    for name in models:
        if name == "benchmark":
            if len(models) > 1:
                raise UserError(
                    f"--models {','.join(models)}: benchmark stands for every benchmark entry; "
                    "give it alone",
                    code=USAGE,
                )
            continue
        try:
            ttczoo.zoo.info(name)
        except ttczoo.zoo.ZooError as e:
            unknown = str(e).startswith("unknown zoo entry")  # else: its manifest is broken
            raise UserError(f"--models {name}: {e}", code=USAGE if unknown else DATA) from None


def gives_data_source(args: list[str]) -> bool:
    """Whether the data options name a source: a ``--config`` (or ``-c``) or ``--data.source``
    (its class or any of its settings)."""
    return any(
        a in ("-c", "--config")
        or a.startswith(("--config=", "--data.source"))
        or (a.startswith("-c") and not a.startswith("--"))
        for a in args
    )


def check_out(out: str, names: list[str]) -> None:
    """Before any work: ``--out`` and each row's run folder ``out/<name>`` can be made and
    written, so that no row's folder is written when a later one cannot be."""
    output_folder("--out", out)
    for name in names:
        folder = Path(out) / name
        if folder.exists() and not folder.is_dir():
            raise UserError(
                f"--out {out}: {folder} ({name}'s run folder) is a file, not a folder",
                code=USAGE,
            )
        if folder.is_dir():
            output_folder("--out", folder)


def main(argv: list[str] | None = None) -> None:
    from ttczoo.cli.data import datamodule_from_args

    args, rest = _parser().parse_known_args(list(argv or []))
    if any(a in ("-h", "--help") for a in rest):
        print(__doc__)
        _parser().print_help()
        datamodule_from_args(rest, prog=PROG)  # and the data's options
        return
    methods, models = _names(args.methods), _names(args.models)
    if not methods and not models:
        raise UserError("--methods is empty and no --models: nothing to score", code=USAGE)
    check_methods(methods)
    check_models(models)
    if not gives_data_source(rest):
        raise UserError(
            "no data given: baseline scores the methods on a config's data",
            hint="give --config CONFIG.yaml (e.g. configs/quickstart.yaml) or --data.source "
            "SOURCE (e.g. Benchmark, or SyntheticWorld for the default world)",
            code=USAGE,
        )
    if args.out and "benchmark" not in models:  # benchmark's entries are known with the data
        check_out(args.out, [*methods, *models])
    data = datamodule_from_args(rest, prog=PROG)
    run(args, methods, models, data)


def run(args: argparse.Namespace, methods: list[str], models: list[str], data) -> None:
    """Score ``methods`` and zoo entries ``models`` on ``data`` as ``args`` say; print the
    tables and write the run folders."""
    from ttczoo.baselines import BaselineOptions, evaluate_detection, forecasts, score

    options = BaselineOptions(
        person_height_m=args.person_height_m,
        distance_noise_m=args.distance_noise_m,
        min_iou=args.min_iou,
    )
    edges = whole_second_edges(data.horizon_s)
    if models == ["benchmark"]:
        models = benchmark_entries(data)
        if args.out:
            check_out(args.out, [*methods, *models])
    try:
        predicted = {m: forecasts(data, m, args.split, options)[0] for m in methods}
    except ValueError as e:  # a source without boxes, a method that needs the world
        raise SystemExit(f"error: {e}") from None
    for name in models:
        predicted[name] = entry_forecasts(name, data, args.split).numpy()
    target = data.windows(args.split).ttc_s
    results = {name: score(p, target, edges) for name, p in predicted.items()}
    print(
        f"baselines, {args.split} split of {data.source.describe()} "
        f"({data.num_frames} frames a window, MAE by horizon bucket of the true TTC, s)"
    )
    print(format_methods_table(results, edges))
    if args.out:
        for path in write_method_runs(args.out, data, predicted, results, args.split, edges):
            print(f"written: {path}")
    if not args.detection:
        return
    trackers = [m for m in methods if m != "constant"]
    detection = evaluate_detection(data, trackers, args.split, options)
    for name in models:
        scored = score_entry_detection(name, data, args.split)
        if scored is not None:
            detection[name] = scored
    print(
        f"\nnear-collision detection within {data.horizon_s:g} s, every window of the "
        f"{args.split} split (censored windows left out)"
    )
    print(format_detection_table(detection))
