"""Load a trained model for streaming or export: a zoo entry or a ttczoo checkpoint.

Both bring what a forecast needs besides the weights: the calibrated interval level and the
alarm threshold validation fitted, the horizon, and the frame rate and stride the net was
trained on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ttczoo.models import TTCNet, create_model
from ttczoo.models.checkpoint import read_checkpoint
from ttczoo.task import FPS, HORIZON_S

__all__ = ["LoadedModel", "ModelLoadError", "load_model"]

#: The interval level a net without a calibrated one shows (TTCModule's default).
DEFAULT_LEVEL = 0.9


class ModelLoadError(ValueError):
    """A model reference that names no loadable model (the message says which and why)."""


@dataclass
class LoadedModel:
    """A net with what validation fitted for it and the input it was trained on.

    Attributes:
        net: The TTCNet, in eval mode.
        name: What to call it (the zoo entry or the checkpoint's file name).
        level: Nominal level of its intervals (the calibrated one when fitted).
        coverage: The share of true TTCs its intervals aim to hold (the level before
            calibration: calibration picks ``level`` so that validation coverage is this).
        event_threshold: P(near collision) that raises an alarm (heads with an event output).
        horizon_s: The task's horizon the net forecasts within.
        fps: Frame rate of its training frames.
        frame_stride: Gap between a window's frames, in frames at ``fps``.
        store_size: Square side the training loader resized frames to (``data.image_size``) before
            the net's own resize; None when it served them as stored.
    """

    net: TTCNet = field(repr=False)
    name: str
    level: float = DEFAULT_LEVEL
    coverage: float = DEFAULT_LEVEL
    event_threshold: float | None = None
    horizon_s: float = HORIZON_S
    fps: float = FPS
    frame_stride: int = 1
    store_size: int | None = None


def load_model(reference: str | Path) -> LoadedModel:
    """``zoo:NAME`` (or a plain zoo name) or a ``.ckpt`` written by ``fit``.

    Raises:
        ModelLoadError: No such entry or file, or a file that is not a ttczoo checkpoint.
    """
    text = str(reference)
    path = Path(text)
    if text.startswith("zoo:") or (not path.exists() and path.suffix == "" and "/" not in text):
        return _from_zoo(text.removeprefix("zoo:"))
    if path.is_dir():
        raise ModelLoadError(
            f"{text}: is a folder, not a checkpoint file (give a .ckpt that fit wrote, in a "
            "run's checkpoints/ folder, or zoo:NAME for a zoo entry)"
        )
    if not path.is_file():
        raise ModelLoadError(f"{text}: no such checkpoint file (or zoo:NAME for a zoo entry)")
    return _from_checkpoint(path)


def _from_zoo(name: str) -> LoadedModel:
    from ttczoo.zoo import load
    from ttczoo.zoo.manifest import ZooError

    try:
        net = load(name, progress=False)
    except (ZooError, KeyError, FileNotFoundError) as e:
        raise ModelLoadError(f"zoo:{name}: {e}") from e
    manifest = net.zoo_manifest
    if not isinstance(net, TTCNet):
        raise ModelLoadError(
            f"zoo:{name} is a {manifest.kind} entry, not a TTC forecaster (kind ttcnet)"
        )
    m, spec = manifest.model, manifest.input
    return LoadedModel(
        net=net,
        name=name,
        level=_level(m.get("calibrated_level")),
        event_threshold=_maybe_float(m.get("event_threshold")),
        horizon_s=float(m.get("horizon_s", HORIZON_S)),
        fps=float(spec.get("fps", FPS)),
        frame_stride=int(spec.get("frame_stride", 1)),
    )


def _from_checkpoint(path: Path) -> LoadedModel:
    try:
        # Tensors and plain values only: unpickling arbitrary objects would run code.
        checkpoint = read_checkpoint(path)
    except (OSError, ValueError) as e:  # another format, truncated, or a pickle that runs code
        raise ModelLoadError(str(e)) from e
    hparams: dict[str, Any] = dict(checkpoint.get("hyper_parameters") or {})
    data: dict[str, Any] = dict(checkpoint.get("datamodule_hyper_parameters") or {})
    if "backbone" not in hparams:
        raise ModelLoadError(f"{path}: no model hyper-parameters (not written by ttczoo fit?)")
    state = {
        k.removeprefix("net."): v
        for k, v in checkpoint["state_dict"].items()
        if k.startswith("net.")
    }
    horizon_s = float(hparams.get("horizon_s") or HORIZON_S)
    try:
        net = create_model(
            hparams["backbone"],
            hparams.get("fuser", "concat"),
            hparams.get("head", "regression"),
            num_frames=int(hparams.get("num_frames", 6)),
            backbone_args={
                k: v for k, v in (hparams.get("backbone_args") or {}).items() if k != "pretrained"
            },
            fuser_args=hparams.get("fuser_args"),
            head_args=hparams.get("head_args"),
            target_mean=float(hparams.get("target_mean") or 0.0),
            horizon_s=horizon_s,
        )
        net.load_weights(state)
    except (KeyError, TypeError, ValueError) as e:
        raise ModelLoadError(f"{path}: {e}") from e
    level = hparams.get("calibrated_level")
    nominal = float(hparams.get("interval_level") or DEFAULT_LEVEL)
    return LoadedModel(
        net=net.eval(),
        name=path.stem
        if path.parent.name != "checkpoints"
        else f"{path.parent.parent.name}/{path.name}",
        level=_level(level, nominal=nominal),
        coverage=nominal,
        event_threshold=_maybe_float(hparams.get("event_threshold")),
        horizon_s=horizon_s,
        fps=float(data.get("fps") or FPS),
        frame_stride=int(data.get("frame_stride") or 1),
        store_size=int(data["image_size"]) if data.get("image_size") else None,
    )


def _maybe_float(value: Any) -> float | None:
    return None if value is None else float(value)


def _level(calibrated: Any, nominal: Any = None) -> float:
    if calibrated is not None:
        return float(calibrated)
    return float(nominal) if nominal is not None else DEFAULT_LEVEL
