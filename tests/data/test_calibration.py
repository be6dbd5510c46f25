"""Calibration: hand-computed projections for both rigs, R|t inversion, files, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ttczoo.data.calibration import (
    PRESETS,
    Calibration,
    CalibrationError,
    invert_rt,
    load_calibration,
)

FX, FY = 657.17649994077067, 657.08440653270486
CX, CY = 672.83525424752838, 398.87849408959755
AHEAD = np.array([[2.0, 0.0, 0.0]])  # 2 m in front of the LIDAR


def test_rig2_direct_by_hand():
    # camera coordinates = E·[2 0 0 1]: twice E's first column plus its last
    xc = 2 * -0.0077295 + -0.075815  # -0.091274
    yc = 2 * -0.031705 + -0.11444  # -0.17785
    zc = 2 * 0.99947 + -0.0041746  # 1.9947654
    u, v = FX * xc / zc + CX, FY * yc / zc + CY
    assert u == pytest.approx(642.765, abs=1e-3) and v == pytest.approx(340.294, abs=1e-3)
    uv, visible = PRESETS["rig2"].project(AHEAD)
    np.testing.assert_allclose(uv[0], [u, v], atol=1e-9)
    assert visible[0]


def test_rig1_inverted_by_hand():
    # rig1 gives camera→LIDAR [R|t]; the camera point is Rᵀ·(p − t), Rᵀ's rows = R's columns
    d = (2 - 0.11726553446679751, 0.076538407521982627, 0.053472149952639637)
    xc = 0.014873383572288623 * d[0] - 0.99972245421128814 * d[1] + 0.018270112393487914 * d[2]
    yc = -0.075262107631216768 * d[0] - 0.019339637517893360 * d[1] - 0.99697622518071305 * d[2]
    zc = 0.99705285597906945 * d[0] + 0.013453362644172184 * d[1] - 0.075528864797147044 * d[2]
    assert (xc, yc, zc) == pytest.approx((-0.04754, -0.19649, 1.87418), abs=1e-4)
    u, v = FX * xc / zc + CX, FY * yc / zc + CY
    assert u == pytest.approx(656.166, abs=1e-3) and v == pytest.approx(329.990, abs=1e-3)
    uv, visible = PRESETS["rig1"].project(AHEAD)
    np.testing.assert_allclose(uv[0], [u, v], atol=1e-9)
    assert visible[0]


@pytest.mark.parametrize("rig", ["rig1", "rig2"])
def test_behind_and_outside_do_not_count(rig):
    calib = PRESETS[rig]
    points = np.array([[-2.0, 0, 0], [0.3, 5.0, 0.0], [2.0, 0.0, 0.0], [0, 0, 0]])
    uv, visible = calib.project(np.c_[points, np.ones(4)])  # a 4th column is ignored
    assert visible.tolist() == [False, False, True, False]
    assert np.isnan(uv[0]).all()
    assert calib.project(np.zeros((0, 3)))[0].shape == (0, 2)


def test_rt_inversion_round_trip():
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q * np.sign(np.linalg.det(q))
    t = rng.normal(size=3)
    calib = Calibration.from_extrinsic(np.eye(3), np.c_[R, t], (10, 10), "R|t-inverse")
    p_cam = rng.normal(size=(5, 3))
    p_lidar = p_cam @ R.T + t
    back = p_lidar @ calib.extrinsic[:, :3].T + calib.extrinsic[:, 3]
    np.testing.assert_allclose(back, p_cam, atol=1e-12)
    np.testing.assert_allclose(invert_rt(invert_rt(np.c_[R, t])), np.c_[R, t], atol=1e-12)


def test_scaled_matches_resizing():
    calib = PRESETS["rig2"]
    half = calib.scaled(672, 399)
    uv, _ = calib.project(AHEAD)
    uv_half, visible = half.project(AHEAD)
    np.testing.assert_allclose(uv_half[0], (uv[0] + 0.5) * [672 / 1344, 399 / 798] - 0.5)
    assert half.image_size == (672, 399) and visible[0]


@pytest.mark.parametrize("suffix", ["yaml", "json"])
def test_from_file(tmp_path, suffix):
    rig1 = PRESETS["rig1"]
    data = {"K": rig1.K.tolist(), "extrinsic": rig1.extrinsic.tolist(), "image_size": [100, 80]}
    path = tmp_path / f"calib.{suffix}"
    if suffix == "json":
        path.write_text(json.dumps({**data, "extrinsic_form": "direct"}))
    else:
        import yaml

        path.write_text(yaml.safe_dump(data))
    calib = load_calibration(str(path))
    np.testing.assert_allclose(calib.extrinsic, rig1.extrinsic)
    assert calib.image_size == (100, 80)
    rig1.save(tmp_path / "saved.json")
    np.testing.assert_allclose(Calibration.from_file(tmp_path / "saved.json").K, rig1.K)


def test_presets_and_names():
    assert load_calibration("rig1") is PRESETS["rig1"]
    assert Calibration.preset("rig2").image_size == (1344, 798)
    with pytest.raises(CalibrationError, match="unknown calibration preset 'rig3'.*rig1, rig2"):
        Calibration.preset("rig3")
    with pytest.raises(CalibrationError, match="neither a preset"):
        load_calibration("no_such_file.yaml")


def _write(tmp_path, **fields):
    base = {"K": np.eye(3).tolist(), "extrinsic": np.eye(3, 4).tolist(), "image_size": [4, 4]}
    path = tmp_path / "c.json"
    path.write_text(json.dumps({**base, **fields}))
    return path


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"K": [[1, 0, 0], [0, 1, 0]]}, r"K must be 3×3, got shape \(2, 3\)"),
        ({"K": [[1, 0, 0, 0]] * 3}, "K must be 3×3"),
        ({"extrinsic": [[1, 0, 0]] * 3}, "extrinsic must be 3×4"),
        ({"extrinsic": [[1, 0.2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]}, "not orthonormal"),
        ({"extrinsic": [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]}, "reflection"),
        ({"extrinsic_form": "inverse"}, "extrinsic_form must be one of direct, R|t-inverse"),
        ({"image_size": [4]}, "image_size must be"),
        ({"K": "eye"}, "K must be"),
    ],
)
def test_bad_calibration_files(tmp_path, fields, message):
    path = _write(tmp_path, **fields)
    with pytest.raises(CalibrationError, match=message) as info:
        Calibration.from_file(path)
    assert "c.json" in str(info.value)


def test_bad_file_structure(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("K: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n")
    with pytest.raises(CalibrationError, match="missing key.*extrinsic, image_size"):
        Calibration.from_file(path)
    path.write_text("K: [[1, 0\n")
    with pytest.raises(CalibrationError, match="not valid YAML"):
        Calibration.from_file(path)
    path.write_text("- 1\n- 2\n")
    with pytest.raises(CalibrationError, match="expected a mapping"):
        Calibration.from_file(path)


def test_json_calibration_indented_with_tabs(tmp_path):
    data = PRESETS["rig2"].to_dict()
    path = tmp_path / "calib.json"
    path.write_text(json.dumps(data, indent="\t"))
    calib = Calibration.from_file(path)
    np.testing.assert_allclose(calib.extrinsic, PRESETS["rig2"].extrinsic)


def test_a_misspelt_key_is_refused_not_defaulted(tmp_path):
    data = PRESETS["rig2"].to_dict()
    data["extrinsic_fom"] = data.pop("extrinsic_form")  # would silently mean "direct"
    path = tmp_path / "typo.yaml"
    path.write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match=r"'extrinsic_fom' \(did you mean 'extrinsic_form'"):
        Calibration.from_file(path)


def test_lens_distortion_projects_like_opencv_and_round_trips(tmp_path):
    import cv2

    pinhole = PRESETS["rig2"]
    lens = (-0.05, 0.01, 0.0, 0.0, 0.0)
    calib = Calibration(pinhole.K, pinhole.extrinsic, pinhole.image_size, "lens", lens)
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(2, 8, 50), rng.uniform(-2, 2, 50), rng.uniform(-0.5, 0.5, 50)]
    uv, _ = calib.project(pts)
    cam = pts @ pinhole.extrinsic[:, :3].T + pinhole.extrinsic[:, 3]
    front = cam[:, 2] > 0
    want, _ = cv2.projectPoints(cam[front], np.zeros(3), np.zeros(3), pinhole.K, np.array(lens))
    np.testing.assert_allclose(uv[front], want[:, 0], atol=1e-6)
    assert np.abs(uv[front] - pinhole.project(pts)[0][front]).max() > 1.0  # the lens matters
    path = tmp_path / "lens.json"
    calib.save(path)
    assert json.loads(path.read_text())["distortion"] == list(lens)
    back = Calibration.from_file(path)
    assert back.distortion == lens
    assert back.scaled(672, 399).distortion == lens  # normalised coordinates: size-free
    assert "distortion" not in pinhole.to_dict()  # a pinhole file stays as it was


@pytest.mark.parametrize("bad", [(0.1, 0.2, 0.3), ("a", 0, 0, 0), (float("nan"), 0, 0, 0)])
def test_bad_distortion_is_refused(bad):
    pinhole = PRESETS["rig2"]
    with pytest.raises(CalibrationError, match="distortion"):
        Calibration(pinhole.K, pinhole.extrinsic, pinhole.image_size, "bad", bad)


def test_points_far_off_the_axis_do_not_fold_into_a_distorted_image():
    K = np.array([[54.75, 0, 55.5], [0, 54.75, 55.5], [0, 0, 1.0]])
    calib = Calibration(K, np.eye(3, 4), (112, 112), "barrel", (-0.06, 0, 0, 0, 0))
    # 74 and 76 degrees off the axis (a wall beside the robot): the raw polynomial puts them
    # inside the 112 px image; they are not in the camera's view.
    pts = np.array([[3.5, 0.0, 1.0], [3.9, 0.0, 1.0], [0.3, 0.1, 1.0]])
    uv, visible = calib.project(pts)
    assert visible.tolist() == [False, False, True]
    assert np.isnan(uv[:2]).all()
