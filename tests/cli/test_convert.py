"""``python -m ttczoo convert``: published weights -> TTCNet / DroNet weights files.

Runs :func:`ttczoo.cli.main` in-process on checkpoints written here: the paper's multi-stream
VGG-16 layout with random weights (:mod:`tests.convert.helpers`) and DroNet's Keras layout
(:mod:`tests.models.helpers`).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from tests.convert.helpers import MEAN, original_state_dict
from tests.models.helpers import (
    assert_payload_runs,
    assert_states_equal,
    full_disk,
    keras_weights,
    malicious_file,
    random_dronet_state,
    write_keras_h5,
)
from tests.zoo.helpers import cli_error
from ttczoo.cli import main
from ttczoo.cli.convert import main as convert_main
from ttczoo.convert.nearcollision import convert_nearcollision
from ttczoo.models import TTCNet, create_model
from ttczoo.models.backbones import DroNet, ResNet8

FRAMES = 2


@pytest.fixture(scope="module")
def paper_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("paper") / "paper.pth"
    torch.save(original_state_dict(num_frames=FRAMES), path)
    return path


@pytest.fixture(scope="module")
def converted(paper_file) -> TTCNet:
    return convert_nearcollision(torch.load(paper_file, weights_only=True), mean=MEAN)


def windows_file(path: Path, *, mean: float | None) -> Path:
    """The paper's preprocessed windows file, as small as it comes (one 2x2 window)."""
    with h5py.File(path, "w") as f:
        f["rgb"] = np.zeros((1, 1, 2, 2, 3), np.uint8)
        f["labels"] = np.ones(1, np.float32)
        if mean is not None:
            f["Mean"], f["Variance"] = mean, 2.0
    return path


def paper_net() -> TTCNet:
    return create_model("vgg16", num_frames=FRAMES, backbone_args={"image_size": 224})


def test_convert_nearcollision_writes_ttcnet_safetensors(
    paper_file, converted, tmp_path, capsys
) -> None:
    from safetensors import safe_open

    out = tmp_path / "weights" / "paper.safetensors"
    windows = windows_file(tmp_path / "windows.h5", mean=MEAN)
    main(
        [
            "convert",
            "nearcollision",
            str(paper_file),
            "--mean_from",
            str(windows),
            "--out",
            str(out),
        ]
    )
    printed = capsys.readouterr().out
    assert f"{FRAMES} frames, 224 px, target_mean {MEAN:g} s" in printed
    assert f"--model.num_frames {FRAMES} --model.init_weights {out}" in printed
    with safe_open(str(out), framework="pt") as f:
        assert f.metadata() == {"source": "paper.pth"}  # one key: the same file hashes alike

    net = paper_net()
    assert net.load_weights(out) == ([], [])
    assert_states_equal(net.state_dict(), converted.state_dict())
    assert net.target_mean.item() == pytest.approx(MEAN)


def test_convert_nearcollision_output_starts_a_ttcmodule(paper_file, converted, tmp_path) -> None:
    from ttczoo.module import TTCModule

    out = tmp_path / "paper.safetensors"
    convert_main(["nearcollision", str(paper_file), "--mean", str(MEAN), "--out", str(out)])
    module = TTCModule(
        backbone="vgg16",
        backbone_args={"image_size": 224},
        num_frames=FRAMES,
        init_weights=str(out),
    )
    assert module.target_mean == pytest.approx(MEAN)  # the weights' mean: target_mean=None
    assert_states_equal(module.net.state_dict(), converted.state_dict())
    with pytest.raises(ValueError, match="does not fit this TTCNet"):
        TTCModule(backbone="vgg16", backbone_args={"image_size": 224}, init_weights=str(out))


def test_convert_nearcollision_writes_a_state_dict_with_the_given_mean(
    paper_file, tmp_path
) -> None:
    out = tmp_path / "paper.pt"
    args = ["nearcollision", str(paper_file), "--mean", "2.5", "--num_frames", str(FRAMES)]
    convert_main([*args, "--out", str(out)])
    state = torch.load(out, weights_only=True)
    assert state["target_mean"].item() == 2.5
    net = paper_net()
    net.load_weights(out)
    assert net.target_mean.item() == 2.5


@pytest.mark.parametrize(
    ("args", "message", "code"),
    [
        (["--mean", "3"], r"absent.pth", 1),
        ([], r"give --mean S or --mean_from WINDOWS.h5 \(one of them\)", 2),
        (["--mean", "fast"], r'Parser key "mean"', 2),
    ],
    ids=["missing_file", "no_mean", "bad_mean"],
)
def test_convert_nearcollision_errors(tmp_path, capsys, args, message, code) -> None:
    out = tmp_path / "x.safetensors"
    argv = ["convert", "nearcollision", str(tmp_path / "absent.pth"), *args, "--out", str(out)]
    cli_error(capsys, argv, code=code, says=f"^error: .*{message}")
    assert not out.exists()


def test_convert_nearcollision_errors_about_the_file(paper_file, tmp_path, capsys) -> None:
    out = tmp_path / "x.safetensors"
    windows = windows_file(tmp_path / "windows.h5", mean=MEAN)
    cases = {
        "both means": (
            ["--mean", "3", "--mean_from", str(windows)],
            "give --mean S or --mean_from",
            2,
        ),
        "no Mean": (
            ["--mean_from", str(windows_file(tmp_path / "no_mean.h5", mean=None))],
            "no_mean.h5: no 'Mean' dataset",
            1,
        ),
        "frames": (
            ["--mean", "3", "--num_frames", "6"],
            f"num_frames=6 given.*means {FRAMES} frames",
            1,
        ),
    }
    for args, message, code in cases.values():
        argv = ["convert", "nearcollision", str(paper_file), *args, "--out", str(out)]
        cli_error(capsys, argv, code=code, says=f"^error: .*{message}")
    assert not out.exists()


def test_convert_names_a_weights_file_of_the_wrong_kind(dronet_state, tmp_path, capsys) -> None:
    """DroNet's Keras file to the paper's converter, a torch state dict to DroNet's: exit 1, the
    file named, a hint saying what each converter reads."""
    h5 = write_keras_h5(tmp_path / "model_weights.h5", keras_weights(dronet_state))
    pth = tmp_path / "other.pth"
    torch.save({"features.0.weight": torch.zeros(2)}, pth)
    out = tmp_path / "x.safetensors"
    err = cli_error(capsys, ["convert", "nearcollision", str(h5), "--mean", "3", "--out", str(out)])
    assert err.startswith(f"error: {h5}: no 'conv_layer.weight', so this is not the paper's")
    assert "\n  hint: convert reads the authors' files as published" in err
    err = cli_error(capsys, ["convert", "dronet", str(pth), "--out", str(out)])
    assert err.startswith(f"error: {pth}: no key such as 'backbone.conv1.weight', so these are ")
    assert not out.exists()


def test_convert_refuses_a_pickle_that_would_run_code(tmp_path, capsys) -> None:
    assert_payload_runs(tmp_path)
    marker = tmp_path / "ran.marker"
    evil = malicious_file(tmp_path / "NearCollision.pth", marker)
    out = tmp_path / "x.safetensors"
    err = cli_error(
        capsys, ["convert", "nearcollision", str(evil), "--mean", "3", "--out", str(out)]
    )
    assert err.startswith(f"error: {evil}: refused: it holds a Python object (exec) that would run")
    assert not marker.exists() and not out.exists()


def test_convert_on_a_full_disk_leaves_no_half_file(paper_file, tmp_path, monkeypatch, capsys):

    import safetensors.torch

    monkeypatch.setattr(safetensors.torch, "save_file", full_disk)
    out = tmp_path / "out" / "x.safetensors"
    argv = ["convert", "nearcollision", str(paper_file), "--mean", "3", "--out", str(out)]
    err = cli_error(capsys, argv)
    assert err.startswith(f"error: writing weights {out} failed: No space left on device; ")
    assert list(out.parent.iterdir()) == []


def test_convert_options_are_spelled_with_underscores(paper_file, tmp_path, capsys) -> None:
    err = cli_error(capsys, ["convert", "nearcollision", str(paper_file), "--mean", "3"], code=2)
    assert "nearcollision.out" in err and "hint: python -m ttczoo convert --help" in err
    with pytest.raises(SystemExit) as info:
        main(["convert", "--help"])
    assert info.value.code == 0
    printed = capsys.readouterr().out
    assert "nearcollision" in printed and "dronet" in printed


# --- convert dronet --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dronet_state() -> dict[str, torch.Tensor]:
    return random_dronet_state(seed=7)


@pytest.mark.parametrize("suffix", [".pt", ".safetensors"])
def test_convert_dronet(dronet_state, tmp_path, suffix, capsys) -> None:
    h5 = write_keras_h5(tmp_path / "model_weights.h5", keras_weights(dronet_state))
    out = tmp_path / f"dronet{suffix}"
    main(["convert", "dronet", str(h5), "--out", str(out)])
    assert f"DroNet state dict ({len(dronet_state)} tensors)" in capsys.readouterr().out
    if suffix == ".pt":
        state = torch.load(out, weights_only=True)
    else:
        from safetensors import safe_open
        from safetensors.torch import load_file

        state = load_file(out)
        with safe_open(str(out), framework="pt") as f:
            assert f.metadata() == {"source": "model_weights.h5"}
    assert_states_equal(state, dronet_state)
    DroNet().load_state_dict(state)  # strict
    backbone = {
        k.removeprefix("backbone."): v for k, v in state.items() if k.startswith("backbone.")
    }
    assert_states_equal(ResNet8(pretrained=out).state_dict(), backbone)


def test_convert_dronet_errors(dronet_state, tmp_path, capsys) -> None:
    layers = keras_weights(dronet_state)
    del layers["conv2d_5"]
    h5 = write_keras_h5(tmp_path / "broken.h5", layers)
    broken = ["convert", "dronet", str(h5), "--out", str(tmp_path / "x.pt")]
    cli_error(capsys, broken, says=r"^error: .*no weights for Keras layer 'conv2d_5'")
    absent = ["convert", "dronet", str(tmp_path / "absent.h5"), "--out", str(tmp_path / "x.pt")]
    cli_error(capsys, absent, says=r"^error: DroNet weights not found: .*absent.h5")
    assert not (tmp_path / "x.pt").exists()
