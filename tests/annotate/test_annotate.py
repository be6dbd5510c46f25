"""The annotation rule and raw .mat → ttczoo recordings, on scenes of known geometry."""

from __future__ import annotations

import numpy as np
import pytest

import ttczoo.annotate.annotate as annotate_module
from tests.annotate.helpers import CALIB, DIST, LABELS, H, W, raw_folder, scene
from ttczoo.annotate import (
    AnnotationError,
    Corrections,
    annotate_folder,
    annotate_recording,
    box_distances,
    frame_label,
    nearest_layer_median,
)
from ttczoo.data.mat import write_raw_mat
from ttczoo.data.recordings import Recording, is_complete_recording


def test_box_distances_median_and_nan():
    boxes = np.array([[40, 30, 60, 50, 1], [0, 0, 5, 5, 1]])
    # three points inside the first box at horizontal distances 0.8, 0.9 and 5.0
    cloud = np.array([[0.8, 0.0, 0.0], [0.9, 0.0, 0.0], [5.0, 0.0, 0.0], [-0.8, 0, 0]])
    d = box_distances(boxes, cloud, CALIB)
    assert d[0] == pytest.approx(0.9) and np.isnan(d[1])
    # sqrt(x² + y²): a point 0.6 ahead and 0.08 to the side is 0.6053 m away
    side = box_distances(np.array([[0, 0, 100, 80]]), np.array([[0.6, 0.08, 0.0]]), CALIB)
    assert side[0] == pytest.approx(np.hypot(0.6, 0.08))
    assert box_distances(np.zeros((0, 5)), cloud, CALIB).shape == (0,)
    assert np.isnan(box_distances(boxes, np.zeros((0, 3)), CALIB)).all()


def test_nearest_layer_median_leaves_out_the_background():
    rng = np.random.default_rng(0)
    person = rng.normal(0.95, 0.015, 600)  # a person's surface near 1 m
    hallway = rng.uniform(1.4, 6.0, 400)  # background beside and behind them in the box
    mixed = np.r_[person, hallway]
    assert np.median(mixed) > np.median(person) + 0.01  # the paper's median reads long
    assert nearest_layer_median(mixed) == pytest.approx(np.median(person), abs=0.005)
    # A person at arm's length filling the box: a quarter of the points, the rest the hallway.
    close = np.r_[rng.normal(0.3, 0.01, 250), rng.uniform(2.0, 5.0, 750)]
    assert np.median(close) > 2.0 and nearest_layer_median(close) == pytest.approx(0.3, abs=0.01)
    # A few stray near returns do not become the layer (the front is a quantile, not the minimum).
    strays = np.r_[[0.2, 0.25], person]
    assert nearest_layer_median(strays) == pytest.approx(np.median(person), abs=0.005)
    # One layer only: the median itself; a wall just behind (within the depth) stays in.
    assert nearest_layer_median(person) == pytest.approx(np.median(person))
    assert nearest_layer_median(np.r_[person, np.full(50, 1.1)], depth_m=0.3) > np.median(person)
    assert np.isnan(nearest_layer_median(np.zeros(0)))


def test_box_distances_rules():
    boxes = np.array([[0, 0, 100, 80, 1]])
    cloud = np.array([[0.9, 0, 0], [0.92, 0, 0], [0.94, 0, 0], [3.0, 0, 0], [4.0, 0, 0]] * 5)
    assert box_distances(boxes, cloud, CALIB)[0] == pytest.approx(0.94)
    assert box_distances(boxes, cloud, CALIB, rule="nearest")[0] == pytest.approx(0.92)
    with pytest.raises(ValueError, match="'mean'.*median.*nearest"):
        box_distances(boxes, cloud, CALIB, rule="mean")


def test_frame_label():
    assert frame_label(np.array([2.0, 0.99])) == 1
    assert frame_label(np.array([1.0, np.nan])) == 0
    assert frame_label(np.array([])) == 0
    assert frame_label(np.array([1.4]), threshold_m=1.5) == 1


@pytest.mark.parametrize("version", ["5", "7.3"])
def test_annotate_recording_known_geometry(tmp_path, version):
    boxes = scene(tmp_path / "r.mat", version)
    out = annotate_recording(
        tmp_path / "r.mat",
        tmp_path / "out" / "r",
        calib=CALIB,
        boxes=boxes,
        image_size=32,
        progress=False,
    )
    rec = Recording(out)
    assert rec.cameras == ("left", "right") and (rec.height, rec.width) == (32, 32)
    assert rec.labels.tolist() == LABELS
    expected = [DIST[0], DIST[1], np.nan, DIST[3], DIST[4], np.nan]
    np.testing.assert_allclose(rec.min_distance_m, expected, atol=0.01)
    assert rec.frames("left", [3])[0, 0, 0, 0] == 30 and rec.frames("right", [3])[0, 0, 0, 0] == 225
    gt = rec.ground_truth()
    assert gt["boxes"].shape == (6, 1, 4) and gt["num_boxes"].tolist() == [1, 1, 1, 1, 1, 0]
    np.testing.assert_allclose(gt["boxes"][3], boxes[3][:, :4], rtol=1e-6)  # original pixels
    assert np.isnan(gt["boxes"][5]).all() and np.isnan(gt["box_distance_m"][2, 0])
    assert rec.meta["extra"]["annotation"]["original_size"] == [W, H]


def test_native_size_no_right_and_detector(tmp_path):
    scene(tmp_path / "r.mat", right=False)
    seen = []

    def detector(image):
        seen.append(image.shape)
        return np.array([[30, 10, 70, 70, 0.95], [31, 10, 71, 70, 0.9], [0, 0, 5, 5, 0.1]])

    out = annotate_recording(
        tmp_path / "r.mat", tmp_path / "r", calib=CALIB, detector=detector, progress=False
    )
    rec = Recording(out)
    assert rec.cameras == ("left",) and (rec.height, rec.width) == (H, W)
    assert seen == [(H, W, 3)] * 6
    assert rec.ground_truth()["num_boxes"].tolist() == [1] * 6  # threshold + NMS
    assert rec.labels.tolist() == [0, 0, 0, 1, 1, 1]  # frame 5's person is found now


def test_calibration_scaled_to_the_frames(tmp_path):
    boxes = scene(tmp_path / "r.mat", size=(W // 2, H // 2))
    half = [np.c_[(b[:, :4] + 0.5) * 0.5 - 0.5, b[:, 4:]] for b in boxes]
    with pytest.warns(UserWarning, match=r"frames are 50x40 .* for 100x80: scaling K by 0.5"):
        out = annotate_recording(
            tmp_path / "r.mat", tmp_path / "r", calib=CALIB, boxes=half, progress=False
        )
    rec = Recording(out)
    assert rec.labels.tolist() == LABELS
    assert rec.meta["extra"]["annotation"]["calibration"]["image_size"] == [50, 40]


def test_corrections_apply(tmp_path):
    boxes = scene(tmp_path / "r.mat")
    fix = Corrections.from_dict(
        {0: {"label": 1}, 5: {"add": [[30, 10, 70, 70]]}, 3: {"remove": "all"}}
    )
    rec = Recording(_annotate(tmp_path, "r", boxes=boxes, corrections=fix))
    assert rec.labels.tolist() == [1, 0, 0, 0, 1, 1]
    assert rec.ground_truth()["label_overridden"].tolist() == [1, 0, 0, 0, 0, 0]


def _annotate(tmp_path, out: str = "out", **kwargs):
    """Annotate ``tmp_path/r.mat`` (made by ``scene``) into ``tmp_path/out``."""
    return annotate_recording(
        tmp_path / "r.mat", tmp_path / out, calib=CALIB, progress=False, **kwargs
    )


@pytest.mark.parametrize(
    ("found", "expected"),
    [
        ([], 0),
        ([10, 10, 20, 20, 0.9], 1),  # one box as 5 values
        (np.array([[10, 10, 20, 20, 0.9]], np.float32), 1),
    ],
)
def test_detector_rows(tmp_path, found, expected):
    scene(tmp_path / "r.mat")
    out = _annotate(tmp_path, detector=lambda img: found, score_threshold=None)
    assert (Recording(out).ground_truth()["num_boxes"] == expected).all()


@pytest.mark.parametrize("shape", [(5, 6), (5, 4)])
def test_detector_rows_are_never_regrouped(tmp_path, shape):
    scene(tmp_path / "r.mat")
    rows = np.arange(np.prod(shape), dtype=np.float64).reshape(shape)
    message = rf"frame 0: boxes of shape \({shape[0]}, {shape[1]}\)"
    with pytest.raises(AnnotationError, match=message):
        _annotate(tmp_path, detector=lambda img: rows)


def test_annotate_recording_picks_its_section_of_a_per_recording_file(tmp_path):
    boxes = scene(tmp_path / "r.mat")
    fix = Corrections(recordings={"r": Corrections.from_dict({0: {"label": 1}})}, source="fix")
    assert Recording(_annotate(tmp_path, boxes=boxes, corrections=fix)).labels[0] == 1
    other = Corrections(recordings={"q": Corrections()}, source="fix")
    with pytest.raises(ValueError, match=r"fix: no section for recording 'r' \(sections: q\)"):
        _annotate(tmp_path, "o2", boxes=boxes, corrections=other)


def test_bad_inputs_leave_finished_output(tmp_path):
    boxes = scene(tmp_path / "r.mat")
    out = annotate_recording(
        tmp_path / "r.mat", tmp_path / "r", calib=CALIB, boxes=boxes, progress=False
    )
    meta = (out / "meta.json").read_text()
    with pytest.raises(AnnotationError, match="5 box lists for 6 frames"):
        annotate_recording(tmp_path / "r.mat", out, calib=CALIB, boxes=boxes[:5])
    with pytest.raises(ValueError, match="exactly one of"):
        annotate_recording(tmp_path / "r.mat", out, calib=CALIB)
    with pytest.raises(AnnotationError, match=r"frame 1: boxes of shape \(3,\)"):
        annotate_recording(
            tmp_path / "r.mat",
            out,
            calib=CALIB,
            progress=False,
            boxes=[boxes[0], np.ones(3)] + boxes[2:],
        )
    clouds = [np.zeros((4, 3))] * 5 + [np.zeros((4, 2))]
    left = [np.zeros((H, W, 3), np.uint8)] * 6
    write_raw_mat(tmp_path / "bad.mat", left, None, clouds)
    with pytest.raises(ValueError, match="clouds frame 5 has shape"):
        annotate_recording(tmp_path / "bad.mat", out, calib=CALIB, boxes=boxes, progress=False)
    write_raw_mat(
        tmp_path / "bad.mat", left[:5] + [np.zeros((H, W - 1, 3), np.uint8)], None, clouds
    )
    with pytest.raises(AnnotationError, match="left_imgs frame 5 is 99x80"):
        annotate_recording(tmp_path / "bad.mat", out, calib=CALIB, boxes=boxes, progress=False)
    assert (out / "meta.json").read_text() == meta and is_complete_recording(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.mat", "r", "r.mat"]


def test_annotate_folder_resumes(tmp_path, monkeypatch):
    src, box_root = raw_folder(tmp_path)
    out = tmp_path / "out"
    done = annotate_folder(src, out, calib=CALIB, boxes_dir=box_root, image_size=16, progress=False)
    assert [p.name for p in done] == ["a", "b"]
    assert Recording(out / "b").labels.tolist() == LABELS
    b_meta = (out / "b" / "meta.json").read_text()

    calls = []
    real = annotate_module.annotate_recording
    monkeypatch.setattr(
        annotate_module,
        "annotate_recording",
        lambda src, *a, **k: calls.append(src.name) or real(src, *a, **k),
    )
    annotate_folder(src, out, calib=CALIB, boxes_dir=box_root, image_size=16, progress=False)
    assert calls == []  # both finished: skipped

    (out / "a" / "meta.json").unlink()  # a half-written recording, and a stale temp folder
    (out / "b.partial-0badf00d").mkdir()
    annotate_folder(src, out, calib=CALIB, boxes_dir=box_root, image_size=16, progress=False)
    assert calls == ["a.mat"] and is_complete_recording(out / "a")
    assert (out / "b" / "meta.json").read_text() == b_meta
    (out / "a.partial-0badf00d").mkdir()
    (out / "a" / "meta.json").unlink()
    annotate_folder(src, out, calib=CALIB, boxes_dir=box_root, image_size=16, progress=False)
    assert sorted(p.name for p in out.iterdir()) == ["a", "b"]


def test_annotate_folder_failure_names_recording(tmp_path):
    src, box_root = raw_folder(tmp_path, ("a", "b", "c"))
    (box_root / "c" / "frame_0003.txt").write_text("1 2 3\n")
    out = tmp_path / "out"
    message = r"annotating c\.mat failed: .*frame_0003\.txt line 1"
    with pytest.raises(AnnotationError, match=message):
        annotate_folder(src, out, calib=CALIB, boxes_dir=box_root, progress=False)
    assert is_complete_recording(out / "a") and is_complete_recording(out / "b")
    assert sorted(p.name for p in out.iterdir()) == ["a", "b"]
    with pytest.raises(FileNotFoundError, match="no .mat recordings"):
        annotate_folder(tmp_path / "boxes", out, calib=CALIB, boxes_dir=box_root)
    fix = Corrections.from_dict({0: {"label": 1}})
    with pytest.raises(ValueError, match="need a 'recordings"):
        annotate_folder(src, out, calib=CALIB, boxes_dir=box_root, corrections=fix)


def test_ctrl_c_mid_annotation_leaves_nothing_half_made_and_the_rerun_finishes(
    tmp_path, monkeypatch
):
    src, box_root = raw_folder(tmp_path)
    out = tmp_path / "out"
    real, resized = annotate_module._resize, []

    def interrupted(img, size):
        resized.append(size)
        if len(resized) == 21:  # a: 6 frames x 2 cameras; b: its left camera and 2 right frames
            raise KeyboardInterrupt
        return real(img, size)

    monkeypatch.setattr(annotate_module, "_resize", interrupted)
    with pytest.raises(KeyboardInterrupt):
        annotate_folder(src, out, calib=CALIB, boxes_dir=box_root, image_size=16, progress=False)
    assert sorted(p.name for p in out.iterdir()) == ["a"] and is_complete_recording(out / "a")
    monkeypatch.setattr(annotate_module, "_resize", real)
    done = annotate_folder(src, out, calib=CALIB, boxes_dir=box_root, image_size=16, progress=False)
    assert [p.name for p in done] == ["a", "b"] and Recording(out / "b").labels.tolist() == LABELS
