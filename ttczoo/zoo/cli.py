"""``python -m ttczoo zoo ...``: list, inspect, fetch, verify, publish and import zoo entries.

zoo list                         entries: kind, frames, parameters, test MAE, licence
zoo show NAME                    the manifest, where its file is, the bucket table
zoo get NAME                     fetch into $TTCZOO_HOME/zoo and verify (shipped: verify)
zoo verify                       re-hash every shipped and cached file
zoo add CKPT --name NAME ...     a run's checkpoint -> zoo/NAME.safetensors + manifest,
                                 metrics from a test run of the written file
zoo import nearcollision FILE [--mean 2.98]   the paper's weights -> the cache
zoo import dronet FILE.h5 --licence LICENSE   DroNet's Keras weights -> a shipped entry
zoo table [--write README.md | --check README.md]   the README's zoo table
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ttczoo.zoo import core
from ttczoo.zoo.errors import ZooError

__all__ = ["build_parser", "main"]


def _list(args: argparse.Namespace) -> None:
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


def _show(args: argparse.Namespace) -> None:
    manifest = core.info(args.name)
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


def _seconds(value: float | None, digits: int = 4) -> str:
    """A metric in seconds; "-" for the null a diverged run publishes."""
    return "-" if value is None else f"{value:.{digits}f}"


def _get(args: argparse.Namespace) -> None:
    path = core.get(args.name, progress=not args.no_progress)
    print(f"{args.name}: {path} (sha256 verified)")


def _verify(args: argparse.Namespace) -> None:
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
        raise SystemExit(f"{bad} file(s) failed verification")


def _add(args: argparse.Namespace) -> None:
    from ttczoo.zoo.publish import add_checkpoint

    manifest = add_checkpoint(
        args.checkpoint,
        name=args.name,
        description=args.description,
        licence=args.licence,
        citation=args.citation,
        zoo_dir=args.zoo_dir,
        config=args.config,
        benchmark=args.benchmark,
        batch_size=args.batch_size,
        num_workers=args.num_workers,
        progress=not args.no_progress,
        overwrite=args.overwrite,
    )
    m = manifest.metrics
    print(f"wrote {manifest.source} and {manifest.source.parent / manifest.file['path']}")
    print(
        f"test MAE {_seconds(m['mae_s'])} ± {_seconds(m.get('std_s'))} s on {m['benchmark']} "
        f"({m['samples']} windows)"
    )


def _import(args: argparse.Namespace) -> None:
    from ttczoo.zoo import publish

    if args.converter == "nearcollision":
        manifest, path = publish.import_nearcollision(args.file, mean=args.mean, name=args.name)
        print(f"imported {args.file} as {manifest.name}: {path}")
        print(f"load it with ttczoo.zoo.load({manifest.name!r})")
    else:
        if args.licence is None:
            raise ZooError("zoo import dronet needs --licence (DroNet's MIT licence text)")
        zoo_dir = args.zoo_dir or core.zoo_dirs()[0]
        manifest = publish.publish_dronet(args.file, zoo_dir, args.licence)
        print(
            f"wrote {manifest.source} and {manifest.file['path']} ({manifest.file['size']} bytes)"
        )


def _table(args: argparse.Namespace) -> None:
    from ttczoo.zoo.table import markdown_table, replace_readme_table

    table = markdown_table(core.manifests(strict=True))
    target = args.write or args.check
    if target is None:
        print(table)
        return
    try:
        text = Path(target).read_text()
        new = replace_readme_table(text, table, source=target)
    except (OSError, ValueError) as e:
        raise ZooError(str(e)) from e
    if args.check:
        if new != text:
            raise SystemExit(
                f"{target}: the zoo table is out of date; run zoo table --write {target}"
            )
        print(f"{target}: zoo table up to date")
    elif new != text:
        Path(target).write_text(new)
        print(f"{target}: zoo table updated")


def build_parser(prog: str = "python -m ttczoo zoo") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description="Published checkpoints by name.")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="the entries and their metrics").set_defaults(run=_list)
    p = sub.add_parser("show", help="one entry's manifest and file")
    p.add_argument("name")
    p.set_defaults(run=_show)
    p = sub.add_parser("get", help="fetch an entry into the cache and verify it")
    p.add_argument("name")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(run=_get)
    sub.add_parser("verify", help="re-hash every shipped and cached file").set_defaults(run=_verify)
    p = sub.add_parser("add", help="publish a run's checkpoint (metrics computed by a test run)")
    p.add_argument("checkpoint", type=Path)
    p.add_argument("--name", required=True, help="architecture.tag, e.g. resnet8_concat6.synth")
    p.add_argument("--description", required=True)
    p.add_argument("--licence", default="CC-BY-4.0")
    p.add_argument("--citation", default="ttczoo (trained by its authors)")
    p.add_argument("--zoo-dir", type=Path, default=None, help="default: the first zoo folder")
    p.add_argument("--config", default=None, help="training config to cite")
    p.add_argument("--benchmark", default=None, help="test on this benchmark, not the run's data")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--num-workers", type=int, default=0)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(run=_add)
    p = sub.add_parser("import", help="convert published weights into the zoo")
    p.add_argument("converter", choices=["nearcollision", "dronet"])
    p.add_argument("file", type=Path)
    p.add_argument("--mean", type=float, default=None, help="training mean, s (paper: 2.98)")
    p.add_argument("--name", default=None, help="entry (default: by the file's layout)")
    p.add_argument("--licence", type=Path, default=None, help="dronet: its licence file")
    p.add_argument("--zoo-dir", type=Path, default=None, help="dronet: where to write it")
    p.set_defaults(run=_import)
    p = sub.add_parser("table", help="the README's zoo table from the manifests")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--write", type=Path, default=None)
    group.add_argument("--check", type=Path, default=None)
    p.set_defaults(run=_table)
    return parser


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        args.run(args)
        sys.stdout.flush()
    except ZooError as e:
        raise SystemExit(f"error: {e}") from None
    except BrokenPipeError:  # `zoo list | head`: the reader left, which is not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(0) from None
