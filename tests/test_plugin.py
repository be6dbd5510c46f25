"""Third-party parts through the ``ttczoo.plugins`` entry point, end to end.

The example package (tests/plugin_example/) is made visible the way ``pip install`` would: a
``*.dist-info`` folder with its ``entry_points.txt`` on ``sys.path``. Plugins load once per
process, so the fast checks reset that flag (and restore the backbone registry afterwards); one
slow check runs the CLI in a fresh interpreter, as a user would. The zoo is a plugin too: its
``zoo:NAME`` weights source comes in through the same entry-point group.
"""

from __future__ import annotations

import ast
import importlib.metadata
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tests.conftest import write_tiny_recordings
from ttczoo import registry
from ttczoo.cli import main
from ttczoo.models import BACKBONES

PLUGIN_SOURCE = Path(__file__).resolve().parent / "plugin_example"
REPO = Path(__file__).resolve().parents[1]
QUICKSTART = REPO / "configs" / "quickstart.yaml"
ENTRY_POINTS = "[ttczoo.plugins]\ntinynet = ttczoo_tinynet\n"


def _site(root: Path, *, with_entry_point: bool) -> Path:
    """A folder for sys.path holding the dist-info that pip would write for the example."""
    site = root / "site"
    dist_info = site / "ttczoo_tinynet-0.1.0.dist-info"
    dist_info.mkdir(parents=True)
    (dist_info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: ttczoo-tinynet\nVersion: 0.1.0\n"
    )
    if with_entry_point:
        (dist_info / "entry_points.txt").write_text(ENTRY_POINTS)
    return site


def _visible(monkeypatch, tmp_path, *, with_entry_point: bool) -> None:
    """The example importable, with or without its entry point, in this process; undone after."""
    if "tinynet" in importlib.metadata.entry_points(group="ttczoo.plugins").names:
        pytest.skip("the example plugin is installed in this environment (pip install -e)")
    monkeypatch.syspath_prepend(str(PLUGIN_SOURCE))
    monkeypatch.syspath_prepend(str(_site(tmp_path, with_entry_point=with_entry_point)))
    monkeypatch.setattr(registry, "_plugins_loaded", False)  # load them again, from this path
    monkeypatch.setattr(BACKBONES, "_entries", dict(BACKBONES._entries))  # restored after
    monkeypatch.delitem(sys.modules, "ttczoo_tinynet", raising=False)


@pytest.fixture
def plugin(monkeypatch, tmp_path):
    _visible(monkeypatch, tmp_path, with_entry_point=True)
    yield
    sys.modules.pop("ttczoo_tinynet", None)


@pytest.fixture
def no_entry_point(monkeypatch, tmp_path):
    _visible(monkeypatch, tmp_path, with_entry_point=False)
    yield
    sys.modules.pop("ttczoo_tinynet", None)


def _fit_tinynet(recordings: Path, ckpt_dir: Path, backbone: str = "tinynet") -> list[str]:
    """The README's call, on tiny recordings: the quickstart config with another backbone."""
    return [
        "fit",
        "--config",
        str(QUICKSTART),
        "--model.init_weights",
        "null",  # the quickstart's zoo weights fit its own backbone only
        "--model.backbone",
        backbone,
        "--model.backbone_args",
        "{image_size: 16, width: 8}",
        "--model.head_args",
        "{hidden_features: 8}",
        "--model.num_frames",
        "3",
        "--data.source",
        "Recordings",
        "--data.source.path",
        str(recordings),
        "--data.batch_size",
        "4",
        "--data.num_workers",
        "0",
        "--trainer.max_steps",
        "1",
        "--trainer.limit_val_batches",
        "1",
        "--trainer.accelerator",
        "cpu",
        "--trainer.logger",
        "false",
        "--trainer.enable_progress_bar",
        "false",
        "--trainer.enable_model_summary",
        "false",
        "--checkpoint.dirpath",
        str(ckpt_dir),
        "--test_after_fit",
        "false",
    ]


def _check_checkpoint(ckpt_dir: Path) -> None:
    checkpoint = torch.load(ckpt_dir / "last.ckpt", map_location="cpu", weights_only=True)
    assert checkpoint["global_step"] == 1
    hparams = checkpoint["hyper_parameters"]
    assert hparams["backbone"] == "tinynet"
    assert hparams["backbone_args"] == {"image_size": 16, "width": 8}
    keys = checkpoint["state_dict"]
    assert keys["net.backbone.layers.2.weight"].shape == (8, 4, 3, 3)  # width 8 from the CLI


def test_the_example_declares_the_entry_point_the_test_installs():
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((PLUGIN_SOURCE / "pyproject.toml").read_text())["project"]
    assert project["entry-points"]["ttczoo.plugins"] == {"tinynet": "ttczoo_tinynet"}


def test_the_example_uses_only_the_public_models_api():
    tree = ast.parse((PLUGIN_SOURCE / "ttczoo_tinynet" / "__init__.py").read_text())
    modules = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert {m for m in modules if m and m.startswith("ttczoo")} == {"ttczoo.models"}


def test_plugin_backbone_registers_and_trains_through_the_cli(plugin, tiny_recordings, tmp_path):
    assert "tinynet" in BACKBONES.names()
    assert BACKBONES.accepted_kwargs("tinynet") == ["image_size", "width"]
    net = BACKBONES.build("tinynet", image_size=16, width=8)
    assert net.input_spec.image_size == (16, 16)  # set through backbone_args, nothing wired
    ckpt_dir = tmp_path / "checkpoints"
    main(_fit_tinynet(tiny_recordings, ckpt_dir))
    _check_checkpoint(ckpt_dir)


def test_unknown_name_lists_the_plugin_among_the_choices(plugin, tmp_path, capsys):
    never = tmp_path / "never_created"
    with pytest.raises(SystemExit):
        main(_fit_tinynet(never, tmp_path / "ckpt", backbone="tinynett"))
    err = capsys.readouterr().err
    assert "unknown backbone 'tinynett'" in err and "did you mean 'tinynet'" in err
    choices = err.split("Registered backbones:", 1)[1].split(".", 1)[0]
    assert "tinynet" in [c.strip() for c in choices.split(",")]
    assert not never.exists() and not (tmp_path / "ckpt").exists()


def test_without_the_entry_point_the_importable_package_is_not_registered(
    no_entry_point, tmp_path, capsys
):
    assert "tinynet" not in BACKBONES
    with pytest.raises(SystemExit):
        main(_fit_tinynet(tmp_path / "never_created", tmp_path / "ckpt"))
    assert "unknown backbone 'tinynet'" in capsys.readouterr().err
    assert "ttczoo_tinynet" not in sys.modules  # importable, but nobody imported it


def _python(code_or_args: list[str], *, cwd: Path, site: Path | None = None):
    env = dict(os.environ)
    path = [str(site) if site else "", str(PLUGIN_SOURCE) if site else "", env.get("PYTHONPATH")]
    env.update(
        PYTHONPATH=os.pathsep.join(p for p in path if p),
        OMP_NUM_THREADS="1",
        WANDB_MODE="disabled",
        PYTHONWARNINGS="ignore",
    )
    return subprocess.run(
        [sys.executable, *code_or_args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_ttczoo_declares_the_zoo_as_a_plugin():
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["entry-points"]["ttczoo.plugins"]["zoo"] == "ttczoo.zoo"


def test_the_zoo_weights_source_comes_in_through_the_entry_point(tmp_path):
    """A fresh interpreter that never imports ttczoo.zoo: the first look-up loads it."""
    code = (
        "import sys\n"
        "from ttczoo.models.weights import WEIGHT_SOURCES\n"
        "assert 'ttczoo.zoo' not in sys.modules, 'imported before the look-up'\n"
        "names = WEIGHT_SOURCES.names()\n"
        "assert 'ttczoo.zoo' in sys.modules\n"
        "print(names)\n"
    )
    done = _python(["-c", code], cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-4000:]
    assert "'zoo'" in done.stdout.strip().splitlines()[-1]


@pytest.mark.slow
def test_plugin_backbone_trains_through_python_m_ttczoo_in_a_fresh_interpreter(tmp_path):
    """What a user runs after ``pip install``: the entry point found at startup, no resets."""
    recordings = write_tiny_recordings(tmp_path / "recordings")
    ckpt_dir = tmp_path / "checkpoints"
    site = _site(tmp_path, with_entry_point=True)
    done = _python(["-m", "ttczoo", *_fit_tinynet(recordings, ckpt_dir)], cwd=tmp_path, site=site)
    assert done.returncode == 0, done.stderr[-4000:]
    _check_checkpoint(ckpt_dir)
