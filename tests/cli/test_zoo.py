"""``python -m ttczoo zoo ...`` (ttczoo/cli/zoo.py): list, show, config, get, verify, add, import,
table; and the training CLI reading an entry as a config (``--config zoo:NAME``).

The zoo tools parse with jsonargparse: options are spelled with underscores and booleans take a
value (``--no_progress true``); a problem a user can act on exits with ``error: ...``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

import ttczoo.zoo
from tests.models.helpers import assert_payload_runs, malicious_file
from tests.zoo.helpers import (
    FORMAT1_DIR,
    FORMAT1_NAME,
    FORMAT2_DIR,
    REPO_ZOO,
    cli_error,
    flip_byte,
    format1_state,
    multistream_state,
    tiny_run,
    write_safetensors_bytes,
    write_tiny_entry,
)
from ttczoo.cli import main as ttczoo_main
from ttczoo.cli.errors import UserError
from ttczoo.cli.zoo import main
from ttczoo.zoo.core import cached_file
from ttczoo.zoo.manifest import write_manifest
from ttczoo.zoo.store import sha256_file
from ttczoo.zoo.table import ZOO_TABLE_BEGIN, ZOO_TABLE_END, markdown_table

MS = "msvgg16_concat6.nearcollision"
VOC = "vgg16_voc.nearcollision"


@pytest.fixture(autouse=True)
def _repo_zoo(tmp_path, monkeypatch) -> None:
    """The repo's zoo folder, online, whatever the caller's environment says; the test's own
    working directory (the training CLI makes ``runs/`` there)."""
    monkeypatch.delenv("TTCZOO_ZOO_DIR", raising=False)
    monkeypatch.delenv("TTCZOO_OFFLINE", raising=False)
    monkeypatch.chdir(tmp_path)


@pytest.fixture
def zoo(tmp_path, monkeypatch) -> Path:
    """An empty zoo folder of the test's own."""
    folder = tmp_path / "zoo"
    folder.mkdir()
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(folder))
    return folder


# --- the command itself ---------------------------------------------------------------------


def test_no_command_prints_the_commands_and_exits_2(capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main([])
    assert exit_info.value.code == 2  # a usage error, as for the other tools; --help exits 0
    out = capsys.readouterr().out
    assert out.startswith("usage: python -m ttczoo zoo COMMAND")
    for command in ("list", "show", "config", "get", "verify", "add", "import", "table"):
        assert f"\nzoo {command}" in out


def test_an_unknown_command_is_an_error(capsys) -> None:
    err = cli_error(capsys, ["zoo", "lsit"], code=2)
    assert err.startswith("error: unknown zoo command 'lsit'; did you mean list?\n  hint: ")


def test_help_prints_the_commands_and_exits_0(capsys) -> None:
    main(["--help"])
    assert capsys.readouterr().out.startswith("usage: python -m ttczoo zoo COMMAND")


@pytest.mark.parametrize("command", ["calibrate", "add"])
def test_an_unknown_benchmark_is_a_usage_error_before_anything_is_read(command, capsys) -> None:
    target = "resnet8_concat6_gaussian.synth" if command == "calibrate" else "missing.ckpt"
    argv = ["zoo", command, target, "--benchmark", "nosuch"]
    if command == "add":
        argv += ["--name", "a.b", "--description", "x"]
    err = cli_error(capsys, argv, code=2, says=r"^error: --benchmark nosuch: unknown benchmark")
    assert "(known: ttc-synth)" in err


def test_import_dronet_is_gone(tmp_path, capsys) -> None:
    """DroNet's entry is shipped (zoo/dronet.yaml): there is no importer for it any more."""
    err = cli_error(capsys, ["zoo", "import", "dronet", str(tmp_path / "model_weights.h5")], code=2)
    assert "dronet" in err and "--help" in err


def test_python_m_ttczoo_zoo(capsys) -> None:
    ttczoo_main(["zoo", "get", "dronet", "--no_progress", "true"])
    out = capsys.readouterr().out
    assert out.strip() == f"dronet: {REPO_ZOO / 'dronet.safetensors'} (sha256 verified)"


def test_list_into_a_closed_pipe_is_quiet() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "ttczoo", "zoo", "list"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=REPO_ZOO.parent,
    )
    proc.stdout.close()  # the reader is gone before the table is written (`zoo list | head -0`)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0, err
    assert "BrokenPipe" not in err and "Traceback" not in err, err


# --- list, show, config ---------------------------------------------------------------------


def test_list(capsys) -> None:
    main(["list"])
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:3] == ["entry", "kind", "frames"]
    rows = {line.split()[0]: line for line in out[2:]}
    assert sorted(rows) == ttczoo.zoo.list()
    assert "shipped" in rows["dronet"] and "320,930" in rows["dronet"]
    assert "import" in rows[MS] and " 6 " in rows[MS]
    assert "0.800" in rows["resnet8_concat6.synth"]


def test_list_skips_a_broken_manifest_and_verify_does_not(tmp_path, monkeypatch, capsys) -> None:
    write_tiny_entry(tmp_path, "x.tiny", seed=1)
    (tmp_path / "y.broken.yaml").write_text("name: y.broken\n")
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(tmp_path))
    main(["list"])  # lists the rest, one line on stderr
    out, err = capsys.readouterr()
    assert "x.tiny" in out and "y.broken" not in out
    assert err.strip().startswith("warning: skipped manifest") and "y.broken.yaml" in err
    cli_error(
        capsys, ["zoo", "verify"], says=r"^error: manifest .*y\.broken\.yaml.*: missing field"
    )
    cli_error(capsys, ["zoo", "table"], says=r"^error: manifest .*y\.broken\.yaml")


def test_show(capsys) -> None:
    main(["show", "dronet"])
    out = capsys.readouterr().out
    assert out.startswith(f"# {REPO_ZOO / 'dronet.yaml'}\n")
    assert yaml.safe_load(out.split("\nfile: ")[0]) == ttczoo.zoo.info("dronet").data
    assert f"file: {REPO_ZOO / 'dronet.safetensors'} (sha256 verified)" in out
    assert "read from format" not in out


def test_show_metrics_buckets(zoo, capsys) -> None:
    metrics = {
        "benchmark": "ttc-synth",
        "split": "test",
        "samples": 40,
        "mae_s": 0.75,
        "buckets": {"0-1": {"mae_s": 0.5, "samples": 30}, "1-2": {"mae_s": None, "samples": 0}},
    }
    write_tiny_entry(zoo, "x.tiny", metrics=metrics)
    main(["show", "x.tiny"])
    out = capsys.readouterr().out
    assert "test MAE by horizon bucket (ttc-synth, 40 windows)" in out
    lines = out.splitlines()
    assert lines[-3].split() == ["0-1", "30", "0.500"]
    assert lines[-2].split() == ["1-2", "0", "-"]
    assert lines[-1].split() == ["all", "40", "0.750"]


def test_show_prints_a_null_metric_as_a_dash(zoo, capsys) -> None:
    metrics = {"benchmark": "b@1", "split": "test", "samples": 4, "mae_s": None, "std_s": None}
    metrics["buckets"] = {"0-1": {"mae_s": None, "samples": 4}}
    write_tiny_entry(zoo, "x.tiny", metrics=metrics)
    main(["show", "x.tiny"])
    assert capsys.readouterr().out.rstrip().splitlines()[-1].split() == ["all", "4", "-"]


def test_show_import_entry_says_how(capsys) -> None:
    main(["show", VOC])
    out = capsys.readouterr().out
    assert "file: not available locally" in out and "zoo import nearcollision" in out


def test_show_a_format1_entry_in_the_current_format(monkeypatch, capsys) -> None:
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(FORMAT1_DIR))
    write_safetensors_bytes(format1_state(), cached_file(ttczoo.zoo.info(FORMAT1_NAME)))
    main(["show", FORMAT1_NAME])
    out = capsys.readouterr().out
    assert "read from format 1, shown in the current format" in out
    assert f"format_version: {ttczoo.zoo.FORMAT_VERSION}" in out and "sha256 verified" in out


def test_show_a_format2_entry_in_the_current_format(monkeypatch, capsys) -> None:
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(FORMAT2_DIR))
    main(["show", "resnet8_concat6.synth"])
    out = capsys.readouterr().out
    assert "read from format 2, shown in the current format" in out
    shown = yaml.safe_load(out.split("\nfile: ")[0])
    assert shown == ttczoo.zoo.manifests()["resnet8_concat6.synth"].data
    assert shown["model"]["backbone_args"] == {"in_channels": 3, "image_size": 64}
    assert "file: not available locally" in out  # the fixture folder holds no weights


def test_config_prints_the_entry_as_a_config(capsys) -> None:
    main(["config", "resnet8_concat6.synth"])
    out = capsys.readouterr().out
    assert out == ttczoo.zoo.entry_config_yaml("resnet8_concat6.synth")
    assert out.startswith("# zoo entry resnet8_concat6.synth: ")
    assert yaml.safe_load(out) == ttczoo.zoo.entry_config("resnet8_concat6.synth")


def test_config_of_what_is_no_ttcnet(capsys) -> None:
    cli_error(
        capsys,
        ["zoo", "config", "dronet"],
        says=r"^error: zoo entry 'dronet' holds a dronet, not a whole",
    )
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize("command", ["get", "show", "config"])
def test_an_unknown_name_lists_close_matches(command, capsys) -> None:
    cli_error(
        capsys,
        ["zoo", command, "dronet2"],
        says=r"^error: unknown zoo entry 'dronet2'; did you mean dronet",
    )


# --- get, verify ----------------------------------------------------------------------------


def test_get(capsys) -> None:
    main(["get", "dronet", "--no_progress", "true"])
    out = capsys.readouterr().out
    assert out.strip() == f"dronet: {REPO_ZOO / 'dronet.safetensors'} (sha256 verified)"


def test_get_a_url_entry_into_the_cache(zoo, tmp_path, capsys) -> None:
    write_tiny_entry(zoo, "x.tiny", url_source=tmp_path / "published" / "x.safetensors")
    main(["get", "x.tiny", "--no_progress", "true"])
    target = cached_file(ttczoo.zoo.info("x.tiny"))
    assert capsys.readouterr().out.strip() == f"x.tiny: {target} (sha256 verified)"
    assert target.is_file()


def test_get_offline_says_what_to_do(zoo, monkeypatch, capsys) -> None:
    data, _ = write_tiny_entry(zoo, "x.tiny")
    (zoo / "x.tiny.safetensors").unlink()
    del data["file"]["path"]
    data["file"]["url"] = "https://example.invalid/models/x.tiny.safetensors"
    write_manifest(data, zoo / "x.tiny.yaml")
    monkeypatch.setenv("TTCZOO_OFFLINE", "1")
    cli_error(
        capsys,
        ["zoo", "get", "x.tiny", "--no_progress", "true"],
        says=r"^error: zoo entry x.tiny .*TTCZOO_OFFLINE",
    )


def test_get_an_import_entry_says_how(capsys) -> None:
    cli_error(
        capsys, ["zoo", "get", VOC], says=rf"^error: .*zoo import nearcollision FILE --name {VOC}"
    )


def test_verify_all_ok_prints_every_entry(capsys) -> None:
    main(["verify"])
    out = capsys.readouterr().out.splitlines()
    assert len(out) == len(ttczoo.zoo.list())
    dronet = next(line for line in out if line.startswith("dronet "))
    assert " ok " in dronet and str(REPO_ZOO / "dronet.safetensors") in dronet
    assert any(line.startswith(f"{VOC} ") and "missing" in line for line in out)


def test_verify_fails_on_a_bad_file(zoo, capsys) -> None:
    for path in REPO_ZOO.iterdir():
        shutil.copy2(path, zoo / path.name)
    flip_byte(zoo / "dronet.safetensors")
    with pytest.raises(UserError, match=r"^1 file\(s\) failed verification") as err:
        main(["verify"])
    assert err.value.code == 1
    out = capsys.readouterr().out
    assert any(line.startswith("dronet ") and "BAD: " in line for line in out.splitlines())
    assert (zoo / "dronet.safetensors").is_file()  # a shipped file is never deleted


# --- table ----------------------------------------------------------------------------------


def test_table_write_and_check(tmp_path, capsys) -> None:
    readme = tmp_path / "README.md"
    readme.write_text(f"# X\n{ZOO_TABLE_BEGIN}\nstale\n{ZOO_TABLE_END}\n")
    cli_error(
        capsys,
        ["zoo", "table", "--check", str(readme)],
        says=r"^error: .*the zoo table is out of date\n  hint: python -m ttczoo zoo table --write",
    )
    main(["table", "--write", str(readme)])
    assert f"{readme}: zoo table updated" in capsys.readouterr().out
    assert markdown_table(ttczoo.zoo.manifests()) in readme.read_text()
    main(["table", "--check", str(readme)])
    assert f"{readme}: zoo table up to date" in capsys.readouterr().out
    main(["table"])
    assert capsys.readouterr().out.strip() == markdown_table(ttczoo.zoo.manifests())
    cli_error(
        capsys,
        ["zoo", "table", "--write", str(readme), "--check", str(readme)],
        says=r"^error: give --write or --check, not both",
    )
    readme.write_text("no markers\n")
    cli_error(
        capsys, ["zoo", "table", "--check", str(readme)], says=r"^error: .*no zoo table markers"
    )
    cli_error(
        capsys,
        ["zoo", "table", "--write", str(tmp_path / "missing.md")],
        says=r"^error: .*No such file",
    )


# --- add ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The tiny run on tiny recordings (trained once per session, shared with test_publish)."""
    return tiny_run(tmp_path_factory, "recordings")


def test_add_prints_the_metrics(run, tmp_path, capsys) -> None:
    zoo_dir = tmp_path / "myzoo"
    args = ["add", str(run.ckpt), "--name", "resnet8_concat3.cli", "--description", "from the CLI"]
    main([*args, "--zoo_dir", str(zoo_dir), "--no_progress", "true"])
    out = capsys.readouterr().out
    manifest_path = zoo_dir / "resnet8_concat3.cli.yaml"
    data = yaml.safe_load(manifest_path.read_text())
    wrote = f"wrote {manifest_path} and {zoo_dir / 'resnet8_concat3.cli.safetensors'}"
    assert wrote in out.splitlines()
    m = data["metrics"]
    assert f"test MAE {m['mae_s']:.4f} ± {m['std_s']:.4f} s on {m['benchmark']}" in out
    assert f"({m['samples']} windows)" in out
    assert data["format_version"] == ttczoo.zoo.FORMAT_VERSION
    assert data["licence"] == "CC-BY-4.0" and data["description"] == "from the CLI"
    # An entry of that name is replaced only when asked to.
    cli_error(
        capsys,
        ["zoo", *args, "--zoo_dir", str(zoo_dir), "--no_progress", "true"],
        says=r"^error: .*resnet8_concat3.cli.yaml exists",
    )
    again = [*args[:-1], "replaced", "--zoo_dir", str(zoo_dir), "--no_progress", "true"]
    main([*again, "--overwrite", "true"])
    replaced = yaml.safe_load(manifest_path.read_text())
    assert replaced["description"] == "replaced" and replaced["metrics"] == data["metrics"]


def test_add_refuses_a_name_without_a_tag(run, tmp_path, capsys) -> None:
    argv = ["zoo", "add", str(run.ckpt), "--name", "noseparator", "--description", "x"]
    cli_error(capsys, argv, says=r"^error: zoo entry name 'noseparator' must look like")
    argv = ["zoo", "add", str(tmp_path / "nope.ckpt"), "--name", "a.b", "--description", "x"]
    cli_error(capsys, argv, says=r"^error: checkpoint .*nope.ckpt: no such file")
    argv = ["zoo", "add", str(tmp_path), "--name", "a.b", "--description", "x"]
    cli_error(capsys, argv, says=r"^error: checkpoint .*: is a folder, not a checkpoint file")


def _truncated_checkpoint(run, path: Path) -> Path:
    data = run.ckpt.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def _weights_file(run, path: Path) -> Path:
    from ttczoo.models.weights import write_weights

    return write_weights({"w": torch.zeros(2)}, path.with_suffix(".safetensors"))


@pytest.mark.parametrize(
    ("make", "says"),
    [
        (_truncated_checkpoint, "not a readable ttczoo checkpoint: truncated: its zip archive"),
        (_weights_file, "is a safetensors weights file .*not a training checkpoint"),
    ],
    ids=["truncated", "safetensors"],
)
def test_add_names_a_file_that_is_no_checkpoint(run, tmp_path, capsys, make, says) -> None:
    """Said before any data is read or anything written: exit 1, the file named."""
    path = make(run, tmp_path / "run.ckpt")
    zoo_dir = tmp_path / "zoo"
    argv = ["zoo", "add", str(path), "--name", "a.b", "--description", "x"]
    cli_error(capsys, [*argv, "--zoo_dir", str(zoo_dir)], says=f"^error: {path}:? {says}")
    assert not zoo_dir.exists()


def test_add_refuses_a_checkpoint_that_would_run_code(tmp_path, capsys) -> None:
    assert_payload_runs(tmp_path, checkpoint=True)
    marker = tmp_path / "ran.marker"
    evil = malicious_file(tmp_path / "evil.ckpt", marker, checkpoint=True)
    err = cli_error(capsys, ["zoo", "add", str(evil), "--name", "a.b", "--description", "x"])
    assert err.startswith(f"error: {evil}: refused: it holds a Python object (exec) that would")
    assert not marker.exists()


# The real `zoo add` in a child process whose test run never ends (it waits to be killed).
_ADD_THAT_HANGS = """
import sys, time
import ttczoo.publish
from ttczoo.cli import main

def hang(*args, **kwargs):
    print("staged", flush=True)
    time.sleep(600)

ttczoo.publish.fit_on_validation = hang
main(["zoo", "add", *sys.argv[1:]])
"""


def test_add_killed_midway_leaves_nothing_that_looks_published(run, tmp_path, monkeypatch):
    """``kill -9`` while the staged weights are being tested: the zoo lists no such entry and
    holds no file of its name, only a hidden staged one, which the next ``add`` removes."""
    zoo_dir = tmp_path / "zoo"
    args = [str(run.ckpt), "--name", "x.killed", "--description", "x", "--zoo_dir", str(zoo_dir)]
    child = subprocess.Popen(
        [sys.executable, "-c", _ADD_THAT_HANGS, *args, "--no_progress", "true"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "TTCZOO_HOME": str(run.home)},
        cwd=tmp_path,
        text=True,
    )
    try:
        assert child.stdout.readline() == "staged\n"
    finally:
        child.kill()
        child.wait(timeout=60)
    left = sorted(p.name for p in zoo_dir.iterdir())
    assert len(left) == 1 and left[0].startswith(".x.killed.safetensors.") and "staged" in left[0]
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(zoo_dir))
    assert ttczoo.zoo.list() == []
    monkeypatch.setenv("TTCZOO_HOME", str(run.home))
    main(["add", *args, "--no_progress", "true"])
    assert sorted(p.name for p in zoo_dir.iterdir()) == ["x.killed.safetensors", "x.killed.yaml"]


def test_add_without_its_arguments_is_a_usage_error(capsys) -> None:
    err = cli_error(capsys, ["zoo", "add"], code=2)
    assert err == (
        "error: python -m ttczoo zoo add: the following arguments are required: checkpoint, "
        "name, description\n  hint: python -m ttczoo zoo add --help lists the options\n"
    )


def test_a_damaged_zoo_file_is_one_message(zoo, capsys) -> None:
    """A file that fails its hash or size names the entry, the file and both values; one that
    passes its hash but is no safetensors file (published broken) fails when loaded."""
    write_tiny_entry(zoo, "x.tiny")
    weights = zoo / "x.tiny.safetensors"
    good = weights.read_bytes()
    flip_byte(weights)
    err = cli_error(capsys, ["zoo", "get", "x.tiny", "--no_progress", "true"])
    assert err.startswith(f"error: zoo entry x.tiny: {weights} is not the published file ")
    assert "(expected sha256 " in err and "; delete it and fetch it again" in err
    weights.write_bytes(good[: len(good) // 2])
    err = cli_error(capsys, ["zoo", "get", "x.tiny", "--no_progress", "true"])
    assert f"(expected {len(good)} bytes, found {len(good) // 2} bytes)" in err
    data, _ = write_tiny_entry(zoo, "x.tiny")  # published cut off: its hash is the cut file's
    weights.write_bytes(good[: len(good) // 2])
    data["file"].update(sha256=sha256_file(weights), size=weights.stat().st_size)
    write_manifest(data, zoo / "x.tiny.yaml")
    err = cli_error(capsys, ["export", "zoo:x.tiny", "--out", str(zoo.parent / "out")])
    assert err.startswith(f"error: zoo:x.tiny: zoo entry 'x.tiny': {weights} is not a valid ")
    assert not (zoo.parent / "out").exists()


# --- import ---------------------------------------------------------------------------------


def test_import_nearcollision(tmp_path, capsys) -> None:
    source = tmp_path / "NearCollision_6frames.pth"
    torch.save(multistream_state(), source)
    main(["import", "nearcollision", str(source), "--mean", "3.1"])
    out = capsys.readouterr().out
    assert f"imported {source} as {MS}: {cached_file(ttczoo.zoo.info(MS))}" in out
    assert f"ttczoo.zoo.load('{MS}')" in out and f"--config zoo:{MS}" in out
    main(["show", MS])
    out = capsys.readouterr().out
    assert f"imported from {source}" in out and "(sha256 verified)" in out
    # The weights' mean is not the manifest's 2.98: show says which one loading uses.
    assert "with --mean 3.1: the weights' target mean is 3.1 s, not the manifest's 2.98 s" in out


def test_import_refuses_files_that_are_no_state_dict(tmp_path, capsys) -> None:
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"this is not a torch file")
    cli_error(
        capsys,
        ["zoo", "import", "nearcollision", str(garbage)],
        says=rf"^error: {garbage}: cannot be read as ",
    )
    other = tmp_path / "other.pth"
    torch.save({"encoder.weight": torch.zeros(2, 2)}, other)
    cli_error(
        capsys,
        ["zoo", "import", "nearcollision", str(other)],
        says=r"^error: .*neither of the paper's layouts",
    )
    cli_error(
        capsys,
        ["zoo", "import", "nearcollision", str(tmp_path / "nope.pth")],
        says=r"^error: file to import not found",
    )


# --- the training CLI reads an entry as a config (--config zoo:NAME) -------------------------


def _print_config(args: list[str], capsys) -> dict:
    from ttczoo.cli.train import run_training

    with pytest.raises(SystemExit) as exit_info:
        run_training(["test", *args, "--print_config"])
    assert exit_info.value.code in (0, None)
    return yaml.safe_load(capsys.readouterr().out)


def test_config_zoo_name_is_zoo_config_saved_to_a_file(tmp_path, capsys) -> None:
    name = "resnet8_concat6_gaussian.synth"
    main(["config", name])
    (tmp_path / "entry.yaml").write_text(capsys.readouterr().out)
    from_zoo = _print_config(["--config", f"zoo:{name}"], capsys)
    from_file = _print_config(["--config", str(tmp_path / "entry.yaml")], capsys)
    assert from_zoo == from_file
    entry = ttczoo.zoo.entry_config(name)["model"]
    assert {k: from_zoo["model"][k] for k in entry} == entry


def test_later_configs_and_overrides_win_over_the_entry(tmp_path, capsys) -> None:
    name = "resnet8_concat6.synth"
    later = tmp_path / "later.yaml"
    later.write_text("model:\n  horizon_s: 5.0\n")
    head = "{hidden_features: 256, dropout: 0.1}"
    config = _print_config(
        ["--config", f"zoo:{name}", "--config", str(later), "--model.head_args", head], capsys
    )
    model = config["model"]
    assert model["horizon_s"] == 5.0 and model["head_args"] == {
        "hidden_features": 256,
        "dropout": 0.1,
    }
    assert model["init_weights"] == f"zoo:{name}" and model["num_frames"] == 6
    assert model["backbone_args"] == {"in_channels": 3, "image_size": 64}


def test_an_override_the_weights_do_not_fit_fails_before_any_data(tmp_path, monkeypatch, capsys):
    """6 frames -> 4: the concat head is narrower; the check builds on the meta device and fails
    before the default data (a synthetic world of 24 recordings) is generated."""
    home = tmp_path / "home"
    monkeypatch.setenv("TTCZOO_HOME", str(home))
    with pytest.raises(SystemExit) as exit_info:
        ttczoo_main(["fit", "--config", "zoo:resnet8_concat6.synth", "--model.num_frames", "4"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert (
        "error: zoo:resnet8_concat6.synth does not fit this TTCNet: shape mismatch: "
        "'head.layers.1.weight': file (256, 384), this TTCNet (256, 256)"
    ) in err
    assert "Traceback" not in err
    assert not home.exists() and list(tmp_path.iterdir()) == []  # no world, no run folder


def test_config_zoo_of_what_is_no_ttcnet() -> None:
    with pytest.raises(SystemExit, match=r"^error: zoo entry 'dronet' holds a dronet.*zoo:dronet"):
        ttczoo_main(["test", "--config", "zoo:dronet"])
