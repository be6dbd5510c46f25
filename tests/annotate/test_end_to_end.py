"""End to end on known ground truth: synthetic world -> raw .mat + LIDAR -> annotate -> labels.

The world writes its recordings as the released data would be (MATLAB v5 and v7.3, simulated
16-beam LIDAR mounted with rig 1's extrinsic, exact person boxes, a calibration file); the
annotation pipeline must give back the world's near-collision labels and TTC targets.

The released labels are measured from the LIDAR, so the truth here is the world's rule with its
exact surface distances taken from the LIDAR's origin (``sensor_truth``). The paper's median over
a box also holds the background in the box (it reads about 3 cm long near 1 m), so a near
collision can start a frame later: every mislabelled frame must sit at the 1 m threshold. The
``nearest`` rule (median of the box's nearest layer of points) must remove most of that bias.

The default run checks the world's first recording (written in MATLAB v7.3); the whole world,
in both file versions, is marked slow. The command line is checked in tests/cli/test_annotate.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from ttczoo.annotate.annotate import annotate_folder
from ttczoo.data.calibration import load_calibration
from ttczoo.data.recordings import Recording
from ttczoo.world.raw import (
    BOXES,
    CALIBRATION,
    compare_annotation,
    explain_disagreement,
    load_truth,
    write_world_raw,
)
from ttczoo.world.synthetic import SyntheticWorld

#: Small, with near collisions in every recording (asserted below); not picked for agreement.
#: World version 2: one pinhole camera and people apart, so exact boxes must reproduce the labels
#: (version 3's crowds overlap in their boxes and its lenses differ per recording: the rule's own
#: disagreement, which benchmarks/annotation_agreement.py measures).
WORLD = SyntheticWorld(seed=3, num_recordings=4, duration_s=15.0, image_size=48, version=2)

#: (MATLAB version, recordings written): the first recording by default, all of them when slow.
CASES = [
    pytest.param(("7.3", 1), id="7.3-first"),
    pytest.param(("7.3", 4), id="7.3-all", marks=pytest.mark.slow),
    pytest.param(("5", 4), id="5-all", marks=pytest.mark.slow),
]


@pytest.fixture(scope="module")
def sims():
    return [WORLD.simulate(i) for i in range(WORLD.num_recordings)]


@pytest.fixture(scope="module")
def raw_dirs(tmp_path_factory):
    """(version, count) -> the raw folder, written once per module."""
    cache = {}

    def get(version: str, count: int):
        if (version, count) not in cache:
            out = tmp_path_factory.mktemp(f"raw_v{version}_{count}")
            cache[version, count] = write_world_raw(
                WORLD, out, version=version, num_recordings=count, progress=False
            )
        return cache[version, count]

    return get


@pytest.fixture(scope="module")
def annotated(tmp_path_factory, raw_dirs):
    """(version, count, rule) -> (raw folder, annotated folder), annotated once per module."""
    cache = {}

    def get(version: str, count: int, rule: str = "median"):
        if (version, count, rule) not in cache:
            raw = raw_dirs(version, count)
            out = tmp_path_factory.mktemp(f"annotated_v{version}_{count}_{rule}")
            # Exact boxes are not detections: no NMS (it would drop a person overlapping another).
            paths = annotate_folder(
                raw,
                out,
                calib=load_calibration(raw / CALIBRATION),
                boxes_dir=raw / BOXES,
                nms_iou=None,
                progress=False,
                box_distance=rule,
            )
            assert [p.name for p in paths] == [f"rec_{i:04d}" for i in range(count)]
            cache[version, count, rule] = raw, out
        return cache[version, count, rule]

    return get


def _annotated(out_dir) -> tuple[list[np.ndarray], list[np.ndarray]]:
    recs = [Recording(p) for p in sorted(out_dir.iterdir()) if p.is_dir()]
    return [r.labels for r in recs], [r.min_distance_m for r in recs]


def _check(labels, dists, sims, raw) -> dict:
    truths = load_truth(raw)
    true_labels = [t["near_collision"] for t in truths]
    # A test that cannot fail is worthless: the world must hold near collisions to find.
    assert all(t.sum() >= 3 for t in true_labels), [int(t.sum()) for t in true_labels]
    result = compare_annotation(
        true_labels,
        labels,
        truth_distance=[t["min_distance_m"] for t in truths],
        annotated_distance=dists,
    )
    assert result["true_windows"] >= 60 * len(true_labels), result
    assert result["frame_agreement"] >= 0.99, result
    assert result["target_agreement"] >= 0.99, result
    assert result["ttc_within"][0.5] >= 0.99, result
    assert result["ttc_mae_s"] <= 0.06, result
    causes = [
        explain_disagreement(sims[r], k, ann, truths[r]) for r, k, _, ann in result["disagreements"]
    ]
    assert set(causes) <= {"threshold"}, list(zip(result["disagreements"], causes))
    return result


@pytest.mark.parametrize("case", CASES)
def test_exact_boxes_reproduce_the_labels(sims, annotated, case):
    version, count = case
    raw, out = annotated(version, count)
    assert sorted(p.name for p in raw.glob("*.mat")) == [f"rec_{i:04d}.mat" for i in range(count)]
    labels, dists = _annotated(out)
    _check(labels, dists, sims, raw)
    rec = Recording(out / "rec_0000")
    assert rec.cameras == ("left", "right") and rec.num_frames == 150
    # The annotated distances are LIDAR medians: close to the exact ones where both see a person.
    true_d = np.concatenate([t["min_distance_m"] for t in load_truth(raw)])
    ann_d = np.concatenate(dists)
    both = np.isfinite(ann_d) & np.isfinite(true_d) & (true_d < 3.0)
    assert both.sum() >= 30
    assert np.median(np.abs(ann_d[both] - true_d[both])) < 0.1
    # Near 1 m, where the label is decided; boxes of a 48 px image hold some background.
    near = both & (np.abs(true_d - 1.0) < 0.5)
    assert near.sum() >= 10
    assert np.median(np.abs(ann_d[near] - true_d[near])) < 0.06, ann_d[near] - true_d[near]


def _near_error(raw, dists) -> np.ndarray:
    """Annotated minus true distance where the truth is within 0.3 m of 1 m."""
    true_d = np.concatenate([t["min_distance_m"] for t in load_truth(raw)])
    ann_d = np.concatenate(dists)
    near = np.isfinite(ann_d) & (np.abs(true_d - 1.0) < 0.3)
    assert near.sum() >= 10
    return ann_d[near] - true_d[near]


@pytest.mark.parametrize("case", CASES[:2])
def test_nearest_layer_rule_is_unbiased_and_onsets_agree(sims, annotated, case):
    errors, results = {}, {}
    for rule in ("median", "nearest"):
        raw, out = annotated(*case, rule)
        labels, dists = _annotated(out)
        results[rule] = _check(labels, dists, sims, raw)
        errors[rule] = _near_error(raw, dists)
    # The whole box's median reads long (background in the box); the nearest layer does not.
    assert np.median(errors["median"]) > 0.01, np.median(errors["median"])
    assert abs(np.median(errors["nearest"])) < 0.01, np.median(errors["nearest"])
    assert results["nearest"]["ttc_within"][0.1] >= 0.99, results["nearest"]
    assert results["nearest"]["ttc_mae_s"] <= results["median"]["ttc_mae_s"] + 1e-9
