"""``python -m ttczoo COMMAND``: the training CLI or a tool, importing only what the command runs.

The tools (``annotate``, ``convert``, ``zoo``) start without importing Lightning or the
training stack (``annotate`` needs ~80 MiB and well under a second instead of ~900 MiB and 6 s);
``fit``, ``validate``, ``test`` and ``predict`` go to :func:`ttczoo.cli.train.run_training`.
"""

from __future__ import annotations

import importlib
import sys

__all__ = ["DEFAULT_SOURCE", "MODEL_TO_DATA", "TOOL_COMMANDS", "TRAINING_COMMANDS", "USAGE", "main"]

TRAINING_COMMANDS = ("fit", "validate", "test", "predict")
# Non-training subcommands: name -> module with main(argv).
TOOL_COMMANDS = {
    "data": "ttczoo.cli.data",
    "baseline": "ttczoo.cli.baseline",
    "convert": "ttczoo.cli.convert",
    "annotate": "ttczoo.cli.annotate",
    "zoo": "ttczoo.cli.zoo",
    "stream": "ttczoo.cli.stream",
    "export": "ttczoo.cli.export",
    "sweep": "ttczoo.cli.sweep",
    "report": "ttczoo.cli.report",
}
#: Model arguments the data follows: the model owns its input (``fit`` links them).
MODEL_TO_DATA = ("num_frames", "horizon_s")
#: The data source when a config names none: the embedded synthetic world.
DEFAULT_SOURCE = {"class_path": "ttczoo.world.SyntheticWorld"}

USAGE = """usage: python -m ttczoo COMMAND [options]   (COMMAND --help for its options)

training (LightningCLI, --config configs/X.yaml):
  fit        train a model, checkpoint the best on val/mae (--test_after_fit true to test it)
  validate   score a checkpoint on the validation split
  test       score a checkpoint on the test split; prints MAE by horizon bucket
  predict    write predictions.csv for every window of a split
  (--config zoo:NAME starts from a zoo entry: fine-tune it with fit, or evaluate it, e.g.
   python -m ttczoo test --config zoo:resnet8_concat6.synth --data.source Benchmark)
tools:
  data       splits, windows and the target histogram of a config's data
  baseline   the paper's baselines (constant, tracking + constant velocity) on a config's data
  annotate   raw .mat recordings + person boxes (or a detector) + LIDAR -> ttczoo recordings
  convert    turn published weights (the paper's VGG, DroNet) into ttczoo weights files
  zoo        published checkpoints by name: list, show, config, get, verify, add, import, table
  stream     forecast on a video, image folder, camera or stream URL in real time (CSV, overlay)
  export     write a model as ONNX graphs (per-frame encoder, fuser + head, whole net)
experiments:
  sweep      one fit + test per point of a grid of config keys (and seed), resumable
  report     the paper's Tables I-III (Markdown, CSV, PNG) from run and sweep folders"""


def main(argv: list[str] | None = None) -> None:
    """Run ``python -m ttczoo`` with ``argv`` (default ``sys.argv[1:]``).

    Errors on user input end as one ``error:`` line and exit status 2 (usage) or 1 (data);
    ``--debug`` or ``TTCZOO_DEBUG=1`` shows the traceback (:mod:`ttczoo.cli.errors`).
    """
    from ttczoo.cli.errors import pop_debug, run_command

    from_command_line = argv is None
    argv, debug = pop_debug(list(sys.argv[1:] if argv is None else argv))
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        return
    if argv[0] in TOOL_COMMANDS:
        run_command(importlib.import_module(TOOL_COMMANDS[argv[0]]).main, argv[1:], debug=debug)
        return
    from ttczoo.cli.train import run_training  # Lightning: only for the training commands

    def training(args: list[str]) -> None:
        if from_command_line:
            sys.argv[1:] = args  # LightningCLI reads the command line itself
            run_training(None)
        else:
            run_training(args)

    run_command(training, argv, debug=debug)
