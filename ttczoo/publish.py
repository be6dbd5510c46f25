"""Publishing into the zoo: a run's checkpoint -> safetensors + manifest, metrics computed.

zoo add run.ckpt --name NAME ──► zoo/NAME.safetensors + zoo/NAME.yaml
    the weights are written first; the metrics are those of a test run *from the written
    file* on the checkpoint's data (its source's test split, or a named benchmark's), so they
    are reproducible by ``python -m ttczoo test --config zoo:NAME --data.source ...`` and never
    typed. Both files are staged under hidden names (``.NAME.*.staged``) and renamed into place
    only when everything worked, the manifest last: an error, a full disk or Ctrl-C leaves the
    zoo (and an entry being replaced) as it was.

zoo import nearcollision FILE --mean 2.98 ──► $TTCZOO_HOME/zoo/<entry>/<entry>.safetensors
    the authors' multi-stream VGG-16 checkpoint, or their VOC-fine-tuned VGG-16 (told apart
    by their keys), converted into the cache; the entry then loads by name.

This sits beside the command line, above everything it composes: it runs a test (the module, a
trainer, the data) and writes into the zoo. The zoo itself imports the models only.
"""

from __future__ import annotations

import contextlib
import inspect
import os
import subprocess
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

import ttczoo
from ttczoo.data.partial import sigterm_as_exit
from ttczoo.models.weights import describe_os_error
from ttczoo.task import FPS
from ttczoo.zoo.core import (
    ARCHITECTURE_KEYS,
    FITTED_KEYS,
    architecture_of,
    build_model,
    cached_file,
    fitted_of,
    info,
    load_into,
    record_import,
    zoo_dirs,
)
from ttczoo.zoo.errors import ZooError
from ttczoo.zoo.manifest import NAME_RE, Manifest, read_manifest, validate, write_manifest
from ttczoo.zoo.store import sha256_file

__all__ = [
    "add_checkpoint",
    "calibrate_entry",
    "evaluate_entry",
    "import_nearcollision",
    "save_safetensors",
    "source_from_config",
    "ttcnet_manifest",
]


def save_safetensors(
    state: dict[str, Tensor], path: Path, metadata: dict[str, str] | None = None
) -> tuple[str, int]:
    """Write ``state`` as safetensors (atomically); return its sha256 and size.

    Keep ``metadata`` to one key: safetensors writes several in no fixed order, and the same
    weights would then hash differently from one write to the next.

    Raises:
        ZooError: The write failed (a full disk), naming the file; nothing is left of it.
    """
    try:
        return _write_safetensors(state, path, metadata)
    except OSError as e:
        raise ZooError(describe_os_error(e)) from e


def _write_safetensors(
    state: dict[str, Tensor], path: Path, metadata: dict[str, str] | None
) -> tuple[str, int]:
    from ttczoo.models.weights import write_weights

    path = write_weights(state, path, metadata, safetensors=True)
    return sha256_file(path), path.stat().st_size


def _git_commit() -> str | None:
    root = Path(__file__).resolve().parents[1]
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if sha.returncode != 0:
        return None
    return sha.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def _input_fields(spec, fps: float | None = FPS, frame_stride: int = 1) -> dict[str, Any]:
    """A manifest's ``input`` section for a backbone's ``InputSpec``."""
    return {
        "image_size": list(spec.image_size),
        "fps": None if fps is None else float(fps),
        "frame_stride": int(frame_stride),
        "channels": spec.channels,
        "channel_order": "rgb" if spec.channels == 3 else "gray",
        "mean": [round(m, 6) for m in spec.mean],
        "std": [round(s, 6) for s in spec.std],
    }


def _architecture(hp: dict[str, Any], net) -> dict[str, Any]:
    """The entry's model config: the run's architecture, with the input size it was built at."""
    from ttczoo.models import BACKBONES

    arch = {k: hp.get(k) for k in ARCHITECTURE_KEYS}
    for key in ("backbone_args", "fuser_args", "head_args"):
        arch[key] = dict(arch[key] or {})
    if "image_size" in BACKBONES.accepted_kwargs(arch["backbone"]):
        arch["backbone_args"]["image_size"] = int(net.input_spec.image_size[0])
    arch["num_frames"] = int(net.num_frames)
    arch["horizon_s"] = float(arch["horizon_s"])
    return arch


def ttcnet_manifest(
    net,
    *,
    name: str,
    description: str,
    architecture: dict[str, Any],
    fps: float,
    frame_stride: int,
    file_name: str,
    sha256: str,
    size: int,
    licence: str,
    citation: str,
    trained_on: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The fields of a ``ttcnet`` manifest for a built ``TTCNet`` and its model config."""
    return {
        "name": name,
        "description": description,
        "kind": "ttcnet",
        "model": {
            **{k: architecture[k] for k in ARCHITECTURE_KEYS},
            "target_mean": round(float(net.target_mean), 6),
            "parameters": sum(p.numel() for p in net.parameters()),
        },
        "input": _input_fields(net.input_spec, fps, frame_stride),
        "file": {"path": file_name, "sha256": sha256, "size": size, "format": "safetensors"},
        "trained_on": trained_on or {},
        "licence": licence,
        "citation": citation,
    }


def _round(x: float) -> float | None:
    return None if x != x else round(float(x), 4)


def _metrics(results: dict[str, Any], data_label: str, edges) -> dict[str, Any]:
    from ttczoo.metrics import bucket_label

    model, base = results["model"], results["constant_baseline"]
    out: dict[str, Any] = {
        "benchmark": data_label,
        "split": "test",
        "samples": int(model["count"]),
        "mae_s": _round(model["mae"]),
        "std_s": _round(model["std"]),
        "baseline_mae_s": _round(base["mae"]),
        "buckets": {},
    }
    for lo, hi in zip(edges[:-1], edges[1:]):
        label = bucket_label(lo, hi)
        out["buckets"][label] = {
            "mae_s": _round(model[f"mae_{label}"]),
            "samples": int(model[f"count_{label}"]),
        }
    if "coverage" in results:
        out["nll"] = _round(results["nll"])
        out["coverage90"] = _round(results["coverage"])
    events = results.get("events") or {}
    if "interval_coverage_calibrated" in events:
        out["coverage90_calibrated"] = _round(events["interval_coverage_calibrated"])
    if "c_index" in events:
        out["concordance"] = _round(events["c_index"])
    if "auroc" in events:
        out["detection"] = {
            "auroc": _round(events["auroc"]),
            "average_precision": _round(events["average_precision"]),
            "threshold": _round(events["threshold"]),
            "recall": _round(events["recall"]),
            "precision": _round(events["precision"]),
            "false_alarms_per_min": _round(events["false_alarms_per_min"]),
            "event_windows": int(events["positives"]),
            "event_free_windows": int(events["negatives"]),
            # Without a validation threshold the test picked its own (its recall is the target
            # by construction); EventDetection's target_recall is NaN when it was given one.
            "threshold_from": "test" if _round(events["target_recall"]) else "validation",
        }
    return out


def _entry_module(manifest: Manifest, weights: Path):
    """A TTCModule holding the net written at ``weights``, rebuilt as the manifest says."""
    from ttczoo.module import TTCModule
    from ttczoo.zoo.core import load_state

    m = manifest.model
    module = TTCModule(**architecture_of(m), **fitted_of(m), target_mean=float(m["target_mean"]))
    load_into(module.net, load_state(Path(weights), manifest.name), manifest, Path(weights))
    return module


def _trainer(progress: bool):
    import lightning as L

    return L.Trainer(
        accelerator="auto",
        devices=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=progress,
        enable_model_summary=False,
    )


def evaluate_entry(
    manifest: Manifest | dict[str, Any],
    weights: Path,
    datamodule,
    *,
    progress: bool = True,
) -> dict[str, Any]:
    """Test the net written at ``weights`` (as the manifest rebuilds it) on ``datamodule``.

    Returns:
        ``TTCModule.test_results``: ``model``, ``constant_baseline`` and, for heads with a
        variance, ``nll`` and ``coverage``.
    """
    manifest = manifest if isinstance(manifest, Manifest) else Manifest(manifest)
    module = _entry_module(manifest, weights)
    _trainer(progress).test(module, datamodule=datamodule, verbose=False)
    results = getattr(module, "test_results", None)
    if results is None:
        raise ZooError(f"zoo entry {manifest.name!r}: the test split has no windows with a target")
    return results


def fit_on_validation(
    manifest: Manifest | dict[str, Any], weights: Path, datamodule, *, progress: bool = True
) -> dict[str, float]:
    """What validation fits for the net at ``weights``: its calibrated interval level and
    alarm threshold (:data:`FITTED_KEYS`, those its head has); empty for a head with neither,
    or without a validation split."""
    manifest = manifest if isinstance(manifest, Manifest) else Manifest(manifest)
    module = _entry_module(manifest, weights)
    head = module.net.head
    if not (head.has_variance or head.has_event) or not datamodule.split_names().get("val"):
        return {}
    _trainer(progress).validate(module, datamodule=datamodule, verbose=False)
    fitted = {k: getattr(module, k) for k in FITTED_KEYS}
    # Unrounded: the threshold is a validation score itself, and rounding it up could un-flag
    # the positive that makes the recall (YAML floats round-trip exactly).
    return {k: float(v) for k, v in fitted.items() if v is not None}


def split_mae(
    manifest: Manifest | dict[str, Any],
    weights: Path,
    datamodule,
    split: str,
    *,
    progress: bool = True,
) -> tuple[float, int] | None:
    """MAE (s) and window count of the net at ``weights`` on ``split`` (its evaluation
    windows, no augmentation); None when the split has no window with a target."""
    manifest = manifest if isinstance(manifest, Manifest) else Manifest(manifest)
    if not datamodule.split_names().get(split):
        return None
    datamodule.predict_split = split
    outputs = _trainer(progress).predict(_entry_module(manifest, weights), datamodule=datamodule)
    pred = torch.cat([o["ttc_s_pred"] for o in outputs])
    target = torch.cat([o["ttc_s"] for o in outputs])
    known = torch.isfinite(target)
    if not known.any():
        return None
    return float((pred[known] - target[known]).abs().mean()), int(known.sum())


def source_from_config(config: dict[str, Any]):
    """A data source from its ``{class_path, init_args}`` (as checkpoints record it)."""
    from jsonargparse import ArgumentParser

    from ttczoo.data.sources import ClipSource

    parser = ArgumentParser(exit_on_error=False)
    parser.add_argument("--source", type=ClipSource)
    return parser.instantiate(parser.parse_object({"source": config})).source


def _data_label(source) -> str:
    definition = getattr(source, "definition", None)  # a Benchmark names itself
    if definition is not None:
        return definition.label
    config = source.config()
    args = ", ".join(f"{k}={v}" for k, v in config["init_args"].items())
    return f"{config['class_path'].rsplit('.', 1)[-1]}({args})"


@sigterm_as_exit()  # SIGTERM (a scheduler, `kill`) cleans up the staged files as Ctrl-C does
def add_checkpoint(
    checkpoint: Path | str,
    *,
    name: str,
    description: str,
    licence: str,
    citation: str,
    zoo_dir: Path | str | None = None,
    config: str | None = None,
    benchmark: str | None = None,
    batch_size: int = 64,
    num_workers: int = 0,
    progress: bool = True,
    overwrite: bool = False,
) -> Manifest:
    """Turn a Lightning checkpoint of a TTCModule run into a zoo entry.

    Args:
        checkpoint: The run's ``.ckpt`` (read with ``weights_only=True``).
        name: Entry name, ``architecture.tag`` (e.g. ``resnet8_concat6.synth``).
        description, licence, citation: Manifest fields.
        zoo_dir: Where the manifest and the safetensors file go (default the first zoo folder).
        config: The training config to cite (default the run's saved ``config.yaml`` if found).
        benchmark: Test on this benchmark instead of the checkpoint's data source.
        batch_size, num_workers: For the test run.
        overwrite: Replace an existing entry of that name.

    Returns:
        The written manifest, metrics filled from the test run.
    """
    from ttczoo.data.datamodule import ClipDataModule
    from ttczoo.metrics import whole_second_edges
    from ttczoo.models import create_model
    from ttczoo.models.checkpoint import read_checkpoint
    from ttczoo.module import without_weight_files
    from ttczoo.world import Benchmark

    checkpoint = Path(checkpoint)
    if "." not in name or not NAME_RE.fullmatch(name):  # it names files: no path, no glob
        raise ZooError(
            f"zoo entry name {name!r} must look like architecture.tag (letters, digits, '_.+-')"
        )
    if not checkpoint.is_file():
        what = "is a folder, not a checkpoint file" if checkpoint.is_dir() else "no such file"
        raise ZooError(f"checkpoint {checkpoint}: {what}")
    try:
        ckpt = read_checkpoint(checkpoint)
    except (OSError, ValueError) as e:  # another format, truncated, or a pickle that runs code
        raise ZooError(str(e)) from None
    hp = ckpt.get("hyper_parameters")
    if not isinstance(hp, dict) or "backbone" not in hp:
        raise ZooError(f"{checkpoint}: not a TTCModule checkpoint (no model hyper_parameters)")
    hp = without_weight_files(hp)  # the entry's weights are its own file
    dm_hp = dict(ckpt.get("datamodule_hyper_parameters") or {})
    trained = source_from_config(dm_hp["source"]) if isinstance(dm_hp.get("source"), dict) else None
    if benchmark is None and trained is None:
        raise ZooError(
            f"{checkpoint}: holds no data source in its hyperparameters; pass benchmark="
        )
    folder = Path(zoo_dir) if zoo_dir is not None else zoo_dirs()[0]
    manifest_path = folder / f"{name}.yaml"
    if manifest_path.exists() and not overwrite:
        raise ZooError(
            f"{manifest_path} exists; pass overwrite=True (--overwrite true) to replace it"
        )
    net = create_model(**architecture_of(hp))
    try:
        net.load_weights(ckpt["state_dict"])
    except ValueError as e:
        raise ZooError(
            f"{checkpoint}: its net.* weights do not fit the architecture its hyperparameters "
            f"describe ({hp['backbone']} + {hp['fuser']} + {hp['head']}): {e}"
        ) from None
    # A benchmark named here is rendered as the net reads it: the same windows at its size.
    source = (
        trained if benchmark is None else Benchmark(benchmark).at_size(net.input_spec.image_size[0])
    )
    weights = folder / f"{name}.safetensors"
    # Written beside the entry under a temporary name, tested from there, and moved into place
    # with the manifest: a failed test leaves the zoo (and an entry being replaced) as it was.
    _remove_leftovers(folder, name)
    staged = _staged(weights)
    try:
        sha, size = _write_safetensors(net.state_dict(), staged, {"ttczoo_entry": name})
    except OSError as e:
        raise not_published(name, e) from e
    if config is None:
        saved = checkpoint.parent.parent / "config.yaml"
        config = str(saved) if saved.is_file() else None
    trained_on = {
        "data": _data_label(trained) if trained is not None else "unknown",
        "config": config,
        "checkpoint": checkpoint.name,
        "epochs": int(ckpt.get("epoch", -1)) + 1,
        "ttczoo_version": ttczoo.__version__,
        "commit": _git_commit(),
    }
    data = ttcnet_manifest(
        net,
        name=name,
        description=description,
        architecture=_architecture(hp, net),
        fps=float(dm_hp.get("fps", FPS)),
        frame_stride=int(dm_hp.get("frame_stride", 1)),
        file_name=weights.name,
        sha256=sha,
        size=size,
        licence=licence,
        citation=citation,
        trained_on=trained_on,
    )
    validate(data, manifest_path)
    accepted = inspect.signature(ClipDataModule.__init__).parameters
    dm_args = {k: v for k, v in dm_hp.items() if k in accepted and k != "source"}
    dm_args.update(batch_size=batch_size, num_workers=num_workers)
    datamodule = ClipDataModule(source, **dm_args)
    edges = hp.get("bucket_edges") or whole_second_edges(float(hp["horizon_s"]))
    edges = [float(e) for e in edges]
    try:
        # Calibration and threshold come from validation, then the test run uses them.
        for key in FITTED_KEYS:
            data["model"].pop(key, None)
        data["model"].update(fit_on_validation(data, staged, datamodule, progress=progress))
        results = evaluate_entry(data, staged, datamodule, progress=progress)
        data["metrics"] = _metrics(results, _data_label(source), edges)
        data["metrics"].update(
            _reference_metrics(data, staged, source, dm_args, datamodule, progress=progress)
        )
        validate(data, manifest_path)
        publish_entry(data, staged, manifest_path)
    finally:
        staged.unlink(missing_ok=True)
    return read_manifest(manifest_path)


def _staged(path: Path) -> Path:
    """A hidden name beside ``path`` for what is not published yet (``zoo list`` reads only
    ``*.yaml``; the process id keeps two runs apart)."""
    return path.with_name(f".{path.name}.{os.getpid()}.staged")


def _remove_leftovers(folder: Path, name: str) -> None:
    """Remove what an ``add`` of ``name`` killed midway left (``kill -9`` runs no cleanup):
    its staged files and a replaced entry's backups, all hidden; the entry stays as it was."""
    for file in (f"{name}.safetensors", f"{name}.yaml"):
        # ".F.PID.staged" and ".F.PID.old", and write_atomically's ".F.PID.tmp" of F and of
        # its staged copy ("..F.PID.staged.PID.tmp")
        for pattern in (f".{file}.*.staged", f".{file}.*.old", f".{file}.*.tmp", f"..{file}.*"):
            for leftover in folder.glob(pattern):
                leftover.unlink(missing_ok=True)


def publish_entry(data: dict[str, Any], staged_weights: Path, manifest_path: Path) -> None:
    """Move tested weights and their manifest into the zoo: all or nothing.

    The manifest is written beside the weights under a hidden name first (a full disk fails
    here, before anything moved); then the entry being replaced, if any, is set aside, the
    weights and the manifest are renamed into place (the manifest last: an entry exists once
    its manifest does) and what was set aside is deleted. A failure in between puts every file
    back where it was.

    Raises:
        ZooError: A write or rename failed (named); the zoo is as it was.
    """
    weights = manifest_path.with_name(str(data["file"]["path"]))
    staged_manifest = _staged(manifest_path)
    set_aside = [p.with_name(f".{p.name}.{os.getpid()}.old") for p in (manifest_path, weights)]
    moves = [
        (manifest_path, set_aside[0]),
        (weights, set_aside[1]),
        (staged_weights, weights),
        (staged_manifest, manifest_path),
    ]
    done: list[tuple[Path, Path]] = []
    try:
        write_manifest(data, staged_manifest)
        for src, dst in moves:
            if src.exists():
                os.replace(src, dst)
                done.append((src, dst))
    except BaseException as e:  # Ctrl-C too: every file goes back
        for src, dst in reversed(done):
            with contextlib.suppress(OSError):
                os.replace(dst, src)
        if isinstance(e, OSError):
            raise not_published(data["name"], e) from e
        raise
    finally:
        staged_manifest.unlink(missing_ok=True)
    for old in set_aside:
        old.unlink(missing_ok=True)


def not_published(name: str, error: OSError) -> ZooError:
    """The error of a write or rename that failed while publishing (a full disk: ENOSPC)."""
    return ZooError(
        f"zoo entry {name!r} was not published: {describe_os_error(error)}; the zoo is as it was"
    )


def calibrate_entry(
    name: str,
    *,
    benchmark: str | None = None,
    batch_size: int = 64,
    num_workers: int = 0,
    progress: bool = True,
) -> Manifest:
    """Fit a published entry's calibrated interval level and alarm threshold on its
    benchmark's validation split, test it again and rewrite its manifest; the weights file is
    untouched (its hash stays).

    Args:
        name: The entry; its head must give an interval or an event probability.
        benchmark: Calibrate on this benchmark (default: the one its metrics name).
        batch_size, num_workers: For the validation and test runs.

    Raises:
        ZooError: For an entry without a benchmark or with nothing to calibrate, or when the
            test no longer reproduces the manifest's MAE (weights or data changed).
    """
    import copy

    from ttczoo.data.datamodule import ClipDataModule
    from ttczoo.metrics import whole_second_edges
    from ttczoo.world import Benchmark
    from ttczoo.zoo.core import entry_file

    manifest = info(name)
    label = benchmark or (manifest.metrics or {}).get("benchmark")
    if manifest.kind != "ttcnet" or manifest.source is None:
        raise ZooError(f"zoo entry {name!r}: only a whole TTCNet with a manifest file calibrates")
    if label is None:
        raise ZooError(f"zoo entry {name!r} names no benchmark in its metrics; pass benchmark=")
    weights = entry_file(manifest, download=False)
    head = _entry_module(manifest, weights).net.head
    if not (head.has_variance or head.has_event):
        raise ZooError(
            f"zoo entry {name!r}: its {manifest.model['head']!r} head gives neither an interval "
            "nor an event probability; there is nothing to calibrate"
        )
    datamodule = ClipDataModule(
        Benchmark(label).at_size(int(manifest.input["image_size"][0])),  # the net's own input
        num_frames=manifest.num_frames,
        frame_stride=int(manifest.input.get("frame_stride", 1)),
        horizon_s=float(manifest.model["horizon_s"]),
        fps=float(manifest.input.get("fps", FPS)),
        batch_size=batch_size,
        num_workers=num_workers,
        event_free_windows=head.has_event,
    )
    data = copy.deepcopy(manifest.data)
    for key in FITTED_KEYS:
        data["model"].pop(key, None)
    data["model"].update(fit_on_validation(data, weights, datamodule, progress=progress))
    results = evaluate_entry(data, weights, datamodule, progress=progress)
    edges = [float(e) for e in whole_second_edges(float(manifest.model["horizon_s"]))]
    metrics = _metrics(results, label, edges)
    old = copy.deepcopy(manifest.metrics or {})
    if old.get("benchmark") == label and old.get("mae_s") is not None:
        if abs(metrics["mae_s"] - old["mae_s"]) > 1e-3:
            raise ZooError(
                f"zoo entry {name!r}: the test gives MAE {metrics['mae_s']} s, not the manifest's "
                f"{old['mae_s']} s; its weights or {label} changed, so the calibration is not "
                "written"
            )
    if old.get("benchmark") == label:  # keep train/val MAE, baselines and held-out figures
        for key in ("nll", "coverage90", "coverage90_calibrated", "concordance", "detection"):
            old.pop(key, None)  # what this test measures, or no longer measures
        metrics = {**old, **metrics}
    data["metrics"] = metrics
    validate(data, manifest.source)
    try:
        write_manifest(data, manifest.source)
    except OSError as e:
        raise ZooError(f"zoo entry {name!r} was not recalibrated: {describe_os_error(e)}") from e
    return read_manifest(manifest.source)


def _reference_metrics(
    data: dict, weights: Path, source, dm_args: dict, datamodule, *, progress: bool
) -> dict[str, Any]:
    """What a reader needs beside an entry's test MAE: its MAE on the training and validation
    windows (overfitting), the tracking baselines on the same test windows, and, on a benchmark
    with a held-out style, the MAE there."""
    import dataclasses

    from ttczoo.data.datamodule import ClipDataModule

    out: dict[str, Any] = {}
    for split in ("train", "val"):
        got = split_mae(data, weights, ClipDataModule(source, **dm_args), split, progress=progress)
        if got is not None:
            out[f"{split}_mae_s"] = _round(got[0])
            out[f"{split}_samples"] = got[1]
    definition = getattr(source, "definition", None)
    if definition is None:  # the baselines read a synthetic world's ground truth
        return out
    from ttczoo.baselines import METHODS
    from ttczoo.baselines import evaluate as evaluate_baselines

    base = evaluate_baselines(datamodule, methods=tuple(METHODS))
    out["baselines"] = {name: _round(r["mae"]) for name, r in base.items()}
    if definition.held_out is not None and not source.held_out:
        held = ClipDataModule(dataclasses.replace(source, held_out=True), **dm_args)
        results = evaluate_entry(data, weights, held, progress=progress)
        model, const = results["model"], results["constant_baseline"]
        out["held_out"] = {
            "environments": list(definition.held_out.environments),
            "samples": int(model["count"]),
            "mae_s": _round(model["mae"]),
            "baseline_mae_s": _round(const["mae"]),
        }
    return out


def _is_voc_vgg(state: dict[str, Tensor]) -> bool:
    cls = state.get("classifier.6.weight")
    return "features.0.weight" in state and cls is not None and cls.shape[0] == 20


def import_nearcollision(
    file: Path | str, *, mean: float | None = None, name: str | None = None
) -> tuple[Manifest, Path]:
    """Convert a downloaded copy of the paper's weights into the zoo cache.

    The multi-stream VGG-16 (``rgb_net.*``, ``conv_layer.*``, ``final_layer.*``; needs the
    training ``mean``, 2.98 s in the authors' code) or the VOC-fine-tuned VGG-16 (a torchvision
    VGG-16 state dict with a 20-way classifier) is recognised by its keys; ``name`` defaults to
    the zoo entry of that layout.

    Returns:
        The entry's manifest and the converted file in the cache.
    """
    from ttczoo.convert.nearcollision import convert_nearcollision
    from ttczoo.models.weights import read_weights

    file = Path(file)
    if not file.is_file():
        raise ZooError(f"file to import not found: {file}")
    try:
        state = read_weights(file, what="the paper's")
    except ValueError as e:
        raise ZooError(f"{e}; import the authors' .pth file as downloaded") from e
    multi_stream = any(k.startswith("rgb_net.") for k in state)
    if _is_voc_vgg(state):
        kind_name = "vgg16_voc.nearcollision"
    elif multi_stream:
        kind_name = "msvgg16_concat6.nearcollision"
    else:
        sample = ", ".join(list(state)[:5])
        raise ZooError(
            f"{file}: neither of the paper's layouts (multi-stream VGG-16: rgb_net.*, "
            f"conv_layer.*, final_layer.*; VOC VGG-16: features.*, classifier.6 with 20 "
            f"classes); first keys: {sample}"
        )
    manifest = info(name or kind_name)
    if manifest.file.get("import", {}).get("converter") != "nearcollision":
        raise ZooError(
            f"zoo entry {manifest.name!r} is not imported with the nearcollision converter"
        )
    if manifest.kind == "ttcnet":
        if mean is None:
            mean = manifest.file["import"].get("mean")
        if mean is None:
            raise ZooError(f"{manifest.name}: give the training mean (--mean)")
        if not multi_stream:
            raise ZooError(f"{file} is the VOC VGG-16, not the multi-stream net of {manifest.name}")
        try:
            module = convert_nearcollision(state, mean=float(mean), source=str(file))
        except KeyError as e:  # KeyError's str() is the repr of its message
            raise ZooError(e.args[0] if e.args else str(e)) from e
        except ValueError as e:
            raise ZooError(str(e)) from e
        # The converter sized the net from the file: check it is the manifest's architecture
        # (built on the meta device: shapes only, no 24M-parameter allocation).
        with torch.device("meta"):
            expected = build_model(manifest)
        load_into(expected, module.state_dict(), manifest, file)
    else:
        if not _is_voc_vgg(state):
            raise ZooError(f"{file} is not the VOC VGG-16 that {manifest.name} holds")
        module = build_model(manifest)
        try:
            module.load_pretrained(state)
        except ValueError as e:
            raise ZooError(f"zoo entry {manifest.name!r}: {e}") from e
    target = cached_file(manifest)
    save_safetensors(module.state_dict(), target, {"ttczoo_entry": manifest.name})
    try:
        record_import(manifest, target, file, mean=mean)
    except OSError as e:  # no record: the file is unusable, so it goes too
        target.unlink(missing_ok=True)
        raise ZooError(
            f"zoo entry {manifest.name!r} was not imported: {describe_os_error(e)}"
        ) from e
    return manifest, target
