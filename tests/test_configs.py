"""Every YAML under configs/ parses, builds and trains one step; the paper configs follow the paper.

Configs are found by globbing, so a new file is covered without touching this test. Each runs
through the real CLI on the six tiny 16-px recordings, with its data source switched from the
synthetic world to them and its image size shrunk to the smallest its backbone takes.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import yaml

from ttczoo.cli import main, run_training

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"
CONFIGS = sorted(CONFIG_DIR.rglob("*.yaml"))
PAPER_CONFIGS = sorted((CONFIG_DIR / "paper").glob("*.yaml"))

# Smallest image side each backbone takes (default 32: VGG-16 halves it five times).
SMALL_IMAGE_SIZE = {"alexnet": 64, "resnet8": 16}
DEFAULT_SMALL_IMAGE_SIZE = 32

# Manglik et al. (IROS 2019), MAE ± std in seconds (DESIGN.md §1), named in each header.
PAPER_MAE = {
    "vgg16_single": "0.879 ± 0.762",
    "alexnet_gandhi": "0.884 ± 0.818",
    "resnet8_dronet": "1.099 ± 0.842",
    "i3d_4f": "0.811 ± 0.642",
    "msvgg6": "0.753 ± 0.687",
}
PAPER_FRAMES = {
    "vgg16_single": 1,
    "alexnet_gandhi": 1,
    "resnet8_dronet": 1,
    "i3d_4f": 4,
    "msvgg6": 6,
}


def _id(path: Path) -> str:
    return str(path.relative_to(CONFIG_DIR))


def _load(path: Path) -> dict:
    return yaml.safe_load(path.read_text())


def _small_size(config: dict) -> int:
    return SMALL_IMAGE_SIZE.get(config["model"]["backbone"], DEFAULT_SMALL_IMAGE_SIZE)


def _on_tiny_data(path: Path, recordings: Path, *, image_size: int | None = None) -> list[str]:
    """Arguments that run config `path` on the tiny recordings, small and quiet."""
    config = _load(path)
    head_args = dict(config["model"].get("head_args") or {})
    if "hidden_features" in head_args:
        head_args["hidden_features"] = 8  # the paper's 2048 only slows the step down
    return [
        "--config",
        str(path),
        "--data.world",
        "null",
        "--data.benchmark",
        "null",
        "--data.recordings",
        str(recordings),
        "--data.image_size",
        str(image_size or _small_size(config)),
        "--data.batch_size",
        "2",
        "--data.num_workers",
        "0",
        # The whole dict: a dotted --model.head_args.hidden_features would arrive as a string.
        "--model.head_args",
        json.dumps(head_args),
        "--trainer.accelerator",
        "cpu",
        "--trainer.logger",
        "false",
        "--trainer.enable_progress_bar",
        "false",
        "--trainer.enable_model_summary",
        "false",
        # The CLI always adds its ModelCheckpoint, so enable_checkpointing=false would clash.
        "--checkpoint.save_top_k",
        "0",
        "--checkpoint.save_last",
        "false",
    ]


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_configs_are_found():
    names = {_id(p) for p in CONFIGS}
    expected = {f"paper/{n}.yaml" for n in PAPER_MAE}
    assert expected | {"msvgg6.yaml", "resnet18_lstm6.yaml", "resnet18_conv3d6.yaml"} <= names


@pytest.mark.parametrize("path", CONFIGS, ids=_id)
def test_config_trains_one_step_on_tiny_data(path, tiny_recordings, in_tmp):
    args = [
        "fit",
        *_on_tiny_data(path, tiny_recordings),
        "--trainer.max_steps",
        "1",
        "--trainer.limit_val_batches",
        "1",
        "--trainer.num_sanity_val_steps",
        "0",
        "--test_after_fit",
        "false",
    ]
    cli = run_training(args)  # what main(args) runs, returning the CLI to look into
    assert cli.trainer.global_step == 1
    assert torch.isfinite(cli.trainer.callback_metrics["train/loss_step"])
    config = _load(path)
    net = cli.model.net
    assert net.num_frames == config["data"]["num_frames"]
    assert net.input_spec.image_size == (_small_size(config),) * 2
    assert cli.model.target_mean == pytest.approx(cli.datamodule.target_mean)


@pytest.mark.parametrize("path", CONFIGS, ids=_id)
def test_print_config(path, in_tmp, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", "--config", str(path), "--print_config"])
    assert exit_info.value.code == 0
    printed = yaml.safe_load(capsys.readouterr().out)
    config = _load(path)
    for key in ("backbone", "fuser", "head"):
        assert printed["model"][key] == config["model"][key]
    assert printed["data"]["num_frames"] == config["data"]["num_frames"]


@pytest.mark.parametrize("path", PAPER_CONFIGS, ids=_id)
def test_paper_config_follows_the_paper(path):
    name = path.stem
    text, config = path.read_text(), _load(path)
    header = text[: text.index("seed_everything")]
    assert "Manglik" in header and f"MAE {PAPER_MAE[name]} s" in header
    optimizer = config["model"]["optimizer"]
    assert optimizer["class_path"] == "torch.optim.SGD"
    assert optimizer["init_args"]["lr"] == 0.001
    data = config["data"]
    assert data["num_frames"] == PAPER_FRAMES[name]
    assert data["image_size"] == (200 if config["model"]["backbone"] == "resnet8" else 224)
    assert data["world"]["image_size"] == 224 and data.get("recordings") is None
    assert data["stereo"] and data["flip_p"] == 0.5
    assert config["model"]["head"] == "regression"


def test_dronet_is_gray_and_from_scratch():
    model = _load(CONFIG_DIR / "paper" / "resnet8_dronet.yaml")["model"]
    assert model["backbone"] == "resnet8"
    assert model["backbone_args"] == {"in_channels": 1, "pretrained": None}


def test_msvgg6_copies_agree():
    assert _load(CONFIG_DIR / "msvgg6.yaml") == _load(CONFIG_DIR / "paper" / "msvgg6.yaml")


@pytest.mark.parametrize("num_frames", [1, 3, 9])
def test_msvgg6_frame_sweep_builds(num_frames, tiny_recordings, in_tmp):
    """Table I's sweep is one override: the concat fuser and the head widen with K."""
    path = CONFIG_DIR / "paper" / "msvgg6.yaml"
    args = [*_on_tiny_data(path, tiny_recordings, image_size=224)]
    args += ["--model.head_args", "{hidden_features: 2048}", "--data.num_frames", str(num_frames)]
    cli = run_training(args, run=False)
    net = cli.model.net
    assert net.num_frames == num_frames
    assert net.fuser.out_features == 16 * 7 * 7 * num_frames
    assert net.head.layers[1].in_features == 16 * 7 * 7 * num_frames  # ReLU, Linear(D, 2048), ...


@pytest.mark.parametrize("num_frames", [1, 9])
@pytest.mark.parametrize("path", PAPER_CONFIGS, ids=_id)
def test_paper_config_takes_any_frame_count(path, num_frames, tiny_recordings, in_tmp):
    args = [*_on_tiny_data(path, tiny_recordings), "--data.num_frames", str(num_frames)]
    cli = run_training(args, run=False)
    net = cli.model.net.eval()
    size = net.input_spec.image_size
    clip = torch.randint(0, 256, (1, num_frames, 3, *size), dtype=torch.uint8)
    with torch.no_grad():
        seconds = net.seconds(net(clip))
    assert seconds.shape == (1,) and torch.isfinite(seconds).all()
