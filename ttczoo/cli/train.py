"""``python -m ttczoo fit|validate|test|predict --config configs/X.yaml``: the LightningCLI.

A LightningCLI over (TTCModule, ClipDataModule) in omegaconf mode. The model decides its input:
``model.num_frames`` and ``model.horizon_s`` are linked into the data (so a checkpoint's or a
zoo entry's values reach the data through Lightning's own rule: the checkpoint's hyperparameters,
or a later ``--config`` / dotted override, win). The default data source is the synthetic world.

``--config zoo:NAME`` reads zoo entry NAME as a config (its architecture, and
``model.init_weights: zoo:NAME``), like ``python -m ttczoo zoo config NAME > entry.yaml``; later
``--config`` files and overrides win. Parts are checked by building the net on the meta device
before anything is instantiated, so a wrong name, keyword or size fails before the data (maybe a
synthetic world) is generated.

``test`` (and ``fit --test_after_fit true``) writes ``bucket_mae.png``, ``ttc_over_time.png`` and
``error_hist.png`` into the run folder and logs them to wandb (``--test_plots.enabled false``:
none), then ``test_predictions.csv`` and ``test_metrics.json`` (what ``report`` and ``sweep``
read; ``--test_results.enabled false``: neither).

Resuming: ``last.ckpt`` is the last step (:class:`ttczoo.callbacks.TTCCheckpoint`);
``fit --ckpt_path last`` resumes the newest run's ``last.ckpt`` in that run's folder (and its
wandb run), or stops saying there is none (``--fresh_if_no_last true``: start a new run then).
Evaluation (``validate``, ``test``, ``predict``) starts no logger, whatever the config's (those
are fit's; ``--use_loggers true`` uses them): its files go to :func:`evaluation_folder`
(``<run>/<command>/<checkpoint name>/``) unless ``--trainer.default_root_dir`` says otherwise.

Errors on user input are :class:`~ttczoo.cli.errors.UserError`: a parse error is its one line
and ``--help`` (no usage block), a config file that is not YAML or holds a key no command takes
is named, and ``--ckpt_path`` is read and checked before anything starts.
"""

from __future__ import annotations

import csv
import logging
import re
import sys
import warnings
from pathlib import Path
from typing import Any

import torch
import yaml
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

import ttczoo.world  # noqa: F401 - its sources (SyntheticWorld, Benchmark) by short class_path
import ttczoo.zoo  # registers the zoo: weights source (zoo:NAME references)
from ttczoo.callbacks import (
    RUN_RECORD_KEY,
    CheckpointWriteError,
    PredictionCSVWriter,
    TestPlots,
    TestResults,
    TTCCheckpoint,
)
from ttczoo.cli import DEFAULT_SOURCE, MODEL_TO_DATA
from ttczoo.cli.arguments import output_file, output_folder, yaml_config
from ttczoo.cli.errors import DATA, USAGE, UserError
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.errors import DataError
from ttczoo.models import create_model
from ttczoo.models.checkpoint import read_checkpoint
from ttczoo.module import NonFiniteLossError, TTCModule
from ttczoo.zoo.core import architecture_of

__all__ = [
    "EVALUATION_COMMANDS",
    "TTCCLI",
    "check_model",
    "check_source",
    "evaluation_folder",
    "expand_zoo_configs",
    "find_run_checkpoint",
    "run_training",
]

#: Commands that score or apply a model: no logger, no run folder of their own unless asked.
EVALUATION_COMMANDS = ("validate", "test", "predict")

TRAINER_DEFAULTS = {
    "default_root_dir": "runs",
    "logger": [
        {
            "class_path": "lightning.pytorch.loggers.CSVLogger",
            "init_args": {"save_dir": "runs", "name": "ttczoo"},
        },
        {
            "class_path": "lightning.pytorch.loggers.WandbLogger",
            "init_args": {"save_dir": "runs", "project": "ttczoo", "offline": True},
        },
    ],
}


class TTCArgumentParser(LightningArgumentParser):
    """A parse error is a :class:`UserError` (one line and ``--help``), not a usage block."""

    command: str | None = None  # the subcommand this parser reads

    def error(self, message: str, ex: Exception | None = None):
        if not self.exit_on_error:  # jsonargparse's own inner parsers: its way
            return super().error(message, ex)
        parser = getattr(ex, "subcommand_parser", None) or self
        command = getattr(parser, "command", None) or "COMMAND"
        raise UserError(
            message, hint=f"python -m ttczoo {command} --help lists the options", code=USAGE
        ) from ex


class TTCCLI(LightningCLI):
    """LightningCLI with the model → data links, checkpointing, test-after-fit and test plots."""

    def _prepare_subcommand_parser(self, klass: type, subcommand: str, **kwargs: Any):
        parser = super()._prepare_subcommand_parser(klass, subcommand, **kwargs)
        parser.command = subcommand
        if subcommand in EVALUATION_COMMANDS:
            # Scoring a model is not a training run: no version_N, no wandb run, unless asked
            # (a config's loggers are fit's: they say where --ckpt_path last/best looks).
            parser.add_argument(
                "--use_loggers",
                type=bool,
                default=False,
                help="log this evaluation with trainer.logger (a run folder and wandb run of its "
                "own); default: no logger, its files in <run>/<command>/<checkpoint name>/",
            )
        if subcommand == "test":
            parser.set_defaults({"verbose": False})  # the module prints its own table
        if subcommand == "fit":
            parser.add_argument(
                "--fresh_if_no_last",
                type=bool,
                default=False,
                help="with --ckpt_path last: start a new run when there is no last.ckpt "
                "(default: stop with an error)",
            )
        return parser

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        for key in MODEL_TO_DATA:
            parser.link_arguments(f"model.{key}", f"data.{key}")
        parser.set_defaults({"data.source": DEFAULT_SOURCE})
        # last.ckpt is the last step (mid-epoch too): what --ckpt_path last resumes
        parser.add_lightning_class_args(TTCCheckpoint, "checkpoint")
        parser.set_defaults(
            {
                "checkpoint.monitor": "val/mae",
                "checkpoint.mode": "min",
                "checkpoint.save_last": True,
                "checkpoint.filename": "best-epoch{epoch:02d}",
                "checkpoint.auto_insert_metric_name": False,
                # val/mae exists at validation end only (a resumed epoch's end has none)
                "checkpoint.save_on_train_epoch_end": False,
            }
        )
        parser.add_lightning_class_args(PredictionCSVWriter, "prediction_writer")
        # test (and fit --test_after_fit) writes its plots into the run folder; opt out with
        # --test_plots.enabled false
        parser.add_lightning_class_args(TestPlots, "test_plots")
        # ... and its results, the files `report` and `sweep` read (test_metrics.json last)
        parser.add_lightning_class_args(TestResults, "test_results")
        parser.add_argument(
            "--test_after_fit",
            type=bool,
            default=False,
            help="after fit, run test on the best checkpoint and print the bucket table",
        )

    def _parse_ckpt_path(self) -> None:
        # Before anything is built: find `last` / `best`, read the file (safely, once) and
        # take its hyperparameters as LightningCLI would; a bad file is a message.
        command = self.config.get("subcommand")
        config = self.config[command] if command else None
        if config is None or not config.get("ckpt_path"):
            return
        ckpt_path = str(config.ckpt_path)
        if ckpt_path in ("last", "best"):
            if command == "fit" and ckpt_path == "best":
                raise UserError(
                    "fit --ckpt_path best: fit resumes a run from its last step",
                    hint="use --ckpt_path last, or start from the best weights with "
                    "--model.init_weights runs/.../best-*.ckpt",
                    code=USAGE,
                )
            found = find_run_checkpoint(config, ckpt_path)
            if found is None:
                if command == "fit" and config.get("fresh_if_no_last"):
                    print(f"no last.ckpt under {_search_description(config)}: a new run starts")
                    config.ckpt_path = None
                    return
                raise UserError(
                    f"--ckpt_path {ckpt_path}: no {ckpt_path} checkpoint under "
                    f"{_search_description(config)}",
                    hint="give the .ckpt file itself, or run fit without --ckpt_path to start "
                    "a new run"
                    + (
                        " (--fresh_if_no_last true does that when there is none)"
                        if command == "fit"
                        else ""
                    ),
                    code=DATA,
                )
            ckpt_path = config.ckpt_path = str(found)
        if ckpt_path in ("hpc", "registry") or ckpt_path.startswith("registry:"):
            return super()._parse_ckpt_path()  # Lightning's own kinds
        try:
            checkpoint = read_checkpoint(ckpt_path)
        except (FileNotFoundError, ValueError) as e:
            raise UserError(f"--ckpt_path {e}", code=DATA) from e
        if command == "fit":
            continue_run(config, checkpoint.get(RUN_RECORD_KEY) or {})
            self._resumed_step = int(checkpoint.get("global_step") or 0)
            # Its own checkpoints are in its folder: that is the point, not a warning.
            warnings.filterwarnings("ignore", message=r"Checkpoint directory .* exists and is not")
            print(
                f"resuming from {ckpt_path} (epoch {checkpoint.get('epoch')}, step "
                f"{checkpoint.get('global_step')})"
            )
        hparams = dict(checkpoint.get("hyper_parameters") or {})
        hparams.pop("_instantiator", None)
        if not hparams:
            return
        if "_class_path" in hparams:
            hparams = {"class_path": hparams.pop("_class_path"), "dict_kwargs": hparams}
        try:
            self.config = self.parser.parse_object({command: {"model": hparams}}, self.config)
        except UserError as e:
            raise UserError(
                f"--ckpt_path {ckpt_path}: its hyperparameters do not parse: {e.message}",
                hint="a checkpoint of another ttczoo version or another model class?",
                code=DATA,
            ) from e

    def before_instantiate_classes(self) -> None:
        config = self.config[self.subcommand] if self.subcommand else self.config
        check_outputs(self.subcommand, config)
        try:
            check_model(config.model)
            check_source(config.data.source)
        except (KeyError, TypeError, ValueError, FileNotFoundError, ttczoo.zoo.ZooError) as e:
            message = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
            # A file that is missing or broken is data; a name, keyword or size is usage.
            data = isinstance(e, (FileNotFoundError, ttczoo.zoo.ZooError, DataError))
            hint = getattr(e, "hint", None)
            if hint is None and not data and not isinstance(e, KeyError):  # a keyword or size
                hint = _zoo_config_hint(self.config)
            raise UserError(message, hint=hint, code=DATA if data else USAGE) from e
        if self.subcommand in EVALUATION_COMMANDS and not config.get("use_loggers"):
            config.trainer.logger = False
            if str(config.trainer.default_root_dir) == "runs":
                config.trainer.default_root_dir = str(
                    evaluation_folder(self.subcommand, config.get("ckpt_path"), config.model)
                )

    def after_instantiate_classes(self) -> None:
        if getattr(self, "_resumed_step", None) is not None:
            keep_logged_rows(self.trainer, self._resumed_step)

    def _instantiate_trainer(self, config, callbacks):
        # `--trainer.enable_checkpointing false` means no checkpoint callback, ours included.
        if config.get("enable_checkpointing") is False:
            callbacks = [c for c in callbacks if not isinstance(c, ModelCheckpoint)]
        trainer = super()._instantiate_trainer(config, callbacks)
        for logger in trainer.loggers:
            # Lightning passes wandb `anonymous=None`, which wandb warns is deprecated: a warning
            # about an argument nobody gave.
            init = getattr(logger, "_wandb_init", None)
            if isinstance(init, dict) and init.get("anonymous") is None:
                init.pop("anonymous", None)
            if isinstance(init, dict) and init.get("dir"):
                # wandb looks for a git repository from its folder before it makes it, and
                # warns "git root runs does not exist" when it is not there yet.
                Path(init["dir"]).mkdir(parents=True, exist_ok=True)
        return trainer

    def after_fit(self) -> None:
        if self.config.fit.get("test_after_fit"):
            ckpt = (
                "best"
                if self.trainer.checkpoint_callback and not self.trainer.fast_dev_run
                else None
            )
            self.trainer.test(self.model, datamodule=self.datamodule, ckpt_path=ckpt, verbose=False)


def check_outputs(command: str | None, config) -> None:
    """The output paths a command was given can be written, checked before the data and the
    model start (else predict would fail only after predicting every window)."""
    writer = config.get("prediction_writer") or {}
    if command == "predict" and writer.get("output"):
        output_file("--prediction_writer.output", writer["output"])
    results = config.get("test_results") or {}
    if command in ("test", "fit") and results.get("enabled", True) and results.get("output"):
        output_folder("--test_results.output", results["output"])


def check_model(model_config) -> None:
    """Build the configured net on the meta device (no memory, no weights copied).

    This is the one check of the parts: the registry refuses an unknown name or keyword, the
    parts refuse sizes they cannot take, and ``init_weights`` / ``pretrained`` files are read and
    matched key by key against the architecture.
    """
    config = model_config.as_dict() if hasattr(model_config, "as_dict") else dict(model_config)
    for key, value in (
        ("num_frames", config.get("num_frames")),
        ("horizon_s", config.get("horizon_s")),
    ):
        if value is not None and not value > 0:
            raise ValueError(f"model.{key} must be > 0, got {value} (the data follows the model's)")
    with torch.device("meta"):
        net = create_model(**architecture_of(config))
        if config.get("init_weights"):
            net.load_weights(config["init_weights"])


def check_source(source_config) -> None:
    """Build the data source alone (cheap: sources read nothing until used), so a bad option
    (an unknown benchmark, a fraction out of range) is a usage error, not a traceback."""
    from ttczoo.publish import source_from_config

    try:
        source_from_config(
            source_config.as_dict() if hasattr(source_config, "as_dict") else source_config
        )
    except Exception as e:  # noqa: BLE001 - jsonargparse wraps the source's own error
        cause = e.__cause__ or e.__context__ or e
        raise ValueError(f"data.source: {cause.args[0] if cause.args else cause}") from None


def _zoo_config_hint(config) -> str | None:
    """What to do when the architecture no longer fits a ``--config zoo:NAME`` entry's weights."""
    weights = str(config[config.subcommand].model.get("init_weights") or "")
    if not weights.startswith("zoo:"):
        return None
    return (
        f"model.init_weights is {weights} (from --config {weights}?): another architecture "
        "needs --model.init_weights null and its own backbone_args / head_args"
    )


def evaluation_folder(command: str, ckpt_path: str | None, model_config) -> Path:
    """Where ``validate`` / ``test`` / ``predict`` write (config, plots, results, predictions)
    when nobody said: ``<run>/<command>/<checkpoint name>/`` beside the run the checkpoint came
    from, else ``runs/<command>/<weights name>/`` (a zoo entry, a weights file, or untrained)."""
    if ckpt_path:
        path = Path(ckpt_path)
        run = path.parent.parent if path.parent.name == "checkpoints" else path.parent
        return run / command / path.stem
    weights = _config_dict(model_config).get("init_weights")
    name = "untrained" if not weights else Path(str(weights).removeprefix("zoo:")).stem
    return Path("runs") / command / name


def _config_dict(config) -> dict:
    if config is None:
        return {}
    return config.as_dict() if hasattr(config, "as_dict") else dict(config)


_FOLDER_LOGGERS = ("CSVLogger", "TensorBoardLogger")  # log_dir = save_dir/name/version


def _loggers(config) -> list[dict]:
    """The configured loggers as ``{"class": short name, "init_args": {...}}``."""
    logger = config.trainer.get("logger")
    if logger in (None, False, True):
        return []
    items = logger if isinstance(logger, list) else [logger]
    out = []
    for item in items:
        item = _config_dict(item)
        short = str(item.get("class_path", "")).rsplit(".", 1)[-1]
        out.append({"class": short, "init_args": dict(item.get("init_args") or {})})
    return out


def _version_folder(version) -> str:
    return version if isinstance(version, str) else f"version_{version}"


def _checkpoint_folders(config) -> tuple[list[Path], str]:
    """The folders ``fit`` writes checkpoints to (every run's, for a versioned logger) and a
    description of them for messages."""
    dirpath = config.get("checkpoint", {}).get("dirpath") if config.get("checkpoint") else None
    if dirpath:
        return [Path(dirpath)], str(dirpath)
    loggers = _loggers(config)
    if not loggers:  # Lightning: <default_root_dir>/checkpoints
        folder = Path(str(config.trainer.default_root_dir)) / "checkpoints"
        return [folder], str(folder)
    first = loggers[0]
    if first["class"] not in _FOLDER_LOGGERS:
        raise UserError(
            f"--ckpt_path last: cannot tell where {first['class']} keeps its runs' checkpoints",
            hint="give the .ckpt file itself, or set --checkpoint.dirpath",
            code=USAGE,
        )
    args = first["init_args"]
    name = args.get("name", "lightning_logs")
    root = Path(str(args.get("save_dir", "."))) / (name or "")
    if args.get("version") is not None:
        folder = root / _version_folder(args["version"]) / "checkpoints"
        return [folder], str(folder)
    return sorted(root.glob("version_*/checkpoints")), f"{root}/version_*/checkpoints"


def _search_description(config) -> str:
    return _checkpoint_folders(config)[1]


def find_run_checkpoint(config, which: str = "last") -> Path | None:
    """The newest ``last*.ckpt`` among the folders the configured run writes checkpoints to
    (``which="best"``: the best checkpoint that one recorded), or None."""
    folders, _ = _checkpoint_folders(config)
    lasts = [p for folder in folders for p in folder.glob("last*.ckpt") if p.is_file()]
    if not lasts:
        return None
    last = max(lasts, key=lambda p: p.stat().st_mtime)
    if which == "last":
        return last
    try:
        states = read_checkpoint(last).get("callbacks") or {}
    except (FileNotFoundError, ValueError) as e:
        raise UserError(f"--ckpt_path best: {e}", code=DATA) from e
    # The checkpoint callback's state (TTCCheckpoint, or any ModelCheckpoint) names its best.
    best = next((v["best_model_path"] for v in states.values() if v.get("best_model_path")), None)
    if not best:
        return None
    # Recorded as fit saw it (maybe relative to where fit ran): beside last.ckpt it is.
    return next((p for p in (Path(best), last.parent / Path(best).name) if p.is_file()), None)


def continue_run(config, record: dict) -> None:
    """Point the configured loggers at the run a checkpoint recorded (same folder, same wandb
    run) and take its seed, so a resumed run goes on where it stopped rather than in a new
    ``version_N``."""
    log_dir = record.get("log_dir")
    logger = config.trainer.get("logger")
    items = logger if isinstance(logger, list) else [logger]
    for item in items:
        if item in (None, False, True) or not hasattr(item, "init_args"):
            continue
        short = str(item.class_path).rsplit(".", 1)[-1]
        args = item.init_args
        if short in _FOLDER_LOGGERS and log_dir and args.get("version") is None:
            root = Path(str(args.get("save_dir", "."))) / (args.get("name", "lightning_logs") or "")
            if Path(log_dir).parent.resolve() == root.resolve():
                args.version = Path(log_dir).name
        elif short == "WandbLogger" and record.get("wandb_id") and not args.get("id"):
            args.id = record["wandb_id"]  # WandbLogger resumes an id it is given
    if record.get("seed") is not None and config.get("seed_everything") is True:
        config.seed_everything = int(record["seed"])


def keep_logged_rows(trainer, step: int) -> None:
    """A resumed run's CSV logs keep the rows logged up to its checkpoint's ``step`` (Lightning's
    CSV logger empties the ``metrics.csv`` of a folder it opens; later rows are logged again)."""
    from lightning.pytorch.loggers import CSVLogger

    for logger in trainer.loggers:
        path = Path(logger.log_dir) / "metrics.csv" if isinstance(logger, CSVLogger) else None
        if path is None or not path.is_file():
            continue
        with open(path, newline="") as f:
            rows = [r for r in csv.DictReader(f) if r.get("step", "").isdigit()]
        writer = logger.experiment  # opening it empties the file (rank 0; a stand-in elsewhere)
        if isinstance(getattr(writer, "metrics", None), list):
            kept = [{k: v for k, v in r.items() if v != ""} for r in rows if int(r["step"]) <= step]
            writer.metrics[:0] = kept
            logger.save()


def expand_zoo_configs(args: list[str]) -> list[str]:
    """``--config zoo:NAME`` (or ``-c``, ``--config=``) -> the entry's config as YAML text."""
    out: list[str] = []
    expect_value = False
    for arg in args:
        if expect_value and arg.startswith("zoo:"):
            arg = ttczoo.zoo.entry_config_yaml(arg.removeprefix("zoo:"))
        elif arg.startswith("--config=zoo:"):
            arg = "--config=" + ttczoo.zoo.entry_config_yaml(arg.removeprefix("--config=zoo:"))
        expect_value = arg in ("--config", "-c")
        out.append(arg)
    return out


def config_files(args: list[str]) -> list[Path]:
    """The files given to ``--config`` (not inline YAML such as an expanded zoo entry), each
    checked to be a YAML mapping of options (:func:`yaml_config`: a missing, binary or empty
    file, a syntax error or YAML that is no mapping names the file)."""
    values = []
    for i, arg in enumerate(args):
        if arg in ("--config", "-c") and i + 1 < len(args):
            values.append(args[i + 1])
        elif arg.startswith("--config="):
            values.append(arg.removeprefix("--config="))
    files = []
    for value in values:
        if "\n" in value or value.lstrip().startswith("{"):
            continue  # YAML text, not a file
        yaml_config(value)
        files.append(Path(value))
    return files


def _keys(tree: Any, prefix: str = "") -> set[str]:
    if not isinstance(tree, dict):
        return set()
    out = set()
    for key, value in tree.items():
        dotted = f"{prefix}{key}"
        out |= {dotted} | _keys(value, dotted + ".")
    return out


def locate_key(error: UserError, files: list[Path]) -> UserError:
    """``error`` naming the ``--config`` file(s) that hold the key it quotes, when one does."""
    quoted = re.findall(r"['\"]([\w.]+)['\"]", error.message)
    for key in quoted:
        holders = [str(f) for f in files if key in _keys(yaml.safe_load(f.read_text()))]
        if holders:
            return UserError(
                f"{error.message} (in {', '.join(holders)})", hint=error.hint, code=error.code
            )
    return error


#: Lightning and wandb lines that say nothing to a ttczoo user, by their exact text.
_QUIET_WARNINGS = (
    r"`isinstance\(treespec, LeafSpec\)` is deprecated",  # lightning's pytree, torch >= 2.10
    r"torch.distributed.nn.functional.all_gather is deprecated",  # lightning's all_gather (DDP)
    r"The dirpath has changed from",  # an evaluation restores a run's checkpoint callback
    r"Experiment logs directory .* exists and is not empty",  # a resumed run's own folder
    # Our training loader resumes through the data module's state (ttczoo.data.sampling).
    r"You're resuming from a checkpoint that ended before the epoch ended and your dataloader",
)
_QUIET_INFO = ("💡 Tip: For seamless cloud",)  # Lightning's advertisements for its cloud


class _DropTips(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.getMessage()).startswith(_QUIET_INFO)


def quiet_third_party() -> None:
    """Filter the third-party warnings and tips in ``_QUIET_WARNINGS`` / ``_QUIET_INFO`` (only
    those: every other warning still shows)."""
    for pattern in _QUIET_WARNINGS:
        warnings.filterwarnings("ignore", message=pattern)
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero"):
        log = logging.getLogger(name)
        if not any(isinstance(f, _DropTips) for f in log.filters):
            log.addFilter(_DropTips())


#: Errors of a run that are about the user's files, with what to do.
_RUN_ERRORS: dict[type, str | None] = {
    DataError: None,  # its own hint
    ttczoo.zoo.ZooError: None,
    NonFiniteLossError: "lower the learning rate (model.optimizer.init_args.lr), check the "
    "recordings named, or resume from the run's last.ckpt (written before this step)",
    CheckpointWriteError: "free space (or point --checkpoint.dirpath elsewhere) and resume "
    "with --ckpt_path last",
}


class _Parsed(Exception):
    """Raised once the training parser has read a command line (see :func:`check_training_args`)."""


class _ParseOnly(TTCCLI):
    """The training CLI that stops right after parsing: no checkpoint read, no class built."""

    def _parse_ckpt_path(self) -> None:  # the first step after the parse
        raise _Parsed


def check_training_args(args: list[str]) -> None:
    """Parse a training command line (``["fit", ...]``) exactly as :func:`run_training` does,
    and stop there: nothing is read but its configs, nothing built, no seed set.

    Raises:
        UserError: What ``run_training`` would say of the same arguments.
    """
    with warnings.catch_warnings():  # a caller with a command line of its own in sys.argv
        warnings.filterwarnings("ignore", message="LightningCLI's args parameter is intended")
        try:
            run_training(args, cli_class=_ParseOnly)
        except _Parsed:
            return


def run_training(
    args: list[str] | None = None, *, cli_class: type[TTCCLI] = TTCCLI, **kwargs
) -> TTCCLI:
    """Run one training subcommand; `args` as on the command line (after ``python -m ttczoo``),
    default ``sys.argv[1:]``; ``kwargs`` go to the LightningCLI ``cli_class``.

    Raises:
        UserError: bad arguments or config files, a bad checkpoint, data that cannot be used, a
            non-finite loss or a checkpoint that could not be written (a message, not a
            traceback, under ``python -m ttczoo``).
    """
    try:
        if args is None:
            sys.argv[1:] = expand_zoo_configs(sys.argv[1:])
        else:
            args = expand_zoo_configs(list(args))
    except ttczoo.zoo.ZooError as e:
        raise SystemExit(f"error: {e}") from None
    files = config_files(sys.argv[1:] if args is None else args)
    quiet_third_party()
    try:
        return cli_class(
            TTCModule,
            ClipDataModule,
            parser_class=TTCArgumentParser,
            parser_kwargs={"parser_mode": "omegaconf"},
            save_config_kwargs={"overwrite": True},
            trainer_defaults=TRAINER_DEFAULTS,
            auto_configure_optimizers=False,
            args=args,
            **kwargs,
        )
    except UserError as e:
        if files and e.code == USAGE:
            raise locate_key(e, files) from e
        raise
    except tuple(_RUN_ERRORS) as e:
        hint = next(h for t, h in _RUN_ERRORS.items() if isinstance(e, t)) or getattr(
            e, "hint", None
        )
        raise UserError(str(e), hint=hint, code=DATA) from e
