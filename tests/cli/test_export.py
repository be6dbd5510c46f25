"""``python -m ttczoo export MODEL`` (ttczoo/cli/export.py): a zoo entry and a checkpoint to
ONNX (and TorchScript) folders, and one clear message for what it cannot export."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from tests.models.helpers import uint8_clip
from ttczoo.cli import main
from ttczoo.models import create_model

pytest.importorskip("onnxruntime")

ENTRY = "resnet8_concat6_hazard.synth2"  # shipped: 64 px ResNet-8, 6 frames, the hazard head
ARCHITECTURE = {
    "backbone": "resnet8",
    "backbone_args": {"in_channels": 3, "image_size": 16},
    "fuser": "concat",
    "fuser_args": {"reduced_channels": 4},
    "head": "gaussian",
    "head_args": {"hidden_features": 8},
}


@pytest.fixture(autouse=True)
def _repo_zoo(monkeypatch) -> None:
    """The repo's shipped zoo, whatever the caller's environment says."""
    monkeypatch.delenv("TTCZOO_ZOO_DIR", raising=False)


def write_checkpoint(path: Path) -> Path:
    """A checkpoint as ``fit`` writes it, of a tiny gaussian net, 3 frames 2 apart at 15 fps."""
    torch.manual_seed(0)
    args = {k: v for k, v in ARCHITECTURE.items() if k not in ("backbone", "fuser", "head")}
    net = create_model("resnet8", "concat", "gaussian", num_frames=3, target_mean=2.5, **args)
    torch.save(
        {
            "state_dict": {f"net.{k}": v for k, v in net.state_dict().items()},
            "hyper_parameters": {
                **ARCHITECTURE,
                "num_frames": 3,
                "target_mean": 2.5,
                "horizon_s": 6.0,
                "calibrated_level": 0.85,
            },
            "datamodule_hyper_parameters": {"fps": 15.0, "frame_stride": 2},
        },
        path,
    )
    return path


def test_a_zoo_entry_exports_with_its_manifest(tmp_path, capsys) -> None:
    from ttczoo.export.runtime import OnnxRuntime
    from ttczoo.stream.model import load_model

    main(["export", f"zoo:{ENTRY}", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    files = {"encoder.onnx", "fuser_head.onnx", "net.onnx", "head.safetensors", "export.json"}
    assert {p.name for p in tmp_path.iterdir()} == files
    for name in files:
        assert f"  {name} " in out, name
    assert "frames (n, 3, 64, 64) -> features (n, 128, 2, 2)" in out

    meta = json.loads((tmp_path / "export.json").read_text())
    loaded = load_model(f"zoo:{ENTRY}")
    manifest = loaded.net.zoo_manifest
    assert meta["name"] == ENTRY and meta["opset"] == 17
    assert (meta["level"], meta["event_threshold"]) == (loaded.level, loaded.event_threshold)
    assert meta["input"]["image_size"] == manifest.input["image_size"] == [64, 64]
    assert meta["input"]["fps"] == manifest.input["fps"]
    assert meta["input"]["channel_order"] == manifest.input["channel_order"] == "rgb"
    for key in ("backbone", "backbone_args", "fuser", "fuser_args", "head", "num_frames"):
        assert meta["model"][key] == manifest.model[key], key
    assert meta["head"]["args"]["hidden_features"] == manifest.model["head_args"]["hidden_features"]
    assert meta["target_mean"] == pytest.approx(manifest.model["target_mean"], abs=1e-6)

    runtime = OnnxRuntime.from_dir(tmp_path, threads=1)
    clip = loaded.net.preprocess(uint8_clip(1, 6, 3, 64, 64))
    with torch.no_grad():
        expected = loaded.net(clip)
    got = runtime.fuse(runtime.encode(clip[0])[None])
    assert (got - expected).abs().max() <= 1e-4
    ours, theirs = runtime.decode(got), runtime.decode(expected)
    assert (ours.ttc_s - theirs.ttc_s).abs().max() <= 1e-4
    assert (ours.p_event - theirs.p_event).abs().max() <= 1e-4


def test_a_checkpoint_exports_with_its_training_record(tmp_path, capsys) -> None:
    checkpoint = write_checkpoint(tmp_path / "tiny.ckpt")
    out_dir = tmp_path / "onnx"
    main(["export", str(checkpoint), "--out", str(out_dir)])
    assert "tiny -> " in capsys.readouterr().out
    meta = json.loads((out_dir / "export.json").read_text())
    assert meta["name"] == "tiny" and meta["level"] == 0.85 and meta["event_threshold"] is None
    assert (meta["input"]["fps"], meta["input"]["frame_stride"]) == (15.0, 2)
    assert meta["model"] == {**ARCHITECTURE, "num_frames": 3}
    assert meta["target_mean"] == 2.5


def test_torchscript(tmp_path, capsys) -> None:
    checkpoint = write_checkpoint(tmp_path / "tiny.ckpt")
    main(["export", str(checkpoint), "--format", "torchscript", "--out", str(tmp_path / "ts")])
    assert "(torchscript)" in capsys.readouterr().out
    assert {p.name for p in (tmp_path / "ts").glob("*.pt")} == {
        "encoder.pt",
        "fuser_head.pt",
        "net.pt",
    }
    with pytest.raises(SystemExit) as exit_info:
        main(["export", str(checkpoint), "--format", "torchscript", "--opset", "18"])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err == "error: --opset is for --format onnx\n"


@pytest.mark.parametrize(
    ("model", "message"),
    [
        ("zoo:no_such_entry", r"^error: zoo:no_such_entry: unknown zoo entry"),
        ("absent.ckpt", r"^error: absent\.ckpt: no such checkpoint file"),
        ("garbage.ckpt", r"^error: .*garbage\.ckpt: not a readable ttczoo checkpoint"),
        ("runs_folder", r"^error: runs_folder: is a folder, not a checkpoint file"),
    ],
)
def test_a_bad_model_is_one_message_and_a_failure(model, message, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "garbage.ckpt").write_bytes(b"not a checkpoint")
    (tmp_path / "runs_folder").mkdir()
    # SystemExit with a message: Python prints it alone (no traceback) and exits with 1.
    with pytest.raises(SystemExit, match=message) as exit_info:
        main(["export", model])
    assert isinstance(exit_info.value.code, str)
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--opset", "1"], "error: --opset 1: opset must be >= 11"),
        (["--opset", "-5"], "error: --opset -5: opset must be >= 11"),
        (["--opset", "0"], "error: --opset 0: opset must be >= 11"),
        (["--opset", "99"], "error: --opset 99: opset must be <= "),
        (["--opset", "x"], "error: python -m ttczoo export: argument --opset: invalid int value"),
        (["--format", "tflite"], "error: python -m ttczoo export: argument --format: invalid"),
        (["--out", "afile"], "error: --out afile: is a file, not a folder"),
        (["--out", "afile/x"], "error: --out afile/x: afile is a file, not a folder"),
    ],
)
def test_a_bad_argument_is_one_line_exit_2_and_writes_nothing(
    args, says, tmp_path, monkeypatch, capsys
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("a file, not a folder")
    out = ["--out", "X"] if "--out" not in args else []
    with pytest.raises(SystemExit) as exit_info:
        main(["export", f"zoo:{ENTRY}", *out, *args])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2, err
    assert err.splitlines()[0].startswith(says), err
    assert "usage:" not in err and len(err.splitlines()) <= 2, err
    assert [p.name for p in tmp_path.iterdir()] == ["afile"], "nothing written"


def test_a_failed_export_leaves_the_out_folder_as_it_was(tmp_path, monkeypatch, capsys) -> None:
    import ttczoo.export.onnx as onnx_export

    checkpoint = write_checkpoint(tmp_path / "tiny.ckpt")
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    main(["export", str(checkpoint), "--out", str(out / "done")])
    before = {p.name: p.read_bytes() for p in (out / "done").iterdir()}

    def fails(*args, **kwargs):
        raise RuntimeError("the exporter broke")

    # After the head's weights: the step that used to leave head.safetensors behind.
    monkeypatch.setattr(onnx_export, "_to_onnx", fails)
    for target in (out, out / "done", tmp_path / "new" / "deeper"):
        with pytest.raises(SystemExit, match="cannot export .*the exporter broke"):
            main(["export", str(checkpoint), "--out", str(target)])
    assert sorted(p.name for p in out.iterdir()) == ["done", "notes.txt"]
    assert {p.name: p.read_bytes() for p in (out / "done").iterdir()} == before
    assert not (tmp_path / "new").exists(), "folders made for the export are removed"
