"""The command line end to end on tiny recordings: fit, test, predict, errors."""

import csv

import pytest

from ttczoo.cli import main

TINY = [
    "--data.num_frames",
    "3",
    "--data.image_size",
    "16",
    "--data.batch_size",
    "4",
    "--model.backbone",
    "resnet8",
    "--model.backbone_args",
    "{in_channels: 3}",
    "--model.head_args",
    "{hidden_features: 8}",
    "--trainer.accelerator",
    "cpu",
    "--trainer.enable_progress_bar",
    "false",
]


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_fit_fast_dev_run_with_the_default_loggers(tiny_recordings, in_tmp, capsys):
    main(
        [
            "fit",
            "--data.recordings",
            str(tiny_recordings),
            *TINY,
            "--trainer.fast_dev_run",
            "true",
            "--test_after_fit",
            "true",
        ]
    )
    out = capsys.readouterr().out
    assert "constant baseline (training mean)" in out and "5-6" in out


def test_fit_then_test_and_predict_from_the_checkpoint(tiny_recordings, in_tmp, capsys):
    common = ["--data.recordings", str(tiny_recordings), *TINY]
    main(
        [
            "fit",
            *common,
            "--trainer.max_epochs",
            "1",
            "--trainer.logger",
            "{class_path: CSVLogger, init_args: {save_dir: runs, name: tiny}}",
        ]
    )
    run = in_tmp / "runs" / "tiny" / "version_0"
    assert (run / "config.yaml").is_file()
    best = list((run / "checkpoints").glob("best-*.ckpt"))
    assert best and (run / "checkpoints" / "last.ckpt").is_file()
    main(["test", *common, "--ckpt_path", str(best[0]), "--trainer.logger", "false"])
    assert "MAE ± std" in capsys.readouterr().out
    out_csv = in_tmp / "pred.csv"
    main(
        [
            "predict",
            *common,
            "--ckpt_path",
            str(best[0]),
            "--trainer.logger",
            "false",
            "--prediction_writer.output",
            str(out_csv),
        ]
    )
    rows = list(csv.DictReader(out_csv.open()))
    assert rows and {"recording", "end_frame", "ttc_s_pred", "ttc_s"} <= set(rows[0])
    assert all(0.0 <= float(r["ttc_s_pred"]) <= 6.0 for r in rows)
    # predict covers every window of the test split, with or without a target
    assert any(r["ttc_s"] == "" for r in rows)


def test_rerunning_into_the_same_folder_overwrites_the_saved_config(tiny_recordings, in_tmp):
    args = [
        "fit",
        "--data.recordings",
        str(tiny_recordings),
        *TINY,
        "--trainer.max_steps",
        "1",
        "--trainer.limit_val_batches",
        "1",
        "--trainer.logger",
        "{class_path: CSVLogger, init_args: {save_dir: runs, name: same, version: fixed}}",
    ]
    main(args)
    main(args)
    assert (in_tmp / "runs" / "same" / "fixed" / "config.yaml").is_file()


def test_unknown_backbone_fails_before_any_work_and_lists_choices(tmp_path, in_tmp, capsys):
    missing = tmp_path / "never_created"
    with pytest.raises(SystemExit):
        main(["fit", "--data.recordings", str(missing), "--model.backbone", "resnet88"])
    err = capsys.readouterr().err
    assert "resnet88" in err and "resnet8" in err


def test_unknown_part_keyword_fails_listing_the_accepted_ones(tmp_path, in_tmp, capsys):
    with pytest.raises(SystemExit):
        main(
            [
                "fit",
                "--data.recordings",
                str(tmp_path),
                "--model.fuser",
                "concat",
                "--model.fuser_args",
                "{reduced_chanels: 8}",
            ]
        )
    err = capsys.readouterr().err
    assert "reduced_chanels" in err and "reduced_channels" in err


@pytest.mark.parametrize(
    ("args", "says", "never"),
    [
        (
            ["--model.fuser_args", "{in_channels: 3}"],
            "'in_channels' in model.fuser_args are wired",
            None,
        ),
        (["--model.head_args", "{hidden: 3}"], "accepted: hidden_features, dropout", "in_features"),
        (
            ["--model.backbone", "timm/resnet18", "--model.backbone_args", "{foo: 1}"],
            "timm/resnet18 does not take 'foo'",
            None,
        ),
    ],
)
def test_part_keywords_are_checked_before_any_work(tmp_path, in_tmp, capsys, args, says, never):
    """Wired keywords are refused, never offered; a timm model's are checked by building it."""
    missing = tmp_path / "never_created"
    with pytest.raises(SystemExit):
        main(["fit", "--data.recordings", str(missing), *args])
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err, err
    assert never is None or never not in err
    assert not missing.exists()


def test_print_config_shows_the_links(in_tmp, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", "--config", str(_repo_config("quickstart.yaml")), "--print_config"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert "backbone: resnet8" in out and "num_frames" in out


def test_dotted_part_arguments_keep_their_types(in_tmp, capsys):
    """``--model.head_args.hidden_features 16`` is the number 16, not the string "16"."""
    import yaml

    args = ["fit", "--config", str(_repo_config("quickstart.yaml")), "--print_config"]
    args += ["--model.head_args.hidden_features", "16", "--model.head_args.dropout", "0.25"]
    args += ["--model.backbone_args.pretrained", "zoo:dronet"]
    with pytest.raises(SystemExit):
        main(args)
    model = yaml.safe_load(capsys.readouterr().out)["model"]
    assert model["head_args"]["hidden_features"] == 16
    assert model["head_args"]["dropout"] == 0.25
    assert model["backbone_args"]["pretrained"] == "zoo:dronet"


def _repo_config(name):
    from pathlib import Path

    return Path(__file__).resolve().parents[1] / "configs" / name


def test_data_summary_applies_dotted_overrides_on_the_config(tiny_recordings, capsys):
    main(
        [
            "data",
            "--config",
            str(_repo_config("quickstart.yaml")),
            "--data.world",
            "null",
            "--data.recordings",
            str(tiny_recordings),
            "--data.num_frames",
            "3",
            "--data.window_step",
            "1",
        ]
    )
    out = capsys.readouterr().out
    assert "targets per horizon bucket" in out
    assert "6 recordings, 480 frames" in out


@pytest.mark.parametrize("command", ["annotate", "convert"])
def test_tools_start_without_the_training_stack(command):
    """``python -m ttczoo annotate`` must not pay for importing Lightning (seconds, ~800 MiB)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from ttczoo.commands import main\n"
        "try:\n"
        f"    main([{command!r}, '--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print(sorted(m for m in ('lightning', 'torch') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    loaded = done.stdout.strip().splitlines()[-1]
    assert "lightning" not in loaded, loaded
    if command == "annotate":
        assert loaded == "[]", loaded  # not even torch
