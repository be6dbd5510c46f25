"""Bad input to the training commands (fit, validate, test, predict) ends as one short message
naming the file, key or value, with exit status 2 (usage) or 1 (data), before any run folder,
logger or data is made; ``--debug`` shows the traceback. One test per row of the README's table.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path

import pytest
import torch

from tests.conftest import QUIET_TRAINER_ARGS, TINY_MODEL_ARGS
from ttczoo.cli import main

REPO = Path(__file__).resolve().parents[2]
ZOO_ENTRY = "resnet8_concat6.synth"


# A data source that fails loudly if it is ever built: these errors must come before the data.
NO_DATA = ["--data.source", "tests.cli.test_train.Untouchable"]


def _recordings(path) -> list[str]:
    return ["--data.source", "Recordings", "--data.source.path", str(path)]


def _fails(args: list[str], capsys) -> tuple[int, str]:
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    err = capsys.readouterr().err
    assert "Traceback" not in err and "usage:" not in err, err
    assert len(err.strip().splitlines()) <= 3, err  # the message and a hint
    return exit_info.value.code, err


@pytest.fixture
def here(tmp_path, monkeypatch) -> Path:
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _nothing_made(folder: Path) -> None:
    assert not (folder / "runs").exists()


def _a_checkpoint(path: Path) -> Path:
    """A real training checkpoint: what the tests below damage."""
    from ttczoo.module import TTCModule

    module = TTCModule(backbone_args={"in_channels": 3, "image_size": 16}, num_frames=3)
    torch.save({"state_dict": module.state_dict(), "hyper_parameters": {}}, path)
    return path


# --- arguments and config files: usage (2) -----------------------------------------------------


def test_an_unknown_option_is_one_line_and_a_pointer_to_help(here, capsys):
    code, err = _fails(["fit", *NO_DATA, "--trainer.max_epox", "3"], capsys)
    assert code == 2 and "trainer.max_epox" in err
    assert "python -m ttczoo fit --help lists the options" in err
    _nothing_made(here)


def test_a_linked_data_key_says_where_it_belongs(here, capsys):
    code, err = _fails(["test", *NO_DATA, "--data.num_frames", "0"], capsys)
    assert code == 2 and '"data.num_frames" must be given via "model.num_frames"' in err


def test_zero_frames_is_refused_before_the_data(here, capsys):
    code, err = _fails(["fit", *NO_DATA, *TINY_MODEL_ARGS, "--model.num_frames", "0"], capsys)
    assert code == 2 and "model.num_frames must be > 0, got 0" in err
    _nothing_made(here)


def test_an_image_size_the_backbone_cannot_take_fails_before_the_world_is_made(here, capsys):
    """The default source is the synthetic world: nothing of it is generated first."""
    import os

    args = ["fit", "--model.backbone_args", "{in_channels: 3, image_size: 4}"]
    code, err = _fails(args, capsys)
    assert code == 2 and "image_size must be >= 5" in err and "got 4" in err
    assert not any(Path(os.environ["TTCZOO_HOME"]).iterdir())


@pytest.mark.parametrize(
    ("command", "option", "value", "says"),
    [
        ("predict", "--prediction_writer.output", "/proc/x/p.csv", "cannot write in /proc"),
        ("predict", "--prediction_writer.output", ".", "is a folder; give a file name"),
        ("predict", "--prediction_writer.output", "cfg.yaml/p.csv", "cfg.yaml is a file, not a"),
        ("test", "--test_results.output", "cfg.yaml", "is a file, not a folder"),
    ],
)
def test_an_output_that_cannot_be_written_fails_before_the_data(
    here, capsys, command, option, value, says
):
    (here / "cfg.yaml").write_text("model: {num_frames: 3}\n")
    code, err = _fails([command, *NO_DATA, *TINY_MODEL_ARGS, option, value], capsys)
    assert code == 2 and f"error: {option} {value}: " in err and says in err, err
    _nothing_made(here)


def test_a_yaml_syntax_error_names_the_file_and_line(here, capsys):
    (here / "bad.yaml").write_text("model:\n  num_frames: [3\n")
    code, err = _fails(["fit", "--config", "bad.yaml"], capsys)
    assert code == 2 and "--config bad.yaml: not valid YAML" in err and "line 3" in err
    assert "<unicode string>" not in err


def test_a_config_file_that_is_missing_or_binary_is_named(here, capsys):
    code, err = _fails(["fit", "--config", "nowhere.yaml"], capsys)
    assert code == 2 and "--config nowhere.yaml: no such file" in err
    (here / "binary.yaml").write_bytes(b"\xff\xfe\x00\x81")
    code, err = _fails(["fit", "--config", "binary.yaml"], capsys)
    assert code == 2 and "--config binary.yaml: not a text file" in err
    (here / "text.txt").write_text("hello\n")
    code, err = _fails(["fit", "--config", "text.txt"], capsys)
    assert code == 2 and "--config text.txt: not a YAML mapping of options" in err


def test_a_misspelt_key_names_the_config_file_that_holds_it(here, capsys):
    (here / "base.yaml").write_text("model:\n  num_frames: 3\n")
    (here / "typo.yaml").write_text("model:\n  backbon: resnet8\n")
    code, err = _fails(["fit", "--config", "base.yaml", "--config", "typo.yaml"], capsys)
    assert code == 2 and "'model.backbon'" in err and "(in typo.yaml)" in err


def test_a_zoo_config_with_another_architecture_says_how_to_change_it(here, capsys):
    args = ["fit", "--config", f"zoo:{ZOO_ENTRY}", *NO_DATA, "--model.backbone", "vgg16"]
    code, err = _fails(args, capsys)
    assert code == 2 and "backbone 'vgg16' got unexpected keyword argument(s) 'in_channels'" in err
    assert f"model.init_weights is zoo:{ZOO_ENTRY}" in err and "--model.init_weights null" in err


# --- checkpoints: data (1), before anything starts ---------------------------------------------


@pytest.mark.parametrize(
    ("make", "says"),
    [
        pytest.param(lambda p: None, "no such file", id="missing"),
        pytest.param(lambda p: p.write_text("hello\n"), "not a torch file", id="text"),
        pytest.param(
            lambda p: p.write_bytes(_a_checkpoint(p).read_bytes()[:3000]), "truncated", id="cut"
        ),
        pytest.param(
            lambda p: p.write_bytes((REPO / "zoo" / f"{ZOO_ENTRY}.safetensors").read_bytes()),
            "safetensors weights file",
            id="safetensors",
        ),
        pytest.param(
            lambda p: torch.save({"conv.weight": torch.zeros(1)}, p),
            "not a training checkpoint",
            id="state-dict",
        ),
    ],
)
def test_a_bad_ckpt_path_is_named_before_any_run_starts(here, capsys, make, says):
    path = here / "model.ckpt"
    make(path)
    for command in ("fit", "test"):
        code, err = _fails([command, *NO_DATA, "--ckpt_path", str(path)], capsys)
        assert code == 1 and f"--ckpt_path {path}" in err and says in err, err
    _nothing_made(here)


class _RunsCode:
    def __reduce__(self):
        return (Path.touch, (Path("pwned"),))


def test_a_checkpoint_that_would_run_code_is_refused_unrun(here, capsys):
    path = here / "evil.ckpt"
    with zipfile.ZipFile(path, "w") as archive:  # torch's zip layout, a hostile pickle inside
        archive.writestr("evil/data.pkl", pickle.dumps({"state_dict": _RunsCode()}, protocol=2))
        archive.writestr("evil/version", "3\n")
    code, err = _fails(["test", *NO_DATA, "--ckpt_path", str(path)], capsys)
    assert code == 1 and "refused" in err
    assert not (here / "pwned").exists()


def test_best_or_last_without_a_run_says_where_it_looked(here, capsys):
    code, err = _fails(["test", *NO_DATA, "--ckpt_path", "best"], capsys)
    assert code == 1 and "--ckpt_path best: no best checkpoint under runs" in err
    code, err = _fails(["fit", *NO_DATA, "--ckpt_path", "best"], capsys)
    assert code == 2 and "fit resumes a run from its last step" in err


# --- data and weights files: data (1) ----------------------------------------------------------


def test_a_missing_recordings_folder_is_named(here, capsys):
    args = ["test", *_recordings(here / "nowhere"), *TINY_MODEL_ARGS, *QUIET_TRAINER_ARGS]
    code, err = _fails(args, capsys)
    assert code == 1 and f"recordings folder {here / 'nowhere'} does not exist" in err


def test_a_file_that_is_not_a_video_is_named(here, capsys):
    (here / "videos").mkdir()
    (here / "videos" / "clip.mp4").write_text("not a video")
    args = ["predict", "--data.source", "Videos", "--data.source.path", str(here / "videos")]
    code, err = _fails([*args, *TINY_MODEL_ARGS, *QUIET_TRAINER_ARGS], capsys)
    assert code == 1 and "clip.mp4" in err


def test_a_corrupted_zoo_file_is_named(here, capsys, monkeypatch):
    zoo = here / "zoo"
    zoo.mkdir()
    (zoo / f"{ZOO_ENTRY}.yaml").write_text((REPO / "zoo" / f"{ZOO_ENTRY}.yaml").read_text())
    weights = (REPO / "zoo" / f"{ZOO_ENTRY}.safetensors").read_bytes()
    (zoo / f"{ZOO_ENTRY}.safetensors").write_bytes(weights[: len(weights) // 2])
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(zoo))
    code, err = _fails(["test", "--config", f"zoo:{ZOO_ENTRY}", *NO_DATA], capsys)
    assert code == 1 and ZOO_ENTRY in err


def test_debug_lets_the_error_through_with_its_cause(here):
    from ttczoo.cli.errors import UserError

    with pytest.raises(UserError, match="--ckpt_path missing.ckpt: no such file") as info:
        main(["fit", *NO_DATA, "--ckpt_path", "missing.ckpt", "--debug"])
    assert isinstance(info.value.__cause__, FileNotFoundError)
