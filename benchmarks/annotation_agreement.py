"""Annotation agreement on known ground truth: the synthetic world through the LIDAR pipeline.

    python benchmarks/annotation_agreement.py [--recordings 24] [--duration 30] [--size 112]
        [--rigs rig1 rig2] [--hog-upscale 2] [--no-hog] [--bound-recordings 400] [--work DIR]

Writes the world as raw ``.mat`` recordings (simulated 16-beam LIDAR, exact person boxes,
calibration), annotates them with ``ttczoo.annotate`` (exact boxes for each rig with both box
distance rules, the paper's median and the nearest layer, then the HOG detector on rig 1's
data) and prints, per run, the share of frames whose near-collision label matches the world's,
the share of windows (6 frames, 6 s horizon) with the same TTC target, the TTC error where both
have one, and why the wrong frames are wrong.

Then, from the world's truth alone (no rendering, more recordings), what a labeller whose
distance reads a constant ``b`` too long would reach: how exact a distance must be for the
windows' TTC targets to be identical rather than within a frame.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from ttczoo.annotate.annotate import annotate_folder
from ttczoo.data.calibration import load_calibration
from ttczoo.data.recordings import Recording
from ttczoo.world.raw import (
    BOXES,
    CALIBRATION,
    DISAGREEMENT_CAUSES,
    compare_annotation,
    explain_disagreement,
    load_truth,
    sensor_truth,
    world_calibration,
    write_world_raw,
)
from ttczoo.world.synthetic import SyntheticWorld


def _labels(out: Path) -> tuple[list[np.ndarray], list[np.ndarray]]:
    recs = [Recording(p) for p in sorted(out.iterdir()) if p.is_dir()]
    return [r.labels for r in recs], [r.min_distance_m for r in recs]


def _causes(rows: list[tuple], sims, truths) -> str:
    """Counts of mislabelled frames by cause, in ``DISAGREEMENT_CAUSES`` order."""
    found = [explain_disagreement(sims[r], k, ann, truths[r]) for r, k, _, ann in rows]
    return "/".join(str(found.count(n)) for n in DISAGREEMENT_CAUSES)


def _near_bias(raw: Path, dists: list[np.ndarray]) -> float:
    """Median of annotated minus true distance where the truth is within 0.3 m of 1 m."""
    true_d = np.concatenate([t["min_distance_m"] for t in load_truth(raw)])
    ann_d = np.concatenate(dists)
    near = np.isfinite(ann_d) & (np.abs(true_d - 1.0) < 0.3)
    # Too few frames (a detector that finds nobody near) would make a meaningless figure.
    return float(np.median(ann_d[near] - true_d[near])) if near.sum() >= 20 else float("nan")


def _bound(world: SyntheticWorld, rig: str, biases_mm: tuple[float, ...]) -> None:
    """Agreement a labeller reading every distance ``b`` too long reaches, from the truth."""
    extrinsic = world_calibration(world.image_size, rig).extrinsic
    truths, steps = [], []
    for i in range(world.num_recordings):
        sim = world.simulate(i)
        t = sensor_truth(sim, extrinsic)
        t["in_view"] = sim.in_view
        truths.append(t)
        d = np.nan_to_num(t["min_distance_m"], nan=np.inf)
        onsets = np.flatnonzero(np.diff(t["near_collision"].astype(int)) == 1) + 1
        steps += [d[k - 1] - d[k] for k in onsets]  # distance covered in the onset frame
    labels = [t["near_collision"] for t in truths]
    steps = np.asarray(steps)
    print(
        f"\nbound ({rig}, truth of {world.num_recordings} recordings, {len(steps)} near "
        f"collisions; at the onset the distance drops {100 * np.median(steps):.1f} cm in a "
        f"frame (median), under 5 cm in {100 * np.mean(steps < 0.05):.1f}% of them):"
    )
    print(f"{'reads long by':>14} {'label agr':>9} {'TTC =':>7} {'<=0.1s':>7} {'<=0.2s':>7}")
    for b in biases_mm:
        ann = []
        for t in truths:
            d = np.nan_to_num(t["distances"], nan=np.inf) + b / 1000
            closest = np.where(t["in_view"], d, np.inf).min(axis=1, initial=np.inf)
            ann.append((closest < 1.0).astype(np.uint8))
        r = compare_annotation(labels, ann)
        within = r["ttc_within"]
        print(
            f"{b:>11g} mm {100 * r['frame_agreement']:>8.2f}% {100 * r['ttc_agreement']:>6.2f}% "
            f"{100 * within[0.1]:>6.2f}% {100 * within[0.2]:>6.2f}%"
        )


def _run(name: str, raw: Path, out: Path, sims, *, bias: bool = True, **kwargs) -> dict:
    start = time.perf_counter()
    annotate_folder(raw, out, calib=load_calibration(raw / CALIBRATION), progress=False, **kwargs)
    seconds = time.perf_counter() - start
    labels, dists = _labels(out)
    truths = load_truth(raw)
    res = compare_annotation(
        [t["near_collision"] for t in truths],
        labels,
        truth_distance=[t["min_distance_m"] for t in truths],
        annotated_distance=dists,
    )
    res.update(name=name, seconds=seconds, causes=_causes(res["disagreements"], sims, truths))
    # A detector's minimum distance is some other person's when it misses the near one.
    res["bias"] = _near_bias(raw, dists) if bias else float("nan")
    # Against the labels the world trains on (distances from the camera, not the LIDAR).
    res["camera"] = compare_annotation([t["camera_near_collision"] for t in truths], labels)
    return res


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recordings", type=int, default=24)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--size", type=int, default=112)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--version", default="7.3", choices=["5", "7.3"])
    parser.add_argument("--rigs", nargs="+", default=["rig1", "rig2"])
    parser.add_argument("--hog-upscale", type=float, default=2.0)
    parser.add_argument("--no-hog", action="store_true")
    parser.add_argument(
        "--bound-recordings", type=int, default=400, help="recordings for the bound (0: none)"
    )
    parser.add_argument("--work", type=Path, default=None, help="keep the files here")
    args = parser.parse_args()

    world = SyntheticWorld(
        seed=args.seed,
        num_recordings=args.recordings,
        duration_s=args.duration,
        image_size=args.size,
    )
    sims = [world.simulate(i) for i in range(world.num_recordings)]
    truth = [s.near_collision for s in sims]
    work = args.work or Path(tempfile.mkdtemp(prefix="ttczoo_agreement_"))
    print(
        f"world: seed {args.seed}, {args.recordings} recordings x {args.duration:g} s at "
        f"{args.size} px ({sum(len(t) for t in truth)} frames, {sum(int(t.sum()) for t in truth)} "
        f"positive), .mat v{args.version}, work dir {work}  [{os.cpu_count()} CPUs]"
    )
    results = []
    for rig in args.rigs:
        raw = work / f"raw_{rig}"
        start = time.perf_counter()
        write_world_raw(world, raw, version=args.version, rig=rig, progress=False)
        print(f"{rig}: wrote raw recordings in {time.perf_counter() - start:.1f} s")
        for rule in ("median", "nearest"):
            results.append(
                _run(
                    f"exact boxes, {rule}, {rig}",
                    raw,
                    work / f"ann_{rig}_{rule}",
                    sims,
                    boxes_dir=raw / BOXES,
                    nms_iou=None,
                    box_distance=rule,
                )
            )
    if not args.no_hog:
        from ttczoo.annotate.detectors import make_detector

        raw = work / f"raw_{args.rigs[0]}"
        runs = [("HOG as is", make_detector("hog"))]
        if args.hog_upscale > 1:
            runs.append(
                (
                    f"HOG, frames x{args.hog_upscale:g}",
                    make_detector("hog", upscale=args.hog_upscale),
                )
            )
        for label, detector in runs:
            results.append(
                _run(
                    f"{label}, {args.rigs[0]}",
                    raw,
                    work / f"ann_{len(results)}",
                    sims,
                    bias=False,
                    detector=detector,
                )
            )

    print()
    head = (
        f"{'run':<28} {'label agr':>9} {'FP':>4} {'FN':>4} {'windows':>7} {'target':>7} "
        f"{'TTC =':>7} {'<=0.1s':>7} {'<=0.5s':>7} {'MAE s':>6} {'bias cm':>7} "
        f"{'causes thr/hid/unb/mis/fill/oth':>31} {'time s':>6}"
    )
    print(head)
    print("-" * len(head))
    for r in results:
        within = r["ttc_within"]
        bias = "-" if np.isnan(r["bias"]) else f"{100 * r['bias']:.2f}"
        print(
            f"{r['name']:<28} {100 * r['frame_agreement']:>8.2f}% {r['false_pos']:>4} "
            f"{r['false_neg']:>4} {r['windows']:>7} {100 * r['target_agreement']:>6.2f}% "
            f"{100 * r['ttc_agreement']:>6.2f}% {100 * within[0.1]:>6.2f}% "
            f"{100 * within[0.5]:>6.2f}% {r['ttc_mae_s']:>6.3f} {bias:>7} "
            f"{r['causes']:>31} {r['seconds']:>6.0f}"
        )
    for r in results:
        cam = r["camera"]
        print(
            f"  {r['name']} vs the camera-referenced labels: frames "
            f"{100 * cam['frame_agreement']:.2f}%, TTC = {100 * cam['ttc_agreement']:.2f}%, "
            f"<=0.1s {100 * cam['ttc_within'][0.1]:.2f}%"
        )
    print(
        "\nlabel agr: frames labelled as the truth labels them (the world's rule with distances "
        "from the LIDAR);\nFP/FN: wrong frames; windows: windows (6 frames) with a TTC target in "
        "either labelling;\ntarget: share with one in both; TTC =, <=0.1s, <=0.5s: share with the "
        "same target, within 0.1 s, 0.5 s;\nMAE over windows with both; bias: median annotated "
        "minus true distance within 0.3 m of 1 m;\ncauses of wrong frames (explain_disagreement): "
        "thr = true and LIDAR distance within 15 cm of 1 m,\nhid = person in view under 1 m with "
        "no visible pixels (no box), unb = the LIDAR hits a person\nunder 1 m without a box "
        "through another box, fill = a person under 0.5 m fills their box, oth = other."
    )
    if args.bound_recordings > 0:
        bound_world = SyntheticWorld(
            seed=args.seed,
            num_recordings=args.bound_recordings,
            duration_s=args.duration,
            image_size=args.size,
        )
        _bound(bound_world, args.rigs[0], (0.0, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0))


if __name__ == "__main__":
    main()
