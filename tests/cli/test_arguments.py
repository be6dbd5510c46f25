"""The command lines' shared checks (ttczoo/cli/arguments.py): one-line parse errors, values in
range, output paths that can be written (nothing created by the check), YAML configs."""

from __future__ import annotations

from pathlib import Path

import pytest

from ttczoo.cli.arguments import (
    CommandParser,
    fraction,
    non_negative_float,
    output_file,
    output_folder,
    positive_float,
    positive_int,
    yaml_config,
)
from ttczoo.cli.errors import USAGE, UserError


def test_a_parse_error_is_one_usage_error_naming_the_option():
    parser = CommandParser(prog="python -m ttczoo tool")
    parser.add_argument("--fps", type=positive_float)
    parser.add_argument("--share", type=fraction)
    for args, says in (
        (["--fps", "0"], "argument --fps: must be positive, got 0"),
        (["--fps", "x"], "argument --fps: expected a number, got 'x'"),
        (["--share", "1.5"], "argument --share: must be in [0, 1], got 1.5"),
        (["--nope"], "unrecognized arguments: --nope"),
    ):
        with pytest.raises(UserError) as e:
            parser.parse_args(args)
        assert e.value.code == USAGE and e.value.message.startswith("python -m ttczoo tool: ")
        assert says in e.value.message and "--help" in e.value.hint


def test_numbers_in_range():
    assert positive_int("3") == 3 and non_negative_float("0") == 0.0 and fraction("1") == 1.0
    for check, text in ((positive_int, "0"), (positive_int, "2.5"), (non_negative_float, "-1")):
        with pytest.raises(Exception, match="must be|expected"):
            check(text)


def test_output_paths_are_checked_and_nothing_is_made(tmp_path):
    (tmp_path / "file").write_text("x")
    assert output_file("--out", tmp_path / "new" / "deep" / "x.csv") == tmp_path / "new/deep/x.csv"
    assert output_folder("--out", tmp_path / "new" / "run") == tmp_path / "new" / "run"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # no folder, no probe left
    # an existing file is judged by its own permission, not its folder's (/dev/null, a log)
    assert output_file("--csv", "/dev/null") == Path("/dev/null")
    assert output_file("--csv", tmp_path / "file") == tmp_path / "file"
    for check, path, says in (
        (output_file, tmp_path, "is a folder; give a file name"),
        (output_file, tmp_path / "file" / "x.csv", f"{tmp_path / 'file'} is a file, not a"),
        (output_folder, tmp_path / "file", "is a file, not a folder"),
        (output_folder, "/proc/x", "cannot write in /proc"),
    ):
        with pytest.raises(UserError) as e:
            check("--out", path)
        assert e.value.message.startswith(f"--out {path}: ") and says in e.value.message
        assert e.value.code == USAGE


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("hello\n", "not a YAML mapping of options (it reads as a str: 'hello')"),
        ("- a\n- b\n", "not a YAML mapping of options (it reads as a list"),
        ("", "empty (a YAML mapping of options expected)"),
        ("model: {a: [1\n", "not valid YAML: "),
    ],
)
def test_a_config_must_be_a_yaml_mapping(tmp_path, text, says):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(UserError, match="^--config " + str(path) + ": ") as e:
        yaml_config(str(path))
    assert says in e.value.message
    path.write_text("model: {num_frames: 3}\n")
    assert yaml_config(str(path)) == {"model": {"num_frames": 3}}
