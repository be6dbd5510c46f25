"""Every YAML under configs/ is flat and complete, parses, builds and trains one step; the paper
configs follow the paper.

Configs are found by globbing, so a new file is covered without touching this test. Each runs
through the real CLI on the six tiny 16-px recordings, with its data source switched from the
synthetic world (or the benchmark) to them and its backbone's image size shrunk to the smallest
the backbone takes.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml

from ttczoo.cli import main
from ttczoo.cli.train import run_training

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"
CONFIGS = sorted(CONFIG_DIR.rglob("*.yaml"))
ZOO_DIR = CONFIG_DIR.parent / "zoo"
PAPER_CONFIGS = sorted((CONFIG_DIR / "paper").glob("*.yaml"))

# A small image side each backbone takes (VGG-16 halves it five times; AlexNet needs 63).
SMALL_IMAGE_SIZE = {"alexnet": 64, "vgg16": 32}
DEFAULT_SMALL_IMAGE_SIZE = 16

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
    args = [
        "--config",
        str(path),
        "--data.source",
        "Recordings",
        "--data.source.path",
        str(recordings),
        "--model.backbone_args.image_size",
        str(image_size or _small_size(config)),
        "--data.batch_size",
        "2",
        "--data.num_workers",
        "0",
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
    if "hidden_features" in (config["model"].get("head_args") or {}):
        args += ["--model.head_args.hidden_features", "8"]  # the paper's 2048 only slows it down
    if config["model"].get("init_weights"):
        args += ["--model.init_weights", "null"]  # the weights fit the full-size net only
    return args


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_configs_are_found():
    names = {_id(p) for p in CONFIGS}
    expected = {f"paper/{n}.yaml" for n in PAPER_MAE}
    expected |= {"msvgg6.yaml", "quickstart.yaml", "resnet18_lstm6.yaml", "resnet18_conv3d6.yaml"}
    assert expected | {"zoo/resnet8_concat6.synth.yaml"} <= names


@pytest.mark.parametrize("path", CONFIGS, ids=_id)
def test_config_is_flat_and_complete(path):
    """One file says everything: no includes or interpolations, the model owns its input."""
    text, config = path.read_text(), _load(path)
    assert set(config) >= {"seed_everything", "trainer", "model", "data"}
    assert "${" not in text and "config" not in config  # no interpolation, no nested --config
    model, data = config["model"], config["data"]
    assert {"backbone", "fuser", "head", "num_frames", "optimizer"} <= set(model)
    assert isinstance(model["backbone_args"]["image_size"], int)
    # From scratch, or from an entry shipped in zoo/ (offline, no download).
    weights = model.get("init_weights")
    if weights is not None:
        assert weights.startswith("zoo:"), weights
        manifest = yaml.safe_load((ZOO_DIR / f"{weights[4:]}.yaml").read_text())
        assert (ZOO_DIR / manifest["file"]["path"]).is_file()
    # The data follows the model (frames, horizon) and serves frames as the source stores them.
    assert not {"num_frames", "horizon_s", "image_size"} & set(data)
    assert data["source"]["class_path"] in {"SyntheticWorld", "Benchmark"}
    assert not {"world", "recordings", "benchmark"} & set(data)  # the old spellings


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
    assert net.num_frames == cli.datamodule.num_frames == config["model"]["num_frames"]
    assert net.input_spec.image_size == (_small_size(config),) * 2
    assert cli.model.target_mean == pytest.approx(cli.datamodule.target_mean)
    assert type(cli.datamodule.source).__name__ == "Recordings"


@pytest.mark.parametrize("path", CONFIGS, ids=_id)
def test_print_config(path, in_tmp, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", "--config", str(path), "--print_config"])
    assert exit_info.value.code == 0
    printed = yaml.safe_load(capsys.readouterr().out)
    config = _load(path)
    for key in ("backbone", "backbone_args", "fuser", "head", "num_frames"):
        assert printed["model"][key] == config["model"][key], key
    source = printed["data"]["source"]
    assert source["class_path"].rsplit(".", 1)[-1] == config["data"]["source"]["class_path"]
    assert source["init_args"].items() >= config["data"]["source"]["init_args"].items()


@pytest.mark.parametrize("path", PAPER_CONFIGS, ids=_id)
def test_paper_config_follows_the_paper(path):
    name = path.stem
    text, config = path.read_text(), _load(path)
    header = text[: text.index("seed_everything")]
    assert "Manglik" in header and f"MAE {PAPER_MAE[name]} s" in header
    model = config["model"]
    optimizer = model["optimizer"]
    assert optimizer["class_path"] == "torch.optim.SGD"
    assert optimizer["init_args"]["lr"] == 0.001
    assert model["num_frames"] == PAPER_FRAMES[name]
    assert model["backbone_args"]["image_size"] == (200 if model["backbone"] == "resnet8" else 224)
    assert model["head"] == "regression"
    data = config["data"]
    assert data["source"]["class_path"] == "SyntheticWorld"
    assert data["source"]["init_args"]["image_size"] == 224
    assert data["stereo"] and data["flip_p"] == 0.5 and data["batch_size"] == 24


def test_dronet_is_gray_and_from_scratch():
    model = _load(CONFIG_DIR / "paper" / "resnet8_dronet.yaml")["model"]
    assert model["backbone"] == "resnet8"
    assert model["backbone_args"] == {"image_size": 200, "in_channels": 1, "pretrained": None}


def test_msvgg6_copies_agree():
    assert _load(CONFIG_DIR / "msvgg6.yaml") == _load(CONFIG_DIR / "paper" / "msvgg6.yaml")


@pytest.mark.parametrize("num_frames", [1, 3, 9])
def test_msvgg6_frame_sweep_builds(num_frames, tiny_recordings, in_tmp):
    """Table I's sweep is one override: the concat fuser and the head widen with K."""
    path = CONFIG_DIR / "paper" / "msvgg6.yaml"
    args = [*_on_tiny_data(path, tiny_recordings, image_size=224)]  # built only: no forward
    args += ["--model.head_args.hidden_features", "2048", "--model.num_frames", str(num_frames)]
    cli = run_training(args, run=False)
    net = cli.model.net
    assert net.num_frames == cli.datamodule.num_frames == num_frames
    assert net.fuser.out_features == 16 * 7 * 7 * num_frames  # 4704 for the paper's 6
    assert net.head.layers[1].in_features == 16 * 7 * 7 * num_frames  # ReLU, Linear(D, 2048), ...


@pytest.mark.parametrize("num_frames", [1, 9])
@pytest.mark.parametrize("path", PAPER_CONFIGS, ids=_id)
def test_paper_config_takes_any_frame_count(path, num_frames, tiny_recordings, in_tmp):
    args = [*_on_tiny_data(path, tiny_recordings), "--model.num_frames", str(num_frames)]
    cli = run_training(args, run=False)
    net = cli.model.net.eval()
    assert cli.datamodule.num_frames == num_frames
    size = net.input_spec.image_size
    clip = torch.randint(0, 256, (1, num_frames, 3, *size), dtype=torch.uint8)
    with torch.no_grad():
        seconds = net.seconds(net(clip))
    assert seconds.shape == (1,) and torch.isfinite(seconds).all()
