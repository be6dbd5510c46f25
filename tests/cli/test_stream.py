"""``python -m ttczoo stream`` end to end: a zoo entry and a fresh checkpoint on tiny videos,
the CSV and overlay it writes, and every way a stream can fail or be stopped."""

from __future__ import annotations

import contextlib
import csv
import io
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.conftest import QUIET_TRAINER_ARGS, TINY_MODEL_ARGS, write_tiny_recordings
from tests.data.helpers import write_images, write_video
from ttczoo.cli import main
from ttczoo.stream import StreamingForecaster, load_model
from ttczoo.stream.overlay import OverlayStyle
from ttczoo.stream.run import run_stream
from ttczoo.stream.source import FrameSource, SourceFrame
from ttczoo.stream.writers import CSV_COLUMNS

ZOO = "zoo:resnet8_concat6_hazard.synth2"  # shipped, 64 px ResNet-8 with the hazard head


def rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def video_frames(path: Path) -> tuple[int, float]:
    capture = cv2.VideoCapture(str(path))
    count = 0
    while capture.read()[0]:
        count += 1
    fps = capture.get(cv2.CAP_PROP_FPS)
    capture.release()
    return count, fps


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """A hazard-head checkpoint of a 1-epoch fit on tiny recordings (3 frames, 16 px)."""
    from ttczoo.cli.train import run_training

    root = tmp_path_factory.mktemp("stream_fit")
    recordings = write_tiny_recordings(root / "recordings")
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(io.StringIO()):
        mp.chdir(root)
        mp.setenv("TTCZOO_HOME", str(root / "home"))
        run_training(
            [
                "fit",
                "--data.source",
                "Recordings",
                "--data.source.path",
                str(recordings),
                *TINY_MODEL_ARGS,
                "--model.head",
                "hazard",
                "--data.event_free_windows",
                "true",
                "--data.batch_size",
                "4",
                *QUIET_TRAINER_ARGS,
                "--trainer.logger",
                "false",
                "--trainer.default_root_dir",
                str(root),
                "--trainer.max_epochs",
                "1",
                "--trainer.limit_train_batches",
                "2",
                "--trainer.limit_val_batches",
                "2",
            ]
        )
    found = sorted(root.rglob("best*.ckpt"))
    assert found, f"no checkpoint under {root}"
    return found[0]


def test_a_zoo_model_on_a_30fps_video_writes_the_csv_and_a_same_length_overlay(tmp_path, capsys):
    video = write_video(tmp_path / "walk.mp4", 45, fps=30.0)
    out, table = tmp_path / "overlay.mp4", tmp_path / "walk.csv"
    main(["stream", str(video), "--model", ZOO, "--csv", str(table), "--out", str(out), "--quiet"])
    got = rows(table)
    assert list(got[0]) == list(CSV_COLUMNS)
    # 45 frames at 30 fps -> 15 model frames; the first forecast needs 6 of them.
    assert [int(r["frame"]) for r in got] == list(range(15, 45, 3))
    np.testing.assert_allclose([float(r["time_s"]) for r in got], np.arange(5, 15) / 10, atol=1e-3)
    for r in got:
        assert 0 <= float(r["ttc_lo"]) <= float(r["ttc_s"]) <= float(r["ttc_hi"]) <= 6
        assert 0 <= float(r["p_event"]) <= 1 and float(r["latency_ms"]) > 0
    assert video_frames(out) == (45, 30.0), "every source frame, at the source's rate"
    assert capsys.readouterr().err == ""


def test_a_checkpoint_streams_an_image_folder_with_its_fitted_values(checkpoint, tmp_path, capsys):
    loaded = load_model(checkpoint)
    assert loaded.net.num_frames == 3 and loaded.net.head.has_event
    folder = write_images(tmp_path / "seq", 8)
    table = tmp_path / "seq.csv"
    main(["stream", str(folder), "--model", str(checkpoint), "--csv", str(table)])
    got = rows(table)
    assert [int(r["frame"]) for r in got] == list(range(2, 8))
    assert all(r["p_event"] for r in got)
    err = capsys.readouterr().err
    assert "seq: 8 frames, 6 forecasts (torch, cached features)" in err


def test_a_video_that_breaks_mid_way_keeps_complete_files_and_names_the_frame(tmp_path):
    video = write_video(tmp_path / "cut.avi", 60, fps=10.0)
    data = video.read_bytes()
    video.write_bytes(data[: len(data) // 2])
    out, table = tmp_path / "overlay.avi", tmp_path / "cut.csv"
    with pytest.raises(SystemExit, match=r"cut.avi: decoding stopped at frame (\d+)") as info:
        main(
            [
                "stream",
                str(video),
                "--model",
                ZOO,
                "--csv",
                str(table),
                "--out",
                str(out),
                "--quiet",
            ]
        )
    broke_at = int(str(info.value).split("stopped at frame ")[1].split()[0])
    assert "the files hold every frame before it" in str(info.value)
    assert [int(r["frame"]) for r in rows(table)] == list(range(5, broke_at))
    assert video_frames(out)[0] == broke_at, "the overlay is playable up to the break"


@pytest.mark.parametrize(
    "args, says",
    [
        (["missing.mp4"], "error: missing.mp4: no such file or folder"),
        (["7"], "error: camera 7: no camera at that index"),
        (["seq", "--model", "zoo:no_such_entry"], "error: zoo:no_such_entry"),
        (["seq", "--model", "nothing.ckpt"], "error: nothing.ckpt: no such checkpoint file"),
        (["seq", "--model", "notes.ckpt"], "error: notes.ckpt: not a readable ttczoo checkpoint"),
        (["seq", "--model", "seq"], "error: seq: is a folder, not a checkpoint file"),
        (["seq", "--show"], "error: --show needs"),
        # before the model is looked for, let alone loaded
        (["seq", "--show", "--model", "nothing.ckpt"], "error: --show needs a display"),
    ],
)
def test_bad_input_is_one_message(tmp_path, monkeypatch, capsys, args, says):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    write_images(tmp_path / "seq", 3)
    (tmp_path / "notes.ckpt").write_text("not a checkpoint")
    with pytest.raises(SystemExit) as info:
        main(["stream", *args, "--quiet"])
    # a message as the exit's value, or printed before an exit status
    said = capsys.readouterr().err.strip() if isinstance(info.value.code, int) else str(info.value)
    assert said.startswith(says) and info.value.code != 0, said


def test_show_on_a_headless_opencv_says_so_before_the_model_loads(tmp_path, monkeypatch, capsys):
    import cv2

    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(cv2, "getBuildInformation", lambda: "  GUI:    NONE\n  Media I/O:\n")
    write_images(tmp_path / "seq", 3)
    with pytest.raises(SystemExit) as info:
        main(["stream", str(tmp_path / "seq"), "--show", "--model", "nothing.ckpt", "--quiet"])
    assert "headless build" in str(info.value) + capsys.readouterr().err


def _no_gpu() -> str:
    """A CUDA device this machine does not have."""
    import torch

    return f"cuda:{torch.cuda.device_count()}"


@pytest.mark.parametrize(
    "args, says",
    [
        (["--bogus"], "error: python -m ttczoo stream: unrecognized arguments: --bogus"),
        (["--source_fps", "0"], "argument --source_fps: must be positive, got 0"),
        (["--source_fps", "-3"], "argument --source_fps: must be positive, got -3"),
        (["--max_frames", "-1"], "argument --max_frames: must be a positive integer, got -1"),
        (["--max_frames", "0"], "argument --max_frames: must be a positive integer, got 0"),
        (["--timeout_s", "-1"], "argument --timeout_s: must be positive, got -1"),
        (["--threads", "0"], "argument --threads: must be a positive integer, got 0"),
        (["--store_size", "-1"], "argument --store_size: must be a positive integer, got -1"),
        (["--device", "bogus"], "error: --device bogus: not a torch device (devices here: cpu"),
        (["--device", _no_gpu()], f"error: --device {_no_gpu()}: no such device here"),
        (["--plot", "/proc/x.png"], "error: --plot /proc/x.png: cannot write in /proc"),
        (["--csv", "afile/x.csv"], "error: --csv afile/x.csv: afile is a file, not a folder"),
        (["--out", "afile/o.mp4"], "error: --out afile/o.mp4: afile is a file, not a folder"),
        (["--out", "overlay.gif"], "error: --out overlay.gif: cannot write a .gif video"),
        (["--model", ZOO, "--onnx_dir", "seq"], f"error: --model {ZOO} --onnx_dir seq: give one"),
    ],
)
def test_a_bad_argument_is_one_line_exit_2_before_anything_is_written(
    tmp_path, monkeypatch, capsys, args, says
):
    monkeypatch.chdir(tmp_path)
    write_images(tmp_path / "seq", 3)
    (tmp_path / "afile").write_text("a file, not a folder")
    with pytest.raises(SystemExit) as info:
        main(["stream", "seq", *args, "--quiet"])
    err = capsys.readouterr().err
    assert info.value.code == 2, err
    assert err.splitlines()[0].startswith("error: ") and says in err.splitlines()[0], err
    assert "usage:" not in err and "Traceback" not in err and len(err.splitlines()) <= 2, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "seq"], "nothing written"


def _interrupted_source(frames: int, then: type[BaseException] | None) -> FrameSource:
    def gen():
        for i in range(frames):
            yield SourceFrame(i, i / fps, np.full((32, 48, 3), i * 10, dtype=np.uint8))
        if then is not None:
            raise then()

    fps = 10.0 if then is not None else 5.0

    return FrameSource("fake", fps=fps, frame_count=None, live=True, size=(48, 32), frames=gen())


def test_ctrl_c_closes_the_csv_and_the_overlay(tmp_path):
    loaded = load_model(ZOO)
    summary = run_stream(
        _interrupted_source(9, KeyboardInterrupt),
        StreamingForecaster.from_model(loaded),
        model_fps=10.0,
        style=OverlayStyle(loaded.name),
        csv_path=tmp_path / "f.csv",
        overlay_path=tmp_path / "f.mp4",
        progress=False,
    )
    assert summary.stopped == "interrupted" and summary.frames == 9
    assert [int(r["frame"]) for r in rows(tmp_path / "f.csv")] == [5, 6, 7, 8]
    assert video_frames(tmp_path / "f.mp4") == (9, 10.0)


def test_a_slow_source_is_noted_once_and_its_frames_repeated(tmp_path):
    loaded = load_model(ZOO)
    notes = []
    source = _interrupted_source(6, None)
    summary = run_stream(
        source,
        StreamingForecaster.from_model(loaded),
        model_fps=10.0,
        style=OverlayStyle("m"),
        csv_path=tmp_path / "f.csv",
        progress=False,
        log=notes.append,
    )
    assert len(notes) == 1 and "5 fps, fewer than the model's 10" in notes[0]
    # A live source at 5 fps: the first frame stands for one tick, the second for the one it
    # left and its own two, each later one for two; the 6th tick is filled by frame 2.
    assert [int(r["frame"]) for r in rows(tmp_path / "f.csv")] == [2, 3, 4, 5]
    assert summary.frames == 6


def test_the_onnx_runtime_streams_the_torch_forecasts(tmp_path):
    video = write_video(tmp_path / "walk.mp4", 30, fps=30.0)
    main(["stream", str(video), "--model", ZOO, "--csv", str(tmp_path / "t.csv"), "--quiet"])
    main(
        [
            "stream",
            str(video),
            "--model",
            ZOO,
            "--runtime",
            "onnx",
            "--csv",
            str(tmp_path / "o.csv"),
            "--quiet",
        ]
    )
    main(["export", ZOO, "--format", "onnx", "--out", str(tmp_path / "export")])
    main(
        [
            "stream",
            str(video),
            "--onnx_dir",
            str(tmp_path / "export"),
            "--csv",
            str(tmp_path / "d.csv"),
            "--quiet",
        ]
    )
    torch_rows = rows(tmp_path / "t.csv")
    for other in ("o.csv", "d.csv"):
        got = rows(tmp_path / other)
        assert [r["frame"] for r in got] == [r["frame"] for r in torch_rows]
        for a, b in zip(torch_rows, got):
            for key in ("ttc_s", "ttc_lo", "ttc_hi", "p_event"):
                assert abs(float(a[key]) - float(b[key])) <= 1e-3, (other, key)  # CSV rounding


def test_a_live_overlay_is_written_at_the_rate_frames_arrived(tmp_path):
    def gen():
        for i in range(40):  # the camera declares 30 fps but delivers 7.5
            yield SourceFrame(i, i / 7.5, np.full((32, 48, 3), i, dtype=np.uint8))

    source = FrameSource("cam", fps=30.0, frame_count=None, live=True, size=(48, 32), frames=gen())
    loaded = load_model(ZOO)
    run_stream(
        source,
        StreamingForecaster.from_model(loaded),
        model_fps=10.0,
        style=OverlayStyle("m"),
        overlay_path=tmp_path / "live.avi",
        progress=False,
        log=lambda _: None,
    )
    count, fps = video_frames(tmp_path / "live.avi")
    assert count == 40 and fps == pytest.approx(7.5, abs=0.01)
