"""Publishing a run into the zoo and using the entry from every training entry point.

fit (tiny run) -> zoo add -> manifest with computed metrics -> test --model.zoo reproduces them
-> fit --model.zoo fine-tunes -> TTCModule.from_zoo / ttczoo.zoo.load give the same net.
"""

from __future__ import annotations

import pytest
import torch
import yaml

import ttczoo.zoo
from ttczoo.cli import run_training
from ttczoo.module import TTCModule
from ttczoo.zoo.cli import main as zoo_main
from ttczoo.zoo.errors import ZooError
from ttczoo.zoo.publish import add_checkpoint
from ttczoo.zoo.store import sha256_file

QUIET = [
    "--trainer.accelerator",
    "cpu",
    "--trainer.enable_progress_bar",
    "false",
    "--trainer.enable_model_summary",
    "false",
    "--trainer.logger",
    "false",
]


def _fit(recordings, workdir, head: str = "regression"):
    args = [
        "fit",
        "--data.recordings",
        str(recordings),
        "--data.num_frames",
        "3",
        "--data.image_size",
        "16",
        "--data.batch_size",
        "8",
        "--model.backbone",
        "resnet8",
        "--model.backbone_args",
        "{in_channels: 3}",
        "--model.head",
        head,
        "--model.head_args",
        "{hidden_features: 8}",
        "--trainer.max_epochs",
        "1",
        "--checkpoint.dirpath",
        str(workdir / "ckpt"),
        *QUIET,
    ]
    run_training(args)
    return workdir / "ckpt" / "last.ckpt"


@pytest.fixture
def published(tiny_recordings, tmp_path, monkeypatch):
    """A tiny run published as ``resnet8_concat3.tiny`` into a private zoo folder."""
    monkeypatch.chdir(tmp_path)
    zoo_dir = tmp_path / "zoo"
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(zoo_dir))
    ckpt = _fit(tiny_recordings, tmp_path)
    manifest = add_checkpoint(
        ckpt,
        name="resnet8_concat3.tiny",
        description="tiny test entry",
        licence="MIT",
        citation="the test",
        progress=False,
    )
    return manifest, ckpt, tiny_recordings


def test_add_writes_safetensors_and_a_computed_manifest(published):
    manifest, ckpt, _ = published
    folder = manifest.source.parent
    weights = folder / "resnet8_concat3.tiny.safetensors"
    assert manifest.file["sha256"] == sha256_file(weights)
    assert manifest.file["size"] == weights.stat().st_size
    assert weights.read_bytes()[:1] != b"\x80" and weights.read_bytes()[:2] != b"PK"
    m = manifest.model
    assert (m["backbone"], m["fuser"], m["head"], m["num_frames"]) == (
        "resnet8",
        "concat",
        "regression",
        3,
    )
    net = ttczoo.zoo.load("resnet8_concat3.tiny")
    assert m["parameters"] == sum(p.numel() for p in net.parameters())
    assert manifest.input["image_size"] == [16, 16] and manifest.input["fps"] == 10.0
    metrics = manifest.metrics
    assert metrics["split"] == "test" and metrics["samples"] > 0
    assert sum(b["samples"] for b in metrics["buckets"].values()) == metrics["samples"]
    assert 0.0 < metrics["mae_s"] < 6.0 and metrics["baseline_mae_s"] > 0
    assert manifest.data["trained_on"]["checkpoint"] == "last.ckpt"
    # The published weights are the run's: same state as the checkpoint's net.
    state = torch.load(ckpt, map_location="cpu", weights_only=True)["state_dict"]
    for key, value in net.state_dict().items():
        torch.testing.assert_close(value, state["net." + key])
    with pytest.raises(ZooError, match="exists"):
        add_checkpoint(
            ckpt, name="resnet8_concat3.tiny", description="x", licence="x", citation="x"
        )


def test_cli_test_on_the_entry_reproduces_the_manifest_mae(published):
    manifest, _, recordings = published
    cli = run_training(
        ["test", "--model.zoo", manifest.name, "--data.recordings", str(recordings), *QUIET]
    )
    results = cli.model.test_results["model"]
    assert abs(results["mae"] - manifest.metrics["mae_s"]) < 1e-3
    assert int(results["count"]) == manifest.metrics["samples"]
    # The data took the entry's input without being told.
    assert cli.datamodule.num_frames == 3 and cli.datamodule.image_size == 16


def test_cli_refuses_data_that_does_not_fit_the_entry(published, capsys):
    manifest, _, recordings = published
    with pytest.raises(SystemExit):
        run_training(
            [
                "test",
                "--model.zoo",
                manifest.name,
                "--data.recordings",
                str(recordings),
                "--data.num_frames",
                "5",
                *QUIET,
            ]
        )
    assert "num_frames" in capsys.readouterr().err


def test_fit_fine_tunes_from_the_entry_and_its_checkpoint_loads_without_the_zoo(
    published, tmp_path, monkeypatch
):
    manifest, _, recordings = published
    start = ttczoo.zoo.load(manifest.name).state_dict()
    cli = run_training(
        [
            "fit",
            "--model.zoo",
            manifest.name,
            "--data.recordings",
            str(recordings),
            "--trainer.max_steps",
            "2",
            "--checkpoint.dirpath",
            str(tmp_path / "tuned"),
            *QUIET,
        ]
    )
    assert cli.model.zoo_origin == manifest.name
    tuned = cli.model.net.state_dict()
    assert any(not torch.equal(start[k], tuned[k]) for k in start)
    # The fine-tuned checkpoint holds the resolved architecture: no zoo needed to load it.
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(tmp_path / "empty"))
    module = TTCModule.load_from_checkpoint(tmp_path / "tuned" / "last.ckpt")
    assert module.hparams.zoo is None and module.hparams.num_frames == 3
    for k, v in module.net.state_dict().items():
        torch.testing.assert_close(v, tuned[k])
    # test --ckpt_path with the run's own arguments (the zoo entry is gone by now) or none: the
    # data takes the checkpoint's frames and image size, not its defaults (6 frames, 112 px).
    data = ["--data.recordings", str(recordings), *QUIET]
    for extra in (["--model.zoo", manifest.name], []):
        ckpt = ["--ckpt_path", str(tmp_path / "tuned" / "last.ckpt")]
        tested = run_training(["test", *extra, *data, *ckpt])
        assert tested.datamodule.num_frames == 3 and tested.datamodule.image_size == 16
        assert "test/mae" in tested.trainer.callback_metrics


def test_from_zoo_matches_load_and_conflicts_are_named(published):
    manifest, _, _ = published
    module = TTCModule.from_zoo(manifest.name)
    net = ttczoo.zoo.load(manifest.name)
    assert module.target_mean == pytest.approx(manifest.model["target_mean"], abs=1e-6)
    clip = torch.randint(0, 255, (2, 3, 3, 16, 16), dtype=torch.uint8)
    module.eval()
    torch.testing.assert_close(module.net(clip), net(clip))
    with pytest.raises(ValueError, match="backbone='vgg16' conflicts"):
        TTCModule.from_zoo(manifest.name, backbone="vgg16")
    with pytest.raises(ZooError, match="unknown zoo entry"):
        TTCModule.from_zoo("resnet8_concat3.tiyn")


def test_gaussian_entry_reports_interval_coverage(tiny_recordings, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(tmp_path / "zoo"))
    ckpt = _fit(tiny_recordings, tmp_path, head="gaussian")
    manifest = add_checkpoint(
        ckpt,
        name="resnet8_concat3_gaussian.tiny",
        description="tiny gaussian",
        licence="MIT",
        citation="the test",
        progress=False,
    )
    metrics = manifest.metrics
    assert 0.0 <= metrics["coverage90"] <= 1.0 and metrics["nll"] == metrics["nll"]
    assert manifest.model["head"] == "gaussian"


def test_zoo_add_cli_prints_the_metrics(tiny_recordings, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    zoo_dir = tmp_path / "myzoo"
    ckpt = _fit(tiny_recordings, tmp_path)
    zoo_main(
        [
            "add",
            str(ckpt),
            "--name",
            "resnet8_concat3.cli",
            "--description",
            "from the CLI",
            "--zoo-dir",
            str(zoo_dir),
            "--no-progress",
        ]
    )
    out = capsys.readouterr().out
    data = yaml.safe_load((zoo_dir / "resnet8_concat3.cli.yaml").read_text())
    assert f"test MAE {data['metrics']['mae_s']:.4f}" in out
    assert data["format_version"] == 2 and data["licence"] == "CC-BY-4.0"
    with pytest.raises(SystemExit, match="architecture.tag"):
        zoo_main(["add", str(ckpt), "--name", "noseparator", "--description", "x"])


@pytest.mark.parametrize("damage", ["other head", "extra key"])
def test_zoo_add_names_weights_that_do_not_fit(tmp_path, damage):
    from ttczoo.models import create_model

    arch = {
        "backbone": "resnet8",
        "fuser": "concat",
        "num_frames": 2,
        "image_size": 32,
        "backbone_args": {"in_channels": 3},
        "fuser_args": {"reduced_channels": 4},
        "head_args": {"hidden_features": 8},
    }
    head = "gaussian" if damage == "other head" else "regression"
    net = create_model(
        arch["backbone"],
        arch["fuser"],
        head,
        **{k: v for k, v in arch.items() if k not in ("backbone", "fuser")},
    )
    state = {f"net.{k}": v for k, v in net.state_dict().items()}
    if damage == "extra key":
        state["net.ema_scale"] = torch.ones(1)
    ckpt = tmp_path / "run.ckpt"
    hparams = {**arch, "head": "regression", "target_mean": 2.5}
    data = {"num_frames": 2, "image_size": 32}
    torch.save(
        {"hyper_parameters": hparams, "datamodule_hyper_parameters": data, "state_dict": state},
        ckpt,
    )
    args = ["add", str(ckpt), "--name", "tiny.bad", "--description", "x"]
    with pytest.raises(SystemExit, match="its net.* weights do not fit the architecture"):
        zoo_main([*args, "--zoo-dir", str(tmp_path / "zoo"), "--no-progress"])
    assert not (tmp_path / "zoo" / "tiny.bad.safetensors").exists()
