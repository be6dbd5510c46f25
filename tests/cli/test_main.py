"""``python -m ttczoo COMMAND`` (ttczoo/cli/__init__.py): the dispatcher and what it imports."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys

import pytest

from ttczoo.cli import TOOL_COMMANDS, TRAINING_COMMANDS, USAGE, main


@pytest.mark.parametrize("argv", [[], ["-h"], ["--help"]], ids=["none", "-h", "--help"])
def test_no_command_prints_the_usage_listing_every_command(argv, capsys):
    main(argv)
    out = capsys.readouterr().out
    assert out.strip() == USAGE
    for command in (*TRAINING_COMMANDS, *TOOL_COMMANDS):
        assert f"\n  {command} " in out, command


def test_tools_start_without_the_training_stack():
    """The tools must not pay for importing Lightning (seconds, ~800 MiB); annotate not even
    for torch. A fresh interpreter, since this process has imported everything already."""
    code = (
        "import json, sys\n"
        "from ttczoo.cli import main\n"
        "loaded = {}\n"
        "for command in ('annotate', 'convert', 'zoo'):\n"
        "    try:\n"
        "        main([command, '--help'])\n"
        "    except SystemExit:\n"
        "        pass\n"
        "    loaded[command] = sorted(m for m in ('lightning', 'torch') if m in sys.modules)\n"
        "print(json.dumps(loaded))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    loaded = json.loads(done.stdout.strip().splitlines()[-1])
    assert loaded["annotate"] == []  # checked first: nothing of torch
    assert "lightning" not in loaded["convert"] and "lightning" not in loaded["zoo"], loaded


@pytest.mark.parametrize("command", sorted(TOOL_COMMANDS))
def test_a_tool_gets_the_arguments_after_its_name(command, monkeypatch):
    module = importlib.import_module(TOOL_COMMANDS[command])
    calls = []
    monkeypatch.setattr(module, "main", calls.append)
    main([command, "--config", "x.yaml", "--data.window_step", "2"])
    assert calls == [["--config", "x.yaml", "--data.window_step", "2"]]


@pytest.mark.parametrize("command", TRAINING_COMMANDS)
def test_a_training_command_goes_to_the_lightning_cli_whole(command, monkeypatch):
    import ttczoo.cli.train

    calls = []
    monkeypatch.setattr(ttczoo.cli.train, "run_training", calls.append)
    main([command, "--config", "zoo:x"])
    assert calls == [[command, "--config", "zoo:x"]]


def test_argv_none_reads_the_command_line(monkeypatch):
    """``python -m ttczoo ...``: run_training gets None, so LightningCLI reads sys.argv itself."""
    import ttczoo.cli.train

    calls = []
    monkeypatch.setattr(ttczoo.cli.train, "run_training", calls.append)
    monkeypatch.setattr(sys, "argv", ["ttczoo", "fit", "--print_config"])
    main()
    assert calls == [None]
