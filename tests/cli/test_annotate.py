"""``python -m ttczoo annotate``: options (underscored, jsonargparse) reach the pipeline, errors
are one line, and the command starts without the training stack."""

from __future__ import annotations

import errno
import json
import subprocess
import sys

import numpy as np
import pytest

import ttczoo.annotate.annotate as annotate_module
import ttczoo.annotate.detectors as detectors
from tests.annotate.helpers import CALIB, FakeHOG, raw_folder
from ttczoo.annotate.annotate import annotate_folder
from ttczoo.annotate.detectors import HOGDetector
from ttczoo.cli import TOOL_COMMANDS
from ttczoo.cli import main as ttczoo_main
from ttczoo.cli.annotate import main
from ttczoo.data.recordings import Recording


def run(capsys, *args: str) -> tuple[str, str]:
    """Run through ``python -m ttczoo``'s dispatch; (stdout, stderr)."""
    ttczoo_main(["annotate", *args])
    captured = capsys.readouterr()
    return captured.out, captured.err


def fails(capsys, *args: str, code: int | None = None) -> str:
    """Run a command that must fail (with exit status ``code``, when given); its stderr, which
    must be a message, not a traceback."""
    with pytest.raises(SystemExit) as info:
        ttczoo_main(["annotate", *args])
    assert info.value.code not in (0, None)
    assert code is None or info.value.code == code
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err and "usage:" not in err, err
    return err


@pytest.fixture
def scene_args(tmp_path):
    src, box_root = raw_folder(tmp_path, ("a",))
    calib = tmp_path / "calib.json"
    CALIB.save(calib)
    fix = tmp_path / "fix.yaml"
    fix.write_text("recordings:\n  a:\n    frames:\n      0-1: {label: 1}\n")
    args = [str(src / "a.mat"), "--calib", str(calib), "--boxes", str(box_root / "a")]
    return tmp_path, src, box_root, args, str(fix)


def test_annotate_a_recording_with_corrections_and_rules(scene_args, capsys):
    tmp_path, _, _, args, fix = scene_args
    out, _ = run(
        capsys,
        *args,
        "--out",
        str(tmp_path / "out"),
        "--image_size",
        "16",
        "--no_progress",
        "true",
        "--corrections",
        fix,
    )
    assert "1 recording(s) in" in out
    rec = Recording(tmp_path / "out" / "a")
    assert rec.labels.tolist() == [1, 1, 0, 1, 1, 0] and rec.width == 16
    meta = json.loads((tmp_path / "out" / "a" / "meta.json").read_text())
    assert meta["extra"]["annotation"]["box_distance"] == "median"
    run(
        capsys,
        *args,
        "--out",
        str(tmp_path / "near"),
        "--box_distance",
        "nearest",
        "--box_first_index",
        "1",
        "--no_progress",
        "true",
    )
    meta = json.loads((tmp_path / "near" / "a" / "meta.json").read_text())
    assert meta["extra"]["annotation"]["box_distance"] == "nearest"
    np.testing.assert_allclose(
        Recording(tmp_path / "near" / "a").min_distance_m,
        [3.0, 2.0, np.nan, 0.9, 0.7, np.nan],
        atol=0.01,
    )
    assert Recording(tmp_path / "near" / "a").width == 224  # the default image_size


def test_the_command_line_gives_what_the_python_api_gives(scene_args, capsys):
    tmp_path, src, box_root, _, _ = scene_args
    calib = str(tmp_path / "calib.json")
    run(
        capsys,
        str(src),
        "--calib",
        calib,
        "--boxes",
        str(box_root),
        "--out",
        str(tmp_path / "cli"),
        "--image_size",
        "0",
        "--nms",
        "1",
        "--score_threshold",
        "0",
        "--no_progress",
        "true",
    )
    annotate_folder(
        src,
        tmp_path / "api",
        calib=CALIB,
        boxes_dir=box_root,
        image_size=None,
        nms_iou=None,
        score_threshold=None,
        progress=False,
    )
    a, b = Recording(tmp_path / "cli" / "a"), Recording(tmp_path / "api" / "a")
    assert (a.width, a.height) == (b.width, b.height) == (100, 80)  # 0: the native size
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.min_distance_m, b.min_distance_m)
    np.testing.assert_array_equal(a.frames("left", range(6)), b.frames("left", range(6)))


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--box_distance", "mean"], "Expected a typing.Literal['median', 'nearest']"),
        (["--box_first_index", "2"], "box_first_index"),
        (["--image_size", "-1"], "error: --image_size must be positive"),
        (["--detector", "hog"], "error: give --boxes DIR or --detector hog|frcnn (one of them)"),
        (["--no_progress"], "--no_progress: expected one argument"),
        (["--image-size", "16"], "image-size"),  # options are spelled with underscores
    ],
)
def test_bad_options_are_refused(scene_args, capsys, extra, message):
    tmp_path, _, _, args, _ = scene_args
    err = fails(capsys, *args, "--out", str(tmp_path / "o"), *extra, code=2)
    assert message in err
    assert not (tmp_path / "o").exists()


def test_tool_errors_are_one_line(tmp_path, capsys):
    err = fails(
        capsys,
        str(tmp_path / "x.mat"),
        "--calib",
        "rig1",
        "--detector",
        "frcnn",
        "--out",
        str(tmp_path / "o"),
        code=2,
    )
    assert err.splitlines() == [
        "error: --detector frcnn needs --detector_weights FILE (nothing downloads)",
        "  hint: see python -m ttczoo annotate --help",
    ]
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps({"K": [[1]], "extrinsic": CALIB.extrinsic.tolist(), "image_size": [1, 1]})
    )
    err = fails(capsys, str(tmp_path), "--calib", str(bad), "--boxes", "b", "--out", "x", code=1)
    assert err.startswith("error: ") and "K must be 3×3" in err
    err = fails(
        capsys,
        str(tmp_path / "gone.mat"),
        "--calib",
        "rig1",
        "--boxes",
        "b",
        "--out",
        str(tmp_path / "o"),
        code=1,
    )
    assert "gone.mat" in err


def test_a_bad_box_file_is_a_data_error_naming_its_line(scene_args, capsys):
    tmp_path, _, box_root, args, _ = scene_args
    (box_root / "a" / "frame_0003.txt").write_text("1 2 3\n")
    err = fails(capsys, *args, "--out", str(tmp_path / "o"), "--no_progress", "true", code=1)
    assert "annotating a.mat failed:" in err and "frame_0003.txt line 1" in err
    assert list((tmp_path / "o").iterdir()) == []


def test_a_full_disk_names_the_recording_and_what_failed(scene_args, capsys, monkeypatch):
    import ttczoo.data.recordings as recordings

    def full_disk(*args):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(recordings, "_write_labels", full_disk)
    tmp_path, _, _, args, _ = scene_args
    err = fails(capsys, *args, "--out", str(tmp_path / "o"), "--no_progress", "true", code=1)
    assert f"recording {tmp_path / 'o' / 'a'}: writing labels.csv failed: No space left" in err
    assert "hint: free space on that disk" in err
    assert list((tmp_path / "o").iterdir()) == []


# ------------------------------------------------------------------------- the HOG detector


@pytest.fixture
def fake_hog(monkeypatch):
    fake = FakeHOG()
    monkeypatch.setattr(detectors, "hog_descriptor_class", lambda: fake)
    return fake


@pytest.fixture
def seen(monkeypatch):
    """The keyword arguments annotate_folder is called with (it runs nothing)."""
    calls = {}
    monkeypatch.setattr(annotate_module, "annotate_folder", lambda *a, **kw: calls.update(kw) or [])
    return calls


@pytest.mark.parametrize(
    ("flag", "upscale"),
    [
        (["--hog_upscale", "2.5"], 2.5),
        (["--hog_upscale", "2"], 2.0),
        ([], 1.0),
        (["--hog_upscale", "auto"], None),
    ],
)
def test_hog_upscale_reaches_the_detector(fake_hog, seen, flag, upscale):
    main(["x.mat", "--calib", "rig1", "--detector", "hog", "--out", "o", *flag])
    assert isinstance(seen["detector"], HOGDetector) and seen["detector"].upscale == upscale


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--detector", "hog", "--hog_upscale", "0"], "--hog_upscale must be a number > 0"),
        (["--detector", "hog", "--hog_upscale", "inf"], "Given value: inf"),  # not JSON
        (["--detector", "hog", "--hog_upscale", "x"], "Given value: x"),
        (["--boxes", "b", "--hog_upscale", "2"], "error: --hog_upscale needs --detector hog"),
    ],
)
def test_bad_hog_upscale(monkeypatch, capsys, fake_hog, args, message):
    monkeypatch.setattr(annotate_module, "annotate_folder", lambda *a, **kw: pytest.fail("ran"))
    assert message in fails(capsys, "x.mat", "--calib", "rig1", "--out", "o", *args)


def test_options_reach_annotate_folder(seen):
    main(
        [
            "raw",
            "--calib",
            "rig2",
            "--out",
            "o",
            "--boxes",
            "b",
            "--box_first_index",
            "0",
            "--box_pattern",
            "*.csv",
            "--image_size",
            "0",
            "--fps",
            "5",
            "--threshold",
            "1.5",
            "--no_progress",
            "true",
        ]
    )
    assert seen["calib"].name == "rig2" and seen["boxes_dir"] == "b"
    assert seen["box_first_index"] == 0 and seen["box_pattern"] == "*.csv"
    assert seen["image_size"] is None and seen["fps"] == 5.0 and seen["threshold_m"] == 1.5
    assert seen["progress"] is False and seen["detector"] is None and seen["corrections"] is None
    # the paper's box filter by default
    assert (seen["score_threshold"], seen["nms_iou"], seen["box_distance"]) == (0.8, 0.3, "median")


def test_frcnn_gets_its_weights_arch_and_device(monkeypatch, seen):
    made = {}
    monkeypatch.setattr(detectors, "make_detector", lambda name, **kw: made.update(kw) or name)
    main(
        [
            "x.mat",
            "--calib",
            "rig1",
            "--out",
            "o",
            "--detector",
            "frcnn",
            "--detector_weights",
            "w.pt",
            "--detector_arch",
            "mobilenet_v3_large_320_fpn",
            "--device",
            "cpu",
        ]
    )
    assert made == {"weights": "w.pt", "arch": "mobilenet_v3_large_320_fpn", "device": "cpu"}
    assert seen["detector"] == "frcnn" and seen["boxes_dir"] is None


# ------------------------------------------------------------------------------- dispatch


def test_the_command_starts_without_the_training_stack():
    assert TOOL_COMMANDS["annotate"] == "ttczoo.cli.annotate"
    code = (
        "import sys\n"
        "from ttczoo.cli import main\n"
        "try:\n"
        "    main(['annotate', '--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print(sorted(m for m in ('lightning', 'torch', 'ttczoo.models') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "--box_distance" in done.stdout and "--hog_upscale" in done.stdout
    assert done.stdout.strip().splitlines()[-1] == "[]"
