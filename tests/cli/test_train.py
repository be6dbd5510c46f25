"""The training CLI (ttczoo/cli/train.py) end to end on tiny recordings: fit, test, predict, the
model -> data links, ``--config zoo:NAME`` and the model check that runs before any data work.

One tiny run (3 frames, a 5 s horizon, ResNet-8 at 16 px) is trained once per module and its
checkpoint reused by the test and predict checks.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
from pathlib import Path

import pytest
import torch
import yaml

from tests.conftest import (
    QUIET_TRAINER_ARGS,
    TINY_MODEL_ARGS,
    write_tiny_recordings,
)
from ttczoo.cli import main
from ttczoo.cli.train import run_training
from ttczoo.data.sources import Recordings

REPO = Path(__file__).resolve().parents[2]
ZOO_ENTRY = "resnet8_concat6.synth"  # shipped: zoo/resnet8_concat6.synth.safetensors

# A model small enough to train in a blink, and the data kept small and quiet.
TINY_MODEL = TINY_MODEL_ARGS
QUIET = ["--data.batch_size", "4", *QUIET_TRAINER_ARGS]


class Untouchable(Recordings):
    """A data source that fails loudly the moment it is built: the model is checked first."""

    def __init__(self, path: str = "never read") -> None:
        raise AssertionError("the data source was built before the model was checked")


UNTOUCHABLE = ["--data.source", f"{__name__}.Untouchable"]


def _source(recordings: Path) -> list[str]:
    return ["--data.source", "Recordings", "--data.source.path", str(recordings)]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """``fit`` once with the default loggers, 3 frames and a 5 s horizon, testing after fit."""
    root = tmp_path_factory.mktemp("cli_run")
    recordings = write_tiny_recordings(root / "recordings")
    out = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(out):
        mp.chdir(root)
        mp.setenv("TTCZOO_HOME", str(root / "home"))
        cli = run_training(
            [
                "fit",
                *_source(recordings),
                *TINY_MODEL,
                *QUIET,
                "--model.horizon_s",
                "5.0",
                "--trainer.max_epochs",
                "1",
                "--trainer.limit_train_batches",
                "2",
                "--trainer.limit_val_batches",
                "2",
                "--trainer.limit_test_batches",
                "2",
                "--test_after_fit",
                "true",
            ]
        )
    run = root / "runs" / "ttczoo" / "version_0"  # the default CSVLogger's folder
    return {
        "root": root,
        "recordings": recordings,
        "run": run,
        "best": sorted((run / "checkpoints").glob("best-*.ckpt")),
        "out": out.getvalue(),
        "target_mean": cli.datamodule.target_mean,
    }


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_fit_links_the_model_into_the_data_checkpoints_and_tests_after_fit(trained):
    run = trained["run"]
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["model"]["num_frames"] == 3 and config["model"]["horizon_s"] == 5.0
    assert config["data"]["source"]["class_path"].endswith("Recordings")
    assert trained["best"] and (run / "checkpoints" / "last.ckpt").is_file()
    out = trained["out"]
    assert "constant baseline (training mean)" in out
    # The buckets follow the model's horizon: whole seconds up to 5 s.
    assert "4-5" in out and "5-6" not in out


def test_test_after_fit_writes_the_results_report_reads(trained):
    """test_metrics.json holds the printed figures; test_predictions.csv the windows behind them."""
    import json

    run = trained["run"]
    metrics = json.loads((run / "test_metrics.json").read_text())
    assert metrics["format"] == "ttczoo.test_metrics/1"
    assert metrics["method"] == "resnet8+concat+regression, 3 frames"
    assert metrics["num_frames"] == 3 and metrics["horizon_s"] == 5.0
    assert metrics["bucket_edges"] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    assert metrics["architecture"]["backbone"] == "resnet8"
    assert metrics["checkpoint"].endswith(".ckpt") and "best-" in metrics["checkpoint"]
    assert "recordings" in metrics["data"]
    # Where the data lies is not what it is: no folder above the recordings' own.
    assert str(trained["root"]) not in metrics["data"] and "recordings: " in metrics["data"]
    assert len(metrics["data_id"]) == 12
    assert isinstance(metrics["seed"], int)  # trained in this process: the seed it ran with
    with open(run / "test_predictions.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == metrics["model"]["count"] > 0
    errors = [abs(float(r["ttc_s_pred"]) - float(r["ttc_s"])) for r in rows]
    # Rounded to 4 decimals in the file: the mean agrees to that.
    assert sum(errors) / len(errors) == pytest.approx(metrics["model"]["mae"], abs=1e-4)
    assert {r["recording"] for r in rows} <= {f"rec_{i:02d}" for i in range(6)}
    constant = metrics["constant"]
    assert constant["count"] == metrics["model"]["count"] and constant["mae"] > 0
    assert not list(run.glob(".*.tmp"))  # written through a temporary file, renamed


def test_test_after_fit_prints_one_table_and_none_of_lightnings(trained):
    assert trained["out"].count("MAE ± std") == 1
    assert "Test metric" not in trained["out"]  # Lightning's own results table


def test_test_makes_no_run_of_its_own_and_writes_beside_the_checkpoint(trained, in_tmp, capfd):
    """A config's loggers are fit's: they say where ``--ckpt_path best`` looks, but ``test``
    starts none (no version_N, no wandb run); its files go to <run>/test/<checkpoint>/."""
    config = in_tmp / "fit.yaml"
    runs = trained["root"] / "runs"
    config.write_text(
        "trainer:\n  logger:\n    - class_path: lightning.pytorch.loggers.CSVLogger\n"
        f"      init_args: {{save_dir: {runs}, name: ttczoo}}\n"
    )
    args = ["test", "--config", str(config), *_source(trained["recordings"]), *QUIET]
    main([*args, "--ckpt_path", "best", "--trainer.limit_test_batches", "2"])
    best = trained["best"][0]
    folder = trained["run"] / "test" / best.stem
    assert json.loads((folder / "test_metrics.json").read_text())["checkpoint"] == str(best)
    assert (folder / "config.yaml").is_file() and (folder / "bucket_mae.png").is_file()
    assert sorted(p.name for p in (runs / "ttczoo").iterdir()) == ["version_0"]
    assert not (in_tmp / "runs").exists()
    out, err = capfd.readouterr()
    assert out.count("MAE ± std") == 1 and "Test metric" not in out
    for noise in ("Tip: For seamless", "LeafSpec", "anonymous setting", "dirpath has changed"):
        assert noise not in err, err


def test_the_checkpoint_records_its_target_mean_and_no_init_weights(trained):
    checkpoint = torch.load(trained["best"][0], map_location="cpu", weights_only=True)
    hparams = checkpoint["hyper_parameters"]
    assert hparams["target_mean"] == pytest.approx(trained["target_mean"])
    assert hparams["init_weights"] is None
    assert (hparams["num_frames"], hparams["horizon_s"]) == (3, 5.0)


def test_test_from_a_checkpoint_brings_its_frames_and_horizon_to_the_data(trained, in_tmp, capsys):
    """Neither frames nor the model are given: the checkpoint's hparams reach the data."""
    args = ["test", *_source(trained["recordings"]), *QUIET, "--ckpt_path", str(trained["best"][0])]
    cli = run_training([*args, "--trainer.logger", "false", "--trainer.limit_test_batches", "2"])
    assert "MAE ± std" in capsys.readouterr().out
    assert (cli.datamodule.num_frames, cli.datamodule.horizon_s) == (3, 5.0)
    clip = next(iter(cli.datamodule.test_dataloader()))["clip"]
    assert clip.shape[1:] == (3, 3, 16, 16)  # (B, T, C, H, W): windows of 3 frames
    assert cli.model.target_mean == pytest.approx(trained["target_mean"])
    assert cli.model.net.input_spec.image_size == (16, 16)


def test_a_test_of_a_checkpoint_alone_records_no_seed_and_the_same_data(trained, in_tmp):
    import json

    out = in_tmp / "tested"
    args = ["test", *_source(trained["recordings"]), *QUIET, "--ckpt_path", str(trained["best"][0])]
    run_training([*args, "--trainer.logger", "false", "--test_results.output", str(out)])
    metrics = json.loads((out / "test_metrics.json").read_text())
    fitted = json.loads((trained["run"] / "test_metrics.json").read_text())
    assert metrics["seed"] is None  # this process trained nothing: no seed to claim
    assert metrics["checkpoint"] == str(trained["best"][0])
    assert metrics["data_id"] == fitted["data_id"] and metrics["data"] == fitted["data"]


def test_predict_from_the_checkpoint_covers_every_window(trained, in_tmp):
    out_csv = in_tmp / "pred.csv"
    main(
        [
            "predict",
            *_source(trained["recordings"]),
            *QUIET,
            "--ckpt_path",
            str(trained["best"][0]),
            "--trainer.logger",
            "false",
            "--prediction_writer.output",
            str(out_csv),
        ]
    )
    rows = list(csv.DictReader(out_csv.open()))
    assert rows and {"recording", "end_frame", "ttc_s_pred", "ttc_s"} <= set(rows[0])
    assert all(0.0 <= float(r["ttc_s_pred"]) <= 5.0 for r in rows)  # clamped to the horizon
    # predict covers every window of the test split, with or without a target ...
    assert any(r["ttc_s"] == "" for r in rows)
    # ... of 3 frames: the first window ends on the third frame of a recording
    assert min(int(r["end_frame"]) for r in rows) == 2


def test_rerunning_into_the_same_folder_overwrites_the_saved_config(trained, in_tmp):
    args = ["fit", *_source(trained["recordings"]), *TINY_MODEL, *QUIET]
    args += [
        "--trainer.max_steps",
        "1",
        "--trainer.limit_val_batches",
        "1",
        "--checkpoint.save_last",
        "false",
    ]
    args += ["--trainer.logger", "{class_path: CSVLogger, init_args: {save_dir: runs, name: same}}"]
    args += ["--trainer.logger.init_args.version", "fixed"]
    main([*args, "--seed_everything", "1"])
    main([*args, "--seed_everything", "2"])
    config = yaml.safe_load((in_tmp / "runs" / "same" / "fixed" / "config.yaml").read_text())
    assert config["seed_everything"] == 2


def test_the_data_follows_the_model_so_data_num_frames_is_refused(in_tmp, capsys):
    with pytest.raises(SystemExit):
        main(["fit", *UNTOUCHABLE, "--data.num_frames", "3"])
    assert '"data.num_frames" must be given via "model.num_frames"' in capsys.readouterr().err


# --- the model is checked before anything is built -------------------------------------------


def _other_net_file(path: Path) -> Path:
    """TTCNet weights of another architecture than TINY_MODEL's (pool fuser, 4 hidden)."""
    from ttczoo.models import create_model

    net = create_model(
        "resnet8",
        "pool",
        num_frames=3,
        backbone_args={"in_channels": 3, "image_size": 16},
        head_args={"hidden_features": 4},
    )
    torch.save(net.state_dict(), path)
    return path


@pytest.mark.parametrize(
    ("args", "says", "never"),
    [
        pytest.param(
            ["--model.backbone", "resnet88"],
            "unknown backbone 'resnet88'; did you mean 'resnet8'",
            None,
            id="unknown-backbone",
        ),
        pytest.param(
            ["--model.fuser_args", "{reduced_chanels: 8}"],
            "'reduced_chanels'; accepted: reduced_channels",
            None,
            id="misspelt-keyword",
        ),
        pytest.param(
            ["--model.fuser_args", "{in_channels: 3}"],
            "'in_channels' are wired from the other parts",
            None,
            id="wired-keyword",
        ),
        pytest.param(
            ["--model.head_args", "{hidden: 3}"],
            "accepted: hidden_features, dropout",
            "in_features",  # wired, so never offered
            id="head-keyword",
        ),
        pytest.param(
            ["--model.backbone", "timm", "--model.backbone_args", "{image_size: 32, foo: 1}"],
            "timm resnet18 does not take 'foo'",
            None,
            id="timm-keyword",
        ),
        pytest.param(
            ["--model.backbone", "timm", "--model.backbone_args", "{model_name: resnet181}"],
            "timm has no model 'resnet181'; did you mean 'resnet18'",
            None,
            id="timm-model-name",
        ),
        pytest.param(
            ["--model.backbone", "vgg16", "--model.backbone_args", "{image_size: 16}"],
            "image_size must be >= 32",
            None,
            id="image-too-small",
        ),
        pytest.param(
            ["--model.init_weights", "{other_net}"],
            "does not fit this TTCNet: shape mismatch",
            None,
            id="init-weights-do-not-fit",
        ),
        pytest.param(
            ["--model.init_weights", "{missing}"],
            "weights not found",
            None,
            id="init-weights-missing",
        ),
        pytest.param(
            ["--model.backbone_args", "{in_channels: 3, image_size: 16, pretrained: {junk}}"],
            "no key such as 'conv1.weight', so these are not ResNet-8 weights",
            None,
            id="pretrained-does-not-fit",
        ),
        pytest.param(
            ["--model.init_weights", "zoo:no_such_entry"],
            "unknown zoo entry 'no_such_entry'",
            None,
            id="init-weights-unknown-zoo-entry",
        ),
    ],
)
def test_the_model_is_checked_before_the_data_is_built(tmp_path, in_tmp, capsys, args, says, never):
    torch.save({"foo": torch.zeros(1)}, tmp_path / "junk.pt")
    files = {
        "{other_net}": str(_other_net_file(tmp_path / "other.pt")),
        "{junk}": str(tmp_path / "junk.pt"),
        "{missing}": str(tmp_path / "missing.pt"),
    }
    for placeholder, path in files.items():
        args = [a.replace(placeholder, path) for a in args]
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", *UNTOUCHABLE, *TINY_MODEL, *args])
    assert exit_info.value.code != 0
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err, err
    assert never is None or never not in err


def test_a_bad_model_creates_no_synthetic_world(in_tmp, capsys):
    """The default source is the synthetic world; a bad part fails before it is generated."""
    home = Path(os.environ["TTCZOO_HOME"])
    with pytest.raises(SystemExit):
        main(["fit", "--model.backbone", "resnet88"])
    assert "unknown backbone 'resnet88'" in capsys.readouterr().err
    assert not any(home.iterdir()), list(home.iterdir())


# --- configs -----------------------------------------------------------------------------


def _printed_config(args: list[str], capsys) -> dict:
    with pytest.raises(SystemExit) as exit_info:
        main([*args, "--print_config"])
    assert exit_info.value.code == 0
    return yaml.safe_load(capsys.readouterr().out)


def test_print_config_shows_the_model_and_leaves_the_linked_data_keys_out(in_tmp, capsys):
    printed = _printed_config(
        ["fit", "--config", str(REPO / "configs" / "quickstart.yaml")], capsys
    )
    assert printed["model"]["backbone"] == "resnet8"
    assert printed["model"]["backbone_args"]["image_size"] == 64
    assert printed["model"]["num_frames"] == 6
    assert "num_frames" not in printed["data"] and "horizon_s" not in printed["data"]


def test_the_default_source_is_the_synthetic_world(in_tmp, capsys):
    printed = _printed_config(["fit"], capsys)
    assert printed["data"]["source"]["class_path"].endswith("SyntheticWorld")


def test_dotted_part_arguments_keep_their_types(in_tmp, capsys):
    """``--model.head_args.hidden_features 16`` is the number 16, not the string "16"."""
    args = ["fit", "--config", str(REPO / "configs" / "quickstart.yaml")]
    args += ["--model.head_args.hidden_features", "16", "--model.head_args.dropout", "0.25"]
    args += ["--model.backbone_args.pretrained", "zoo:dronet"]
    model = _printed_config(args, capsys)["model"]
    assert model["head_args"]["hidden_features"] == 16
    assert model["head_args"]["dropout"] == 0.25
    assert model["backbone_args"]["pretrained"] == "zoo:dronet"
    assert model["backbone_args"]["image_size"] == 64  # the config's, kept


@pytest.mark.parametrize(
    "option",
    [["--config", f"zoo:{ZOO_ENTRY}"], [f"--config=zoo:{ZOO_ENTRY}"], ["-c", f"zoo:{ZOO_ENTRY}"]],
    ids=["--config", "--config=", "-c"],
)
def test_config_zoo_name_reads_the_entry_as_a_config(option, in_tmp, capsys):
    model = _printed_config(["fit", *option], capsys)["model"]
    assert model["init_weights"] == f"zoo:{ZOO_ENTRY}"
    assert (model["backbone"], model["fuser"], model["num_frames"]) == ("resnet8", "concat", 6)
    assert model["backbone_args"] == {"in_channels": 3, "image_size": 64}
    assert model["head_args"]["hidden_features"] == 256


def test_a_zoo_entry_is_evaluated_with_its_weights_and_target_mean(tiny_recordings, in_tmp):
    from safetensors.torch import load_file

    args = ["test", "--config", f"zoo:{ZOO_ENTRY}", *_source(tiny_recordings), *QUIET]
    cli = run_training([*args, "--trainer.logger", "false", "--trainer.limit_test_batches", "1"])
    assert cli.model.target_mean == pytest.approx(2.723508)  # the entry's, not the data's
    assert cli.model.target_mean != pytest.approx(cli.datamodule.target_mean)
    assert cli.datamodule.num_frames == 6  # the entry's frames, through the link
    weights = load_file(REPO / "zoo" / f"{ZOO_ENTRY}.safetensors")
    key = next(k for k in weights if k.endswith("weight"))
    torch.testing.assert_close(cli.model.net.state_dict()[key], weights[key])
    assert cli.trainer.callback_metrics["test/mae"] >= 0


def test_later_overrides_win_over_a_zoo_config_and_the_weights_must_still_fit(in_tmp, capsys):
    with pytest.raises(SystemExit):
        main(["fit", "--config", f"zoo:{ZOO_ENTRY}", *UNTOUCHABLE, "--model.num_frames", "3"])
    err = capsys.readouterr().err
    assert f"zoo:{ZOO_ENTRY} does not fit this TTCNet" in err and "Traceback" not in err


def test_an_unknown_zoo_config_is_an_error_naming_the_entries(in_tmp):
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", "--config", "zoo:no_such_entry"])
    message = str(exit_info.value.code)
    assert message.startswith("error: unknown zoo entry 'no_such_entry'") and ZOO_ENTRY in message


def test_a_bad_data_source_option_is_a_usage_error(in_tmp, capsys):
    """An unknown benchmark or a fraction out of range is refused before any work."""
    for args, says in (
        (
            ["--data.source", "Benchmark", "--data.source.name", "ttc-sinth"],
            "did you mean ttc-synth",
        ),
        (["--data.source.val_fraction", "2"], "val_fraction and test_fraction must be in"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            main(["fit", *TINY_MODEL, *args])
        assert exit_info.value.code == 2
        assert says in capsys.readouterr().err
    assert not (in_tmp / "runs").exists()
