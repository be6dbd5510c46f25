"""``python -m ttczoo baseline``: the paper's baselines on a config's data, scored like a model.

    python -m ttczoo baseline --config configs/quickstart.yaml [--methods constant,cv-box]
    python -m ttczoo baseline --data.source Benchmark          # ttc-synth's test split

The data comes as for ``fit`` and ``data`` (configs, ``--data.*`` overrides, ``--model.num_frames``
and ``--model.horizon_s``); each method forecasts every window with a target of the split and is
scored by MAE and MAE per horizon bucket. Methods: ``constant`` (the training mean),
``cv-oracle`` (the synthetic world's exact distances, people known), ``cv-lidar`` (boxes tracked
by overlap, each box's LIDAR distance), ``cv-box`` (boxes tracked, distance from box height).
"""

from __future__ import annotations

import argparse

from ttczoo.metrics import bucket_label, whole_second_edges

__all__ = ["format_methods_table", "main"]

DEFAULT_METHODS = "constant,cv-box,cv-lidar,cv-oracle"


def format_methods_table(results: dict[str, dict[str, float]], edges, constant: str = "constant"):
    """Methods as rows: MAE ± std, the ratio to the constant baseline, MAE per bucket."""
    labels = [bucket_label(lo, hi) for lo, hi in zip(edges[:-1], edges[1:])]
    head = f"{'method':<12} {'windows':>7} {'MAE ± std (s)':>15} {'/ const':>7} " + " ".join(
        f"{label:>6}" for label in labels
    )
    lines = [head, "-" * len(head)]
    base = results.get(constant, {}).get("mae")
    for name, r in results.items():
        ratio = f"{r['mae'] / base:.2f}" if base else "-"
        buckets = " ".join(f"{r['mae_' + label]:>6.3f}" for label in labels)
        lines.append(
            f"{name:<12} {int(r['count']):>7} {r['mae']:>7.3f} ± {r['std']:<5.3f} {ratio:>7} "
            + buckets
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    from ttczoo.baselines import METHODS, BaselineOptions, evaluate
    from ttczoo.cli.data import datamodule_from_args

    own = argparse.ArgumentParser(prog="python -m ttczoo baseline", add_help=False)
    own.add_argument("--methods", default=DEFAULT_METHODS, help="comma-separated")
    own.add_argument("--split", default="test", choices=("train", "val", "test"))
    own.add_argument("--person_height_m", type=float, default=BaselineOptions.person_height_m)
    own.add_argument("--distance_noise_m", type=float, default=BaselineOptions.distance_noise_m)
    own.add_argument("--min_iou", type=float, default=BaselineOptions.min_iou)
    args, rest = own.parse_known_args(list(argv or []))
    if any(a in ("-h", "--help") for a in rest):
        print(__doc__)
        own.print_help()
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m != "constant" and m not in METHODS]
    if unknown:
        raise SystemExit(
            f"error: unknown method(s) {', '.join(unknown)}; choose from constant, "
            f"{', '.join(METHODS)}"
        )
    data = datamodule_from_args(rest, prog="python -m ttczoo baseline")
    if data is None:
        return
    options = BaselineOptions(
        person_height_m=args.person_height_m,
        distance_noise_m=args.distance_noise_m,
        min_iou=args.min_iou,
    )
    edges = whole_second_edges(data.horizon_s)
    try:
        results = evaluate(data, methods, args.split, options, edges)
    except ValueError as e:  # a source without boxes, a method that needs the world
        raise SystemExit(f"error: {e}") from None
    print(
        f"baselines, {args.split} split of {data.source.describe()} "
        f"({data.num_frames} frames a window, MAE by horizon bucket of the true TTC, s)"
    )
    print(format_methods_table(results, edges))
