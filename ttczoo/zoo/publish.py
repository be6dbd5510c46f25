"""Publishing into the zoo: a run's checkpoint -> safetensors + manifest, metrics computed.

zoo add run.ckpt --name NAME ──► zoo/NAME.safetensors + zoo/NAME.yaml
    the weights are written first; the metrics are those of a test run *from the written
    file* on the checkpoint's data (its benchmark's test split), so they are reproducible
    by ``python -m ttczoo test --model.zoo NAME --data.benchmark ...`` and never typed.

zoo import nearcollision FILE --mean 2.98 ──► $TTCZOO_HOME/zoo/<entry>/<entry>.safetensors
    the authors' multi-stream VGG-16 checkpoint, or their VOC-fine-tuned VGG-16 (told apart
    by their keys), converted into the cache; the entry then loads by name.
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

import ttczoo
from ttczoo.zoo.core import _fit as fit_state
from ttczoo.zoo.core import (
    build_model,
    cached_file,
    check_fit,
    info,
    load_state,
    record_import,
    zoo_dirs,
)
from ttczoo.zoo.errors import ZooError
from ttczoo.zoo.manifest import Manifest, validate, write_manifest
from ttczoo.zoo.store import sha256_file

__all__ = [
    "add_checkpoint",
    "evaluate_entry",
    "import_nearcollision",
    "save_safetensors",
    "ttcnet_manifest",
]

_ARCH_KEYS = ("backbone", "backbone_args", "fuser", "fuser_args", "head", "head_args")


def save_safetensors(
    state: dict[str, Tensor], path: Path, metadata: dict[str, str] | None = None
) -> tuple[str, int]:
    """Write ``state`` as safetensors (atomically); return its sha256 and size."""
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    save_file({k: v.detach().contiguous().cpu() for k, v in state.items()}, str(tmp), metadata)
    tmp.chmod(0o644)
    tmp.replace(path)
    return sha256_file(path), path.stat().st_size


def _git_commit() -> str | None:
    root = Path(__file__).resolve().parents[2]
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


def _input_fields(spec, fps: float | None = 10.0, frame_stride: int = 1) -> dict[str, Any]:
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


def ttcnet_manifest(
    net,
    *,
    name: str,
    description: str,
    architecture: dict[str, Any],
    horizon_s: float,
    fps: float,
    frame_stride: int,
    file_name: str,
    sha256: str,
    size: int,
    licence: str,
    citation: str,
    trained_on: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The fields of a ``ttcnet`` manifest for a built ``TTCNet``."""
    data = {
        "name": name,
        "description": description,
        "kind": "ttcnet",
        "model": {
            **{k: architecture.get(k) or ({} if k.endswith("_args") else None) for k in _ARCH_KEYS},
            "num_frames": int(net.num_frames),
            "target_mean": round(float(net.target_mean), 6),
            "horizon_s": float(horizon_s),
            "parameters": sum(p.numel() for p in net.parameters()),
        },
        "input": _input_fields(net.input_spec, fps, frame_stride),
        "file": {"path": file_name, "sha256": sha256, "size": size, "format": "safetensors"},
        "trained_on": trained_on or {},
        "licence": licence,
        "citation": citation,
    }
    data["model"]["backbone_args"] = {
        k: v for k, v in data["model"]["backbone_args"].items() if k != "image_size"
    }
    return data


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
    return out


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
    import lightning as L

    from ttczoo.module import TTCModule

    manifest = manifest if isinstance(manifest, Manifest) else Manifest(manifest)
    m = manifest.model
    module = TTCModule(
        **{k: m[k] for k in _ARCH_KEYS},
        num_frames=int(m["num_frames"]),
        image_size=manifest.image_size[0],
        target_mean=float(m["target_mean"]),
        horizon_s=float(m.get("horizon_s", 6.0)),
    )
    state, _ = load_state(Path(weights), manifest.name)
    fit_state(module.net, state, manifest, Path(weights))
    trainer = L.Trainer(
        accelerator="auto",
        devices=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=progress,
        enable_model_summary=False,
    )
    trainer.test(module, datamodule=datamodule, verbose=False)
    results = getattr(module, "test_results", None)
    if results is None:
        raise ZooError(f"zoo entry {manifest.name!r}: the test split has no windows with a target")
    return results


def _data_label(dm_hparams: dict[str, Any]) -> str:
    from ttczoo.data.benchmark import get_benchmark

    if dm_hparams.get("benchmark"):
        return get_benchmark(dm_hparams["benchmark"]).label
    for key in ("recordings", "videos"):
        if dm_hparams.get(key):
            return f"{key}: {dm_hparams[key]}"
    if dm_hparams.get("h5_files"):
        return f"h5_files: {dm_hparams['h5_files'].get('test')}"
    world = dm_hparams.get("world")
    if world is not None:
        params = world.params() if hasattr(world, "params") else dict(world)
        return "synthetic world " + ", ".join(f"{k}={v}" for k, v in params.items())
    return "synthetic world (defaults)"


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
        benchmark: Test on this benchmark instead of the checkpoint's data.
        batch_size, num_workers: For the test run.
        overwrite: Replace an existing entry of that name.

    Returns:
        The written manifest, metrics filled from the test run.
    """
    from ttczoo.data.datamodule import ClipDataModule

    checkpoint = Path(checkpoint)
    if "." not in name or name.startswith(".") or "/" in name:
        raise ZooError(f"zoo entry name {name!r} must look like architecture.tag")
    if not checkpoint.is_file():
        raise ZooError(f"checkpoint not found: {checkpoint}")
    from ttczoo.data.world import SyntheticWorld

    # A run on a synthetic world keeps the world's parameters in its data hyperparameters.
    with torch.serialization.safe_globals([SyntheticWorld]):
        ckpt = torch.load(checkpoint, map_location="cpu", weights_only=True)
    hp = ckpt.get("hyper_parameters")
    if not isinstance(hp, dict) or "backbone" not in hp:
        raise ZooError(f"{checkpoint}: not a TTCModule checkpoint (no model hyper_parameters)")
    dm_hp = dict(ckpt.get("datamodule_hyper_parameters") or {})
    if benchmark is not None:
        # The benchmark replaces the run's data source and split.
        sources = ("recordings", "world", "h5_files", "videos")
        for key in (*sources, "val_fraction", "test_fraction", "split_seed"):
            dm_hp.pop(key, None)
        dm_hp["benchmark"] = benchmark
    if not dm_hp:
        raise ZooError(f"{checkpoint}: holds no datamodule hyper_parameters; pass benchmark=...")
    folder = Path(zoo_dir) if zoo_dir is not None else zoo_dirs()[0]
    manifest_path = folder / f"{name}.yaml"
    if manifest_path.exists() and not overwrite:
        raise ZooError(f"{manifest_path} exists; pass overwrite=True (--overwrite) to replace it")
    from ttczoo.models import create_model

    net = create_model(
        hp["backbone"],
        hp["fuser"],
        hp["head"],
        num_frames=int(hp["num_frames"]),
        image_size=hp.get("image_size"),
        backbone_args=hp.get("backbone_args"),
        fuser_args=hp.get("fuser_args"),
        head_args=hp.get("head_args"),
        target_mean=float(hp.get("target_mean", 0.0)),
        horizon_s=float(hp.get("horizon_s", 6.0)),
    )
    state = {
        k.removeprefix("net."): v for k, v in ckpt["state_dict"].items() if k.startswith("net.")
    }
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as e:  # torch lists the missing, unexpected and mis-shaped keys
        raise ZooError(
            f"{checkpoint}: its net.* weights do not fit the architecture its hyperparameters "
            f"describe ({hp['backbone']} + {hp['fuser']} + {hp['head']}): {e}"
        ) from None
    weights = folder / f"{name}.safetensors"
    sha, size = save_safetensors(
        net.state_dict(), weights, {"ttczoo_entry": name, "kind": "ttcnet"}
    )
    if config is None:
        saved = checkpoint.parent.parent / "config.yaml"
        config = str(saved) if saved.is_file() else None
    trained_on = {
        "data": _data_label(dm_hp),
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
        architecture=hp,
        horizon_s=float(hp.get("horizon_s", 6.0)),
        fps=float(dm_hp.get("fps", 10.0)),
        frame_stride=int(dm_hp.get("frame_stride", 1)),
        file_name=weights.name,
        sha256=sha,
        size=size,
        licence=licence,
        citation=citation,
        trained_on=trained_on,
    )
    validate(data, manifest_path)
    import inspect

    from ttczoo.metrics import whole_second_edges

    accepted = inspect.signature(ClipDataModule.__init__).parameters
    dm_args = {k: v for k, v in dm_hp.items() if k in accepted}
    dm_args.update(batch_size=batch_size, num_workers=num_workers)
    datamodule = ClipDataModule(**dm_args)
    edges = hp.get("bucket_edges") or whole_second_edges(float(hp.get("horizon_s", 6.0)))
    edges = [float(e) for e in edges]
    results = evaluate_entry(data, weights, datamodule, progress=progress)
    data["metrics"] = _metrics(results, _data_label(dm_hp), edges)
    write_manifest(data, manifest_path)
    from ttczoo.zoo.manifest import read_manifest

    return read_manifest(manifest_path)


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
    from ttczoo.convert.nearcollision import unwrap_state_dict

    file = Path(file)
    if not file.is_file():
        raise ZooError(f"file to import not found: {file}")
    try:
        # weights_only: tensors and plain containers only, never arbitrary objects.
        raw = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - a corrupt pickle or zip raises anything
        raise ZooError(
            f"{file}: cannot be read as a torch state dict ({type(e).__name__}: {e}); import "
            "the authors' .pth file as downloaded"
        ) from e
    try:
        state = unwrap_state_dict(raw, source=str(file))
    except ValueError as e:
        raise ZooError(str(e)) from e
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
    module: nn.Module
    if manifest.kind == "ttcnet":
        from ttczoo.convert.nearcollision import convert_nearcollision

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
            expected = build_model(manifest).state_dict()
        check_fit(expected, module.state_dict(), manifest, file)
    else:
        if not _is_voc_vgg(state):
            raise ZooError(f"{file} is not the VOC VGG-16 that {manifest.name} holds")
        module = build_model(manifest)
        features = {k: v for k, v in state.items() if k.startswith("features.")}
        fit_state(module, features, manifest, file)
    target = cached_file(manifest)
    save_safetensors(
        module.state_dict(), target, {"ttczoo_entry": manifest.name, "kind": manifest.kind}
    )
    record_import(manifest, target, file, mean=mean)
    return manifest, target


PAPER_CITATION = (
    "Manglik, Weng, Ohn-Bar, Kitani. Forecasting Time-to-Collision from Monocular Video: "
    "Feasibility, Dataset, and Challenges. IROS 2019. arXiv:1903.09102"
)
PAPER_SOURCE = "https://github.com/aashi7/NearCollision (the authors' release; README, 'Demo')"
DRONET_CITATION = (
    "Loquercio, Maqueda, del-Blanco, Scaramuzza. DroNet: Learning to Fly by Driving. IEEE RA-L 2018"
)


def paper_manifests() -> dict[str, dict[str, Any]]:
    """Manifests of the paper's two checkpoints (files not redistributable: imported)."""
    from ttczoo.models import create_model
    from ttczoo.registry import BACKBONES

    net = create_model("vgg16", "concat", "regression", num_frames=6, image_size=224)
    vgg = BACKBONES.build("vgg16", image_size=224)
    common = {"licence": "authors' terms, not redistributed"}
    return {
        "msvgg16_concat6.nearcollision": {
            "name": "msvgg16_concat6.nearcollision",
            "description": (
                "The paper's multi-stream VGG-16 (shared weights) over 6 frames, trained on the "
                "near-collision dataset (paper: MAE 0.753 s); import the authors' checkpoint"
            ),
            "kind": "ttcnet",
            "model": {
                "backbone": "vgg16",
                "backbone_args": {},
                "fuser": "concat",
                "fuser_args": {},
                "head": "regression",
                "head_args": {},
                "num_frames": 6,
                "target_mean": 2.98,
                "horizon_s": 6.0,
                "parameters": sum(p.numel() for p in net.parameters()),
            },
            "input": _input_fields(net.input_spec),
            "file": {
                "sha256": None,
                "size": None,
                "format": "safetensors",
                "import": {"converter": "nearcollision", "mean": 2.98, "source": PAPER_SOURCE},
            },
            "trained_on": {"data": "near-collision dataset (Manglik et al. 2019), 6ImageTrain.h5"},
            **common,
            "citation": PAPER_CITATION,
        },
        "vgg16_voc.nearcollision": {
            "name": "vgg16_voc.nearcollision",
            "description": (
                "VGG-16 features fine-tuned on PASCAL VOC by the authors, the paper's stream "
                "initialisation (vgg16 with pretrained: zoo:vgg16_voc.nearcollision)"
            ),
            "kind": "backbone",
            "model": {
                "backbone": "vgg16",
                "backbone_args": {},
                "parameters": sum(p.numel() for p in vgg.parameters()),
            },
            "input": _input_fields(vgg.input_spec, fps=None),
            "file": {
                "sha256": None,
                "size": None,
                "format": "safetensors",
                "import": {"converter": "nearcollision", "source": PAPER_SOURCE},
            },
            "trained_on": {"data": "ImageNet, then PASCAL VOC (20 classes)"},
            **common,
            "citation": PAPER_CITATION,
        },
    }


def write_paper_manifests(zoo_dir: Path | str) -> list[Path]:
    """Write the paper entries' manifests into ``zoo_dir``."""
    return [
        write_manifest(data, Path(zoo_dir) / f"{name}.yaml")
        for name, data in paper_manifests().items()
    ]


def publish_dronet(h5_file: Path | str, zoo_dir: Path | str, licence_file: Path | str) -> Manifest:
    """DroNet's published Keras weights -> ``zoo_dir/dronet.safetensors`` + manifest + licence."""
    import shutil

    from ttczoo.convert.dronet import load_dronet_h5
    from ttczoo.models.backbones.resnet8 import DroNet
    from ttczoo.zoo.manifest import read_manifest

    folder = Path(zoo_dir)
    for what, path in (("DroNet weights", h5_file), ("DroNet licence", licence_file)):
        if not Path(path).is_file():
            raise ZooError(f"{what} not found: {path}")
    net = DroNet()
    net.load_state_dict(load_dronet_h5(h5_file), strict=True)
    weights = folder / "dronet.safetensors"
    sha, size = save_safetensors(net.state_dict(), weights, {"ttczoo_entry": "dronet"})
    licence_copy = folder / "LICENSE.dronet"
    if not (licence_copy.exists() and licence_copy.samefile(licence_file)):
        shutil.copyfile(licence_file, licence_copy)
    data = {
        "name": "dronet",
        "description": (
            "DroNet's ResNet-8 with steering and collision outputs (gray 200 px frames); as a "
            "TTC backbone: resnet8 with pretrained: zoo:dronet"
        ),
        "kind": "dronet",
        "model": {
            "backbone": "resnet8",
            "backbone_args": {"in_channels": 1},
            "outputs": ["steering", "collision_probability"],
            "parameters": sum(p.numel() for p in net.parameters()),
        },
        "input": _input_fields(net.backbone.input_spec, fps=None),
        "file": {"path": weights.name, "sha256": sha, "size": size, "format": "safetensors"},
        "trained_on": {
            "data": "Udacity driving + the authors' bicycle collision data",
            "source": f"{Path(h5_file).name}, converted by ttczoo.convert.dronet",
            "ttczoo_version": ttczoo.__version__,
        },
        "licence": "MIT (zoo/LICENSE.dronet)",
        "citation": DRONET_CITATION,
    }
    path = write_manifest(data, folder / "dronet.yaml")
    return read_manifest(path)
