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
"""

from __future__ import annotations

import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

import ttczoo.world  # noqa: F401 - its sources (SyntheticWorld, Benchmark) by short class_path
import ttczoo.zoo  # registers the zoo: weights source (zoo:NAME references)
from ttczoo.callbacks import PredictionCSVWriter, TestPlots, TestResults
from ttczoo.cli import DEFAULT_SOURCE, MODEL_TO_DATA
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.models import create_model
from ttczoo.module import TTCModule
from ttczoo.zoo.core import architecture_of

__all__ = ["TTCCLI", "check_model", "check_source", "expand_zoo_configs", "run_training"]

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


class TTCCLI(LightningCLI):
    """LightningCLI with the model → data links, checkpointing, test-after-fit and test plots."""

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        for key in MODEL_TO_DATA:
            parser.link_arguments(f"model.{key}", f"data.{key}")
        parser.set_defaults({"data.source": DEFAULT_SOURCE})
        parser.add_lightning_class_args(ModelCheckpoint, "checkpoint")
        parser.set_defaults(
            {
                "checkpoint.monitor": "val/mae",
                "checkpoint.mode": "min",
                "checkpoint.save_last": True,
                "checkpoint.filename": "best-epoch{epoch:02d}",
                "checkpoint.auto_insert_metric_name": False,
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

    def before_instantiate_classes(self) -> None:
        config = self.config[self.subcommand] if self.subcommand else self.config
        try:
            check_model(config.model)
            check_source(config.data.source)
        except (KeyError, TypeError, ValueError, FileNotFoundError, ttczoo.zoo.ZooError) as e:
            self.parser.error(e.args[0] if isinstance(e, KeyError) and e.args else str(e))

    def _instantiate_trainer(self, config, callbacks):
        # `--trainer.enable_checkpointing false` means no checkpoint callback, ours included.
        if config.get("enable_checkpointing") is False:
            callbacks = [c for c in callbacks if not isinstance(c, ModelCheckpoint)]
        return super()._instantiate_trainer(config, callbacks)

    def after_fit(self) -> None:
        if self.config.fit.get("test_after_fit"):
            ckpt = (
                "best"
                if self.trainer.checkpoint_callback and not self.trainer.fast_dev_run
                else None
            )
            self.trainer.test(self.model, datamodule=self.datamodule, ckpt_path=ckpt)


def check_model(model_config) -> None:
    """Build the configured net on the meta device (no memory, no weights copied).

    This is the one check of the parts: the registry refuses an unknown name or keyword, the
    parts refuse sizes they cannot take, and ``init_weights`` / ``pretrained`` files are read and
    matched key by key against the architecture.
    """
    config = model_config.as_dict() if hasattr(model_config, "as_dict") else dict(model_config)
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


def run_training(args: list[str] | None = None, **kwargs) -> TTCCLI:
    """Run one training subcommand; `args` as on the command line (after ``python -m ttczoo``),
    default ``sys.argv[1:]``."""
    import sys

    try:
        if args is None:
            sys.argv[1:] = expand_zoo_configs(sys.argv[1:])
        else:
            args = expand_zoo_configs(list(args))
    except ttczoo.zoo.ZooError as e:
        raise SystemExit(f"error: {e}") from None
    return TTCCLI(
        TTCModule,
        ClipDataModule,
        parser_kwargs={"parser_mode": "omegaconf"},
        save_config_kwargs={"overwrite": True},
        trainer_defaults=TRAINER_DEFAULTS,
        auto_configure_optimizers=False,
        args=args,
        **kwargs,
    )
