"""``python -m ttczoo data --config X.yaml``: what a data configuration yields.

Reads the ``data:`` section of the configs (and the ``model.num_frames`` / ``model.horizon_s``
the data follows, as in ``fit``), prepares the source (generating the synthetic world if needed)
and prints, per split, the recordings, the windows with a target, and the target histogram.
Dotted overrides (``--data.eval_window_step 2``, ``--model.num_frames 4``) apply on top.

Bad input ends as one message naming the file, key or value, with a hint: bad options and
config files exit 2 before anything is read; the source's files are checked before any heavy
work (generating, decoding), and bad, missing or incomplete data exits 1.
"""

from __future__ import annotations

import argparse

import numpy as np
from jsonargparse import ActionConfigFile, ArgumentParser
from omegaconf import OmegaConf

import ttczoo.world  # noqa: F401 - its sources (SyntheticWorld, Benchmark) by short class_path
from ttczoo.cli import DEFAULT_SOURCE, MODEL_TO_DATA
from ttczoo.cli.arguments import yaml_config
from ttczoo.cli.data_errors import data_errors, one_line
from ttczoo.cli.errors import USAGE, UserError
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.errors import DataError

__all__ = ["datamodule_from_args", "describe", "main"]


def describe(data: ClipDataModule) -> str:
    """A text summary of splits, windows, the target histogram and the windows without a near
    collision (event-free and censored)."""
    names = data.split_names()
    lines = [f"{'split':<6} {'recordings':>10} {'windows':>8} {'samples':>8} {'mean ttc_s':>10}"]
    histograms = {}
    edges = np.arange(0, np.ceil(data.horizon_s) + 1)
    for split in ("train", "val", "test"):
        if not names[split]:
            lines.append(f"{split:<6} {0:>10} {'-':>8} {'-':>8} {'-':>10}")
            continue
        windows = data.windows(split)
        try:
            samples = len(data.dataset(split)) if len(windows) else 0
        except ValueError:  # e.g. unlabelled videos among the recordings: predict only
            samples = "-"
        mean = f"{np.mean(windows.ttc_s):.3f}" if len(windows) else "-"
        lines.append(
            f"{split:<6} {len(names[split]):>10} {len(windows):>8} {samples:>8} {mean:>10}"
        )
        histograms[split] = windows.histogram(edges)
    lines.append("")
    lines.append("targets per horizon bucket (windows, left camera):")
    lines.append(f"{'bucket (s)':>10} " + " ".join(f"{s:>7}" for s in histograms))
    buckets = next(iter(histograms.values()), [])
    for k, (lo, hi, _) in enumerate(buckets):
        counts = " ".join(f"{histograms[s][k][2]:>7}" for s in histograms)
        lines.append(f"{f'{lo:g}-{hi:g}':>10} {counts}")
    lines.append("")
    served = "served" if data.event_free_windows else "served with --data.event_free_windows true"
    lines.append(f"windows without a near collision ({served}):")
    lines.append(f"  {'split':<6} {'event-free':>10} {'censored':>8}")
    for split in histograms:
        every = data.windows(split, with_targets_only=False)
        lines.append(
            f"  {split:<6} {int(every.event_free.sum()):>10} {int(every.censored.sum()):>8}"
        )
    lines.append("")
    lines.append(
        f"{data.source.describe()}; target mean {data.target_mean:.3f} s, "
        f"std {data.target_std:.3f} s (train)"
    )
    return "\n".join(lines)


def _load(config: str):
    """One ``--config``: a YAML file, or ``zoo:NAME`` (a zoo entry as a config, as for fit)."""
    if config.startswith("zoo:"):
        import ttczoo.zoo

        try:
            return OmegaConf.create(ttczoo.zoo.entry_config_yaml(config.removeprefix("zoo:")))
        except ttczoo.zoo.ZooError as e:
            raise UserError(str(e), code=USAGE) from None
    return OmegaConf.create(yaml_config(config))


def _parser(prog: str) -> ArgumentParser:
    parser = ArgumentParser(parser_mode="omegaconf", prog=prog, exit_on_error=False)
    parser.add_argument("--data_config", action=ActionConfigFile, help=argparse.SUPPRESS)
    parser.add_class_arguments(ClipDataModule, "data")
    return parser


def _parse(parser, configs: list[tuple[str | None, dict]], overrides: list[str], prog: str):
    """The namespace of the configs (``(file or None, data section)``, in order) and the
    overrides; a bad key or value is one message naming the config file it is in."""

    def given(upto: int) -> list[str]:
        yaml = [OmegaConf.to_yaml(OmegaConf.create({"data": c})) for _, c in configs[:upto]]
        return [arg for text in yaml for arg in ("--data_config", text)]

    try:
        return parser.parse_args([*given(len(configs)), *overrides])
    except argparse.ArgumentError as e:
        message = one_line(e)
    # Which file: the first run of configs that fails as all of them do (only on an error).
    where = ""
    for upto, (name, _) in enumerate(configs, start=1):
        try:
            parser.parse_args(given(upto))
        except argparse.ArgumentError as e:
            if one_line(e) == message:
                where = f"{name}: " if name else ""
                break
    raise UserError(f"{where}{message}", hint=f"see {prog} --help", code=USAGE)


def _data_overrides(args: list[str]) -> list[str]:
    """The ``--data.*`` options of a training command line; the rest (trainer, model, ...) is
    for training and left out."""
    kept, keep = [], False
    for arg in args:
        if arg.startswith("-"):
            keep = arg.split("=", 1)[0].split(".", 1)[0] == "--data"
        if keep:
            kept.append(arg)
    return kept


def datamodule_from_args(argv: list[str], prog: str = "python -m ttczoo data"):
    """The data module a training command line describes (its configs, ``--data.*`` overrides
    and the model's frames and horizon), prepared; None after printing ``--help``.

    Raises:
        UserError: a bad option, config or value (usage, before anything is read), or bad,
            missing or incomplete data (its files are checked before it is prepared).
    """
    cli = argparse.ArgumentParser(prog=prog, add_help=False, exit_on_error=False)
    cli.add_argument("-h", "--help", action="store_true")
    cli.add_argument(
        "-c", "--config", action="append", default=[], help="YAML config(s) or zoo:NAME, as for fit"
    )
    for key in MODEL_TO_DATA:
        cli.add_argument(f"--model.{key}", dest=key, default=None, help=f"as fit's --model.{key}")
    try:
        args, rest = cli.parse_known_args(argv)
    except argparse.ArgumentError as e:
        raise UserError(one_line(e), hint=f"see {prog} --help", code=USAGE) from None
    if args.help:
        cli.print_help()
        print("\nand the data options, as for fit:")
        _parser(prog).print_help()
        return None
    # Each config's data section goes in as a config of its own, in order, so a later one
    # replaces a source (class_path) or overrides values as in fit; the model's frames and
    # horizon follow into the data, as the training CLI links them.
    configs: list[tuple[str | None, dict]] = [(None, {"source": DEFAULT_SOURCE})]
    for config in args.config:
        sections = OmegaConf.to_container(_load(config), resolve=False) or {}
        data_cfg = dict(sections.get("data") or {})
        model_cfg = sections.get("model") or {}
        data_cfg.update({k: model_cfg[k] for k in MODEL_TO_DATA if model_cfg.get(k) is not None})
        configs.append((config, data_cfg))
    linked = {k: getattr(args, k) for k in MODEL_TO_DATA if getattr(args, k) is not None}
    configs.append(("--model." + "/".join(linked) if linked else None, linked))
    parser = _parser(prog)
    namespace = _parse(parser, configs, _data_overrides(rest), prog)
    with data_errors(missing_hint="check the path in the config (data.source)"):
        try:
            data = parser.instantiate(namespace).data
        except DataError:
            raise
        except (TypeError, ValueError) as e:  # a value the source or the data module refuses
            raise UserError(one_line(e), hint=f"see {prog} --help", code=USAGE) from None
        data.source.check()  # cheap: the files, before generating or decoding anything
        data.prepare_data()
    return data


def main(argv: list[str] | None = None) -> None:
    if argv and any(a in ("-h", "--help") for a in argv):
        print(f"usage: python -m ttczoo data [--config C ...] [--data.* ...]\n\n{__doc__}")
    data = datamodule_from_args(list(argv or []))
    if data is not None:
        with data_errors():
            print(describe(data))
