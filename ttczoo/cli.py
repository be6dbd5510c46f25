"""Command line: ``python -m ttczoo fit|validate|test|predict --config configs/X.yaml``.

The training subcommands are a LightningCLI over (TTCModule, ClipDataModule) in omegaconf mode;
values that come from the data (frames per window, image size, horizon, target mean) are linked
into the model, never typed twice. ``python -m ttczoo data`` summarises a data configuration;
``python -m ttczoo convert`` turns weights published by others into ttczoo checkpoints. The
command dispatch lives in :mod:`ttczoo.commands`, so the tools start without Lightning.
"""

from __future__ import annotations

import inspect
from pathlib import Path

from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

from ttczoo.callbacks import PredictionCSVWriter
from ttczoo.commands import TOOL_COMMANDS, TRAINING_COMMANDS, USAGE, main
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.module import TTCModule

__all__ = ["TOOL_COMMANDS", "TRAINING_COMMANDS", "TTCCLI", "USAGE", "main", "run_training"]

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
    """LightningCLI with the data → model links, checkpointing and test-after-fit."""

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        parser.link_arguments("data.num_frames", "model.num_frames")
        parser.link_arguments("data.image_size", "model.image_size")
        parser.link_arguments("data.horizon_s", "model.horizon_s")
        parser.link_arguments("data.target_mean", "model.target_mean", apply_on="instantiate")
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
        parser.add_argument(
            "--test_after_fit",
            type=bool,
            default=False,
            help="after fit, run test on the best checkpoint and print the bucket table",
        )

    def before_instantiate_classes(self) -> None:
        # Fail on a wrong part name or keyword before the data (maybe a world) is generated.
        config = self.config[self.subcommand] if self.subcommand else self.config
        try:
            if config.model.get("zoo"):
                apply_zoo_input(config)
            else:
                check_parts(config.model)
                ckpt_path = config.get("ckpt_path")
                if self.subcommand in ("validate", "test", "predict") and ckpt_path:
                    apply_checkpoint_input(config, ckpt_path)
        except (KeyError, TypeError, ValueError) as e:
            self.parser.error(str(e))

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


def _fix_data_input(config, wanted: dict, source: str) -> None:
    """Data values left at their defaults take ``wanted``'s; a different explicit one is an
    error, since the architecture from ``source`` fixes it."""
    defaults = {
        k: p.default for k, p in inspect.signature(ClipDataModule.__init__).parameters.items()
    }
    for key, value in wanted.items():
        current = config.data.get(key)
        if current not in (defaults[key], value):
            raise ValueError(
                f"data.{key}={current} does not fit {source}, which takes {key}={value}; "
                f"leave data.{key} out"
            )
        config.data[key] = value
        config.model[key] = value


def apply_checkpoint_input(config, ckpt_path) -> None:
    """``validate``/``test``/``predict --ckpt_path``: the data serves the checkpoint's input.

    Lightning puts the checkpoint's hyperparameters into ``model`` (so a run started from
    ``--model.zoo`` comes back with the resolved architecture and no zoo), but frames, image size
    and horizon come from the data: left at their defaults they would build another net.
    """
    import torch

    path = Path(ckpt_path)
    if not path.is_file():
        return  # Lightning reports it
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception:  # not ours to judge: Lightning loads it next and reports the problem
        return
    hparams = (ckpt.get("hyper_parameters") or {}) if isinstance(ckpt, dict) else {}
    wanted = {k: hparams[k] for k in ("num_frames", "image_size", "horizon_s") if hparams.get(k)}
    _fix_data_input(config, wanted, f"checkpoint {path}")


def apply_zoo_input(config) -> None:
    """With ``model.zoo``, the data serves the entry's input: frames, image size, horizon.

    A data value left at its default takes the entry's; one set to something else is an error,
    since the entry's architecture fixes it.
    """
    from ttczoo.zoo.core import info
    from ttczoo.zoo.errors import ZooError

    try:
        manifest = info(config.model.zoo)
    except ZooError as e:
        raise ValueError(str(e)) from None
    if manifest.kind != "ttcnet":
        raise ValueError(
            f"zoo entry {manifest.name!r} holds a {manifest.kind}, not a whole TTCNet; use it "
            "as a backbone initialisation: "
            f"model.backbone_args: {{pretrained: zoo:{manifest.name}}}"
        )
    wanted = {
        "num_frames": manifest.num_frames,
        "image_size": manifest.image_size[0],
        "horizon_s": float(manifest.model.get("horizon_s", 6.0)),
    }
    _fix_data_input(config, wanted, f"zoo entry {manifest.name!r}")


#: Leading positional parameters each kind of part gets from the others (see create_model).
_WIRED_POSITIONAL = {"backbone": 0, "fuser": 3, "head": 1}


def check_parts(model_config) -> None:
    """Check the model's part names and keyword arguments against the registries."""
    from ttczoo.registry import BACKBONES, FUSERS, HEADS

    for registry, name_key in ((BACKBONES, "backbone"), (FUSERS, "fuser"), (HEADS, "head")):
        name = model_config[name_key]
        registry.get(name)
        given = dict(model_config.get(f"{name_key}_args") or {})
        params = list(inspect.signature(registry.get(name)).parameters.values())
        positional = [
            p.name for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
        ]
        wired = set(positional[: _WIRED_POSITIONAL[name_key]])
        if name_key == "head":
            wired |= {"target_mean", "horizon_s"}  # from the module (the data's)
        where = f"model.{name_key}_args"
        repeated = sorted(set(given) & wired)
        if repeated:
            raise TypeError(
                f"{registry.kind} {name!r}: {', '.join(map(repr, repeated))} in {where} "
                "are wired from the other parts (and the data); leave them out"
            )
        if any(p.kind is p.VAR_KEYWORD for p in params):
            # e.g. timm/<model>: its keywords are timm's; build it on the meta device (no
            # memory, no weights) to find out now rather than after the data is ready.
            import torch

            try:
                with torch.device("meta"):
                    registry.build(name, **{k: v for k, v in given.items() if k != "pretrained"})
            except TypeError:
                raise
            except Exception:  # anything else is the build's business, reported then
                pass
            continue
        accepted = [k for k in registry.accepted_kwargs(name) if k not in wired]
        unknown = sorted(set(given) - set(accepted))
        if unknown:
            raise TypeError(
                f"{registry.kind} {name!r} got unexpected keyword argument(s) "
                f"{', '.join(map(repr, unknown))} in {where}; "
                f"accepted: {', '.join(accepted) or '(none)'}"
            )


def run_training(args: list[str] | None = None, **kwargs) -> TTCCLI:
    """Run one training subcommand; `args` as on the command line (after ``python -m ttczoo``)."""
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


if __name__ == "__main__":
    main()
