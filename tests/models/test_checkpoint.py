"""Reading a training checkpoint: the real thing, and a message for each file that is not one."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from tests.models.helpers import assert_payload_runs, malicious_file
from ttczoo.models.checkpoint import CheckpointError, read_checkpoint
from ttczoo.models.weights import UnsafeFileError, write_weights

CHECKPOINT = {
    "epoch": 3,
    "state_dict": {"net.w": torch.arange(4.0)},
    "hyper_parameters": {"backbone": "resnet8", "backbone_args": {"image_size": 16}},
}


def _checkpoint(path: Path) -> Path:
    torch.save(CHECKPOINT, path)
    return path


def test_read_checkpoint_returns_what_fit_saved(tmp_path) -> None:
    got = read_checkpoint(_checkpoint(tmp_path / "last.ckpt"))
    assert got["epoch"] == 3 and got["hyper_parameters"] == CHECKPOINT["hyper_parameters"]
    assert torch.equal(got["state_dict"]["net.w"], CHECKPOINT["state_dict"]["net.w"])


def _text(path: Path) -> Path:
    path.write_text("epoch: 3\n")
    return path


def _truncated(path: Path) -> Path:
    data = _checkpoint(path).read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def _empty(path: Path) -> Path:
    path.write_bytes(b"")
    return path


def _safetensors(path: Path) -> Path:
    return write_weights({"w": torch.zeros(2)}, path, safetensors=True)


def _hdf5(path: Path) -> Path:
    path.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 64)
    return path


def _state_dict(path: Path) -> Path:
    torch.save({"w": torch.zeros(2)}, path)
    return path


@pytest.mark.parametrize(
    ("make", "says"),
    [
        (_text, r"not a readable ttczoo checkpoint: not a torch file \(text, or another format\)"),
        (_truncated, "not a readable ttczoo checkpoint: truncated: its zip archive is incomplete"),
        (_empty, "not a readable ttczoo checkpoint: empty, or cut off"),
        (_safetensors, "is a safetensors weights file .*not a training checkpoint; start from it "
         "with --model.init_weights FILE"),
        (_hdf5, r"is an HDF5 file \(Keras weights or windows\), not a training checkpoint"),
        (_state_dict, "a torch file, but not a training checkpoint .*without 'state_dict'"),
    ],
    ids=["text", "truncated", "empty", "safetensors", "hdf5", "state_dict"],
)  # fmt: skip
def test_what_is_no_checkpoint_is_named_and_said(tmp_path, make, says) -> None:
    path = make(tmp_path / "run.ckpt")
    with pytest.raises(CheckpointError, match=f"^{path}:? {says}") as err:
        read_checkpoint(path)
    assert "\n" not in str(err.value) and "Traceback" not in str(err.value)


def test_a_missing_checkpoint_or_a_folder(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match=r"nope.ckpt: no such file$"):
        read_checkpoint(tmp_path / "nope.ckpt")
    with pytest.raises(FileNotFoundError, match=r"is a folder, not a checkpoint file$"):
        read_checkpoint(tmp_path)


def test_a_checkpoint_that_would_run_code_is_refused_and_nothing_runs(tmp_path) -> None:
    assert_payload_runs(tmp_path, checkpoint=True)
    marker = tmp_path / "ran.marker"
    evil = malicious_file(tmp_path / "evil.ckpt", marker, checkpoint=True)
    with pytest.raises(
        UnsafeFileError, match=r"evil.ckpt: refused: .*\(exec\) that would run code"
    ):
        read_checkpoint(evil)
    assert not marker.exists()
