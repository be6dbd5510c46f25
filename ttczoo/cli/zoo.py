"""``python -m ttczoo zoo ...``: list, inspect, fetch, verify, publish and import zoo entries.

zoo list                         entries: kind, frames, parameters, test MAE, licence
zoo show NAME                    the manifest, where its file is, the bucket table
zoo config NAME                  the entry as a config (what --config zoo:NAME reads)
zoo get NAME                     fetch into $TTCZOO_HOME/zoo and verify (shipped: verify)
zoo verify                       re-hash every shipped and cached file
zoo add CKPT --name NAME ...     a run's checkpoint -> zoo/NAME.safetensors + manifest,
                                 metrics from a test run of the written file
zoo calibrate NAME               fit the interval level and alarm threshold on validation,
                                 re-test, rewrite the manifest (the weights stay)
zoo import nearcollision FILE [--mean 2.98]   the paper's weights -> the cache
zoo table [--write README.md | --check README.md]   the README's zoo table
"""

from __future__ import annotations

import difflib
import os
import sys
from pathlib import Path

from ttczoo.cli.arguments import run_cli
from ttczoo.cli.errors import DATA, USAGE, UserError
from ttczoo.zoo import core
from ttczoo.zoo.errors import ZooError

__all__ = ["main"]


def list_entries() -> None:
    """The entries and their metrics, from the manifests."""
    from ttczoo.zoo.table import text_table

    skipped: list[str] = []
    print(text_table(core.manifests(skipped=skipped)))
    for problem in skipped:
        print(f"warning: skipped {problem}", file=sys.stderr)


def _where(manifest) -> str:
    try:
        path = core.entry_file(manifest, download=False)
    except ZooError as e:
        return f"not available locally: {e}"
    return f"{path} (sha256 verified)"


def _seconds(value: float | None, digits: int = 4) -> str:
    """A metric in seconds; "-" for the null a diverged run publishes."""
    return "-" if value is None else f"{value:.{digits}f}"


def show(name: str) -> None:
    """One entry's manifest, where its file is, and its bucket table.

    Args:
        name: The entry (``zoo list`` names them).
    """
    manifest = core.info(name)
    print(f"# {manifest.source}")
    if manifest.migrated_from:
        print(f"# read from format {manifest.migrated_from}, shown in the current format")
    print(manifest.to_yaml().rstrip())
    print(f"\nfile: {_where(manifest)}")
    try:
        record = core.import_record(manifest) if manifest.needs_import else None
    except ZooError as e:  # show the rest of the entry all the same
        record = None
        print(f"import record: {e}")
    if record:
        print(f"imported from {record.get('source')}")
        mean, listed = record.get("mean"), manifest.model.get("target_mean")
        if mean is not None and listed is not None and abs(float(mean) - float(listed)) > 1e-9:
            print(
                f"  with --mean {float(mean):g}: the weights' target mean is {float(mean):g} s, "
                f"not the manifest's {float(listed):g} s; loading uses the weights'"
            )
    metrics = manifest.metrics
    if metrics and metrics.get("buckets"):
        print(
            f"\ntest MAE by horizon bucket ({metrics['benchmark']}, {metrics['samples']} windows)"
        )
        print(f"{'bucket (s)':>10}  {'samples':>7}  {'MAE (s)':>8}")
        for label, b in metrics["buckets"].items():
            mae = "-" if b["mae_s"] is None else f"{b['mae_s']:.3f}"
            print(f"{label:>10}  {b['samples']:>7}  {mae:>8}")
        print(f"{'all':>10}  {metrics['samples']:>7}  {_seconds(metrics['mae_s'], 3):>8}")


def config(name: str) -> None:
    """The entry as a config: its architecture and ``init_weights: zoo:NAME``.

    ``python -m ttczoo test --config zoo:NAME ...`` reads the same; save it to edit it
    (``zoo config NAME > entry.yaml``).

    Args:
        name: A ttcnet entry.
    """
    print(core.entry_config_yaml(name), end="")


def get(name: str, *, no_progress: bool = False) -> None:
    """Fetch an entry into the cache (or find its shipped file) and verify it.

    Args:
        name: The entry.
        no_progress: No progress bar.
    """
    path = core.get(name, progress=not no_progress)
    print(f"{name}: {path} (sha256 verified)")


def verify() -> None:
    """Re-hash every shipped and cached file."""
    rows = core.verify()
    bad = 0
    for name, path, status in rows:
        print(
            f"{name:<34} {status:<8} {path or ''}"
            if status in ("ok", "missing")
            else f"{name:<34} {status}"
        )
        bad += status not in ("ok", "missing")
    if bad:
        raise UserError(
            f"{bad} file(s) failed verification (listed above)",
            hint="python -m ttczoo zoo get NAME fetches a deleted copy again",
        )


def _check_benchmark(benchmark: str | None) -> None:
    """A ``--benchmark`` that names none is a usage error, before any checkpoint is read."""
    if benchmark is None:
        return
    from ttczoo.world.benchmark import get_benchmark

    try:
        get_benchmark(benchmark)
    except KeyError as e:
        raise UserError(f"--benchmark {benchmark}: {e.args[0]}", code=USAGE) from None


def add(
    checkpoint: Path,
    *,
    name: str,
    description: str,
    licence: str = "CC-BY-4.0",
    citation: str = "ttczoo (trained by its authors)",
    zoo_dir: Path | None = None,
    config: str | None = None,
    benchmark: str | None = None,
    batch_size: int = 64,
    num_workers: int = 0,
    overwrite: bool = False,
    no_progress: bool = False,
) -> None:
    """Publish a run's checkpoint; its metrics come from a test run of the written file.

    Args:
        checkpoint: The run's ``.ckpt``.
        name: ``architecture.tag``, e.g. ``resnet8_concat6.synth``.
        description: One line for the tables.
        licence: The weights' licence.
        citation: How to cite them.
        zoo_dir: Where to write (default: the first zoo folder).
        config: The training config to cite (default: the run's saved config.yaml).
        benchmark: Test on this benchmark (``ttc-synth``), not the run's data.
        batch_size: Test batch size.
        num_workers: Test loader workers.
        overwrite: Replace an entry of that name.
        no_progress: No progress bar.
    """
    from ttczoo.publish import add_checkpoint

    _check_benchmark(benchmark)
    manifest = add_checkpoint(
        checkpoint,
        name=name,
        description=description,
        licence=licence,
        citation=citation,
        zoo_dir=zoo_dir,
        config=config,
        benchmark=benchmark,
        batch_size=batch_size,
        num_workers=num_workers,
        progress=not no_progress,
        overwrite=overwrite,
    )
    m = manifest.metrics
    print(f"wrote {manifest.source} and {manifest.source.parent / manifest.file['path']}")
    print(
        f"test MAE {_seconds(m['mae_s'])} ± {_seconds(m.get('std_s'))} s on {m['benchmark']} "
        f"({m['samples']} windows)"
    )
    _print_uncertainty(m)


def _print_uncertainty(m: dict) -> None:
    """The entry's interval coverage before/after calibration and its detection figures."""
    if m.get("coverage90") is not None and m.get("coverage90_calibrated") is not None:
        print(
            f"90% interval covers {m['coverage90']:.1%} of test targets before calibration, "
            f"{m['coverage90_calibrated']:.1%} after"
        )
    det = m.get("detection")
    if det:
        print(
            f"near collision within the horizon: AUROC {_seconds(det['auroc'], 3)}, AP "
            f"{_seconds(det['average_precision'], 3)}; at threshold {_seconds(det['threshold'], 3)}"
            f" recall {_seconds(det['recall'], 3)}, {_seconds(det['false_alarms_per_min'], 2)} "
            "false alarms per minute of event-free video"
        )


def calibrate(
    name: str,
    *,
    benchmark: str | None = None,
    batch_size: int = 64,
    num_workers: int = 0,
    no_progress: bool = False,
) -> None:
    """Fit an entry's calibrated 90 % interval and alarm threshold on validation; re-test.

    The entry's weights stay as they are; its manifest gains ``model.calibrated_level`` and
    ``model.event_threshold`` (where its head has them) and the test figures with them.

    Args:
        name: The entry (a gaussian, bins or hazard head).
        benchmark: Calibrate on this benchmark's validation split (default: its own).
        batch_size: Batch size of the runs.
        num_workers: Loader workers.
        no_progress: No progress bar.
    """
    from ttczoo.publish import calibrate_entry

    _check_benchmark(benchmark)
    manifest = calibrate_entry(
        name,
        benchmark=benchmark,
        batch_size=batch_size,
        num_workers=num_workers,
        progress=not no_progress,
    )
    m = manifest.metrics
    print(f"wrote {manifest.source}")
    print(f"test MAE {_seconds(m['mae_s'])} s on {m['benchmark']} ({m['samples']} windows)")
    _print_uncertainty(m)


def import_nearcollision(file: Path, *, mean: float | None = None, name: str | None = None) -> None:
    """Convert the paper's weights (multi-stream VGG-16 or VOC VGG-16) into the zoo cache.

    Args:
        file: The authors' ``.pth`` as downloaded.
        mean: Training mean of the labels, seconds (the authors' code: 2.98).
        name: The entry (default: the one of the file's layout).
    """
    from ttczoo.publish import import_nearcollision as convert

    manifest, path = convert(file, mean=mean, name=name)
    print(f"imported {file} as {manifest.name}: {path}")
    print(f"load it with ttczoo.zoo.load({manifest.name!r}) or --config zoo:{manifest.name}")


def table(*, write: Path | None = None, check: Path | None = None) -> None:
    """The README's zoo table, from the manifests.

    Args:
        write: Replace the table in this file.
        check: Fail unless the table in this file is up to date.
    """
    from ttczoo.zoo.table import markdown_table, replace_readme_table

    if write is not None and check is not None:
        raise ZooError("give --write or --check, not both")
    text_of_table = markdown_table(core.manifests(strict=True))
    target = write or check
    if target is None:
        print(text_of_table)
        return
    try:
        text = Path(target).read_text()
        new = replace_readme_table(text, text_of_table, source=target)
    except (OSError, ValueError) as e:
        raise ZooError(str(e)) from e
    if check is not None:
        if new != text:
            raise UserError(
                f"{target}: the zoo table is out of date",
                hint=f"python -m ttczoo zoo table --write {target}",
            )
        print(f"{target}: zoo table up to date")
    elif new != text:
        Path(target).write_text(new)
        print(f"{target}: zoo table updated")


COMMANDS = {
    "list": list_entries,
    "show": show,
    "config": config,
    "get": get,
    "verify": verify,
    "add": add,
    "calibrate": calibrate,
    "import": {"nearcollision": import_nearcollision},
    "table": table,
}


def main(argv: list[str] | None = None) -> None:
    """Run ``zoo`` with ``argv`` (the arguments after ``zoo``).

    A zoo error (an unknown entry, a file that fails its hash, a checkpoint that is none) or a
    failed write is one ``error:`` line, exit 1; a bad command or option exits 2.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: python -m ttczoo zoo COMMAND ...   (COMMAND --help for its options)")
        print("\n".join(__doc__.split("\n\n", 1)[1].strip().splitlines()))
        if not argv:  # no command is a usage error, as for the other tools; --help is not
            raise SystemExit(USAGE)
        return
    command = argv[0]
    if command not in COMMANDS:
        close = difflib.get_close_matches(command, list(COMMANDS), n=1)
        raise UserError(
            f"unknown zoo command {command!r}" + (f"; did you mean {close[0]}?" if close else ""),
            hint=f"the commands: {', '.join(COMMANDS)} (python -m ttczoo zoo --help)",
            code=USAGE,
        )
    try:
        # One parser per command: a command called "config" would clash with the --config
        # option that jsonargparse gives a parser of several commands.
        run_cli(COMMANDS[command], argv[1:], prog=f"python -m ttczoo zoo {command}")
        sys.stdout.flush()
    except ZooError as e:
        raise UserError(str(e), code=DATA) from None
    except BrokenPipeError:  # `zoo list | head`: the reader left, which is not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(0) from None
    except OSError as e:  # a write that failed (a full disk), a folder that cannot be made
        from ttczoo.models.weights import describe_os_error

        raise UserError(describe_os_error(e), code=DATA) from None
