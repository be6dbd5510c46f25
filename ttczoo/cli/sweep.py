"""``python -m ttczoo sweep``: one ``fit`` + ``test`` per point of a grid of config keys (and seed).

    python -m ttczoo sweep --config configs/quickstart.yaml --grid model.num_frames=1,2,3,4,5,6
    python -m ttczoo sweep --config configs/quickstart.yaml --grid model.num_frames=2,6 \\
        --grid model.fuser=concat,lstm --seeds 0,1,2 --trainer.max_epochs 3
    python -m ttczoo sweep --config configs/quickstart.yaml --grid model.num_frames=1,2,3 \\
        --print_commands > commands.txt      # one line per unfinished run, for a scheduler

Each run is ``python -m ttczoo fit --config C... --config RUN/sweep_run.yaml OVERRIDES`` in its
own subprocess (the YAML sets the point, the seed, test_after_fit and a CSVLogger into RUN), with
RUN = ``OUT/key=value[,key=value]/seed<k>``: config.yaml, checkpoints/, log.txt (its output),
test_metrics.json. ``OUT/sweep.json`` lists the runs. Grid values are YAML scalars; several
``--grid`` keys make a product (the first key slowest; seed by seed). ``data.num_frames`` and
``data.horizon_s`` sweep ``model.*`` (the data follows the model). Arguments after the options
(dotted overrides, e.g. ``--trainer.max_epochs 3``) go to every run.

The sweep resumes: a run whose ``test_metrics.json`` reads as ttczoo.test_metrics/1 is finished
and kept; any other run goes on from its last checkpoint (or starts anew when it has none),
its test outputs removed, when its turn comes. While a run runs, its folder holds
``running.json`` (the sweep's pid, host and start): another sweep of the same folder skips that
run (so two sweeps share the runs), removes the lock of a sweep of this host that has died, and
skips a run locked by another host ("running elsewhere?": remove RUN/running.json to redo it).
A sweep folder that holds another sweep (other configs or config contents (sha256; a zoo:NAME's
not), grid or its key order, seeds or overrides) is refused. The exit status is 1 when a run
failed, 130 when interrupted.

Before anything is written, each ``--config`` must be a YAML mapping of options (or a zoo
entry), ``--out`` a folder that can be written, and the first run's whole config (the configs,
its sweep_run.yaml, the overrides) must parse with fit's own parser (parsing only: nothing is
built, no data read); otherwise one ``error:`` line names the file, option or key (exit 2).

``--print_commands`` removes nothing: it writes sweep.json and each unfinished run's
sweep_run.yaml and prints its command (a fit overwrites what the folder holds), leaving out runs
a sweep runs now. Run the lines from this directory, e.g. as a SLURM array; a later plain sweep
skips what they finished, but redoes a run one of them is still running (they write no
running.json): start it once they have ended.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
from pathlib import Path

import yaml

from ttczoo.cli.arguments import CommandParser, output_folder, yaml_config
from ttczoo.cli.errors import USAGE, UserError
from ttczoo.sweep import (
    Sweep,
    SweepError,
    linked_key,
    parse_grid,
    parse_seeds,
    pending_commands,
    run_sweep,
)

__all__ = ["check_config", "check_first_run_parses", "main"]

PROG = "python -m ttczoo sweep"
HINT = f"{PROG} --help lists the options"


def _parser() -> CommandParser:
    p = CommandParser(
        prog=PROG,
        description=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        usage="%(prog)s --config C [--config C2] --grid KEY=V1,V2,... [--seeds 0,1,2] "
        "[--out DIR] [--print_commands] [OVERRIDES...]",
        allow_abbrev=False,  # an override such as --o... must not be taken for --out
    )
    p.add_argument(
        "--config",
        action="append",
        required=True,
        metavar="C",
        help="a config of fit (or zoo:NAME); several: later ones win, as for fit",
    )
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="a dotted config key and its values (YAML scalars); several: their product",
    )
    p.add_argument("--seeds", default=None, help="one run per point and seed, e.g. 0,1,2")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="the sweep folder (default runs/sweeps/<stem of the last --config>)",
    )
    p.add_argument(
        "--print_commands",
        action="store_true",
        help="print each unfinished run's command (one a line) instead of running it; "
        "removes nothing",
    )
    p.add_argument(
        "--wandb",
        choices=("true", "false"),
        default="false",
        help="also log each run to offline wandb in its folder, grouped by sweep (default false)",
    )
    p.add_argument(
        "--verbose", action="store_true", help="stream each run's output too (always in log.txt)"
    )
    return p


def _stem(config: str) -> str:
    return config.removeprefix("zoo:") if config.startswith("zoo:") else Path(config).stem


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _usage(message: str) -> UserError:
    return UserError(message, hint=HINT, code=USAGE)


def check_config(config: str) -> None:
    """Raise a usage error unless ``config`` is a zoo entry or a file holding a YAML mapping of
    options (not a folder, text that is no YAML, a lone word, a list, an empty file)."""
    if config.startswith("zoo:"):
        import ttczoo.zoo

        try:
            ttczoo.zoo.info(config.removeprefix("zoo:"))
        except ttczoo.zoo.ZooError as e:
            raise UserError(f"--config {config}: {e}", code=USAGE) from None
        return
    yaml_config(config)


def _culprit(message: str, sweep: Sweep) -> str:
    """The option that a parse error's message quotes: a grid key, an override or else the
    configs."""
    quoted = set(re.findall(r"['\"]([\w.]+)['\"]", message) + re.findall(r"--([\w.]+)", message))
    for key in sweep.grid:
        if any(q == key or q.startswith(key + ".") for q in quoted):
            return f"--grid {key}"
    for arg in sweep.overrides:
        key = arg[2:].partition("=")[0] if arg.startswith("--") else None
        if key and any(q == key or q.startswith(key + ".") for q in quoted):
            return f"--{key}"
    return "--config " + " --config ".join(sweep.configs)


def check_first_run_parses(sweep: Sweep) -> None:
    """Raise a usage error naming the key when fit's parser refuses the first run's config
    (the configs, its sweep_run.yaml and the overrides): before a sweep folder is written for
    a grid no run of which can start. Parsing only: no class is built, no data read."""
    import ttczoo.zoo
    from ttczoo.cli.train import check_training_args

    run = sweep.runs[0]
    configs = [a for c in sweep.configs for a in ("--config", c)]
    own = yaml.safe_dump(sweep.run_config(run), sort_keys=False)
    try:
        check_training_args(["fit", *configs, "--config", own, *sweep.overrides])
    except UserError as e:
        raise UserError(
            f"{_culprit(e.message, sweep)}: fit refuses the sweep's first run "
            f"({run.label}): {e.message}",
            hint=f"python -m ttczoo fit --help lists the keys; {HINT}",
            code=USAGE,
        ) from None
    except ttczoo.zoo.ZooError as e:  # a zoo: config whose entry cannot be read
        raise UserError(str(e)) from None


def main(argv: list[str] | None = None) -> None:
    """Run ``python -m ttczoo sweep`` with ``argv`` (the arguments after ``sweep``)."""
    args, overrides = _parser().parse_known_args(argv)
    if overrides and not overrides[0].startswith("--"):
        raise _usage(f"unexpected argument {overrides[0]!r} (overrides are --key value)")
    configs = [c if c.startswith("zoo:") else os.path.normpath(c) for c in args.config]
    for config in configs:
        check_config(config)
    try:
        grid = parse_grid(args.grid)
        sweep = Sweep(
            out=args.out or Path("runs", "sweeps", _stem(configs[-1])),
            configs=tuple(configs),
            grid=grid,
            seeds=None if args.seeds is None else tuple(parse_seeds(args.seeds)),
            overrides=tuple(overrides),
            wandb=args.wandb == "true",
        )
    except SweepError as e:
        raise _usage(str(e)) from None
    output_folder("--out", sweep.out)
    check_first_run_parses(sweep)  # before sweep.json ties the folder to this grid
    for spec in args.grid:
        key = spec.partition("=")[0].strip()
        if linked_key(key) != key:
            print(
                f"note: --grid {key} sweeps {linked_key(key)} (the data follows the model)",
                file=sys.stderr,
            )
    if args.print_commands:
        print_commands(sweep)
        return
    # A closed terminal or a scheduler's SIGTERM stops the running fit too, as Ctrl-C does.
    previous = {s: signal.signal(s, _interrupt) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        failed = run_sweep(sweep, verbose=args.verbose)
    except SweepError as e:
        raise SystemExit(f"error: {e}") from None
    except KeyboardInterrupt:
        raise SystemExit(130) from None
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    if failed:
        raise SystemExit(1)


def print_commands(sweep: Sweep) -> None:
    """``--print_commands``: each unfinished run's command on stdout, notes on stderr."""
    try:
        commands, notes = pending_commands(sweep)
    except SweepError as e:
        raise SystemExit(f"error: {e}") from None
    for command in commands:
        print(command)
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    print(f"{len(commands)} of {len(sweep.runs)} runs unfinished in {sweep.out}", file=sys.stderr)
