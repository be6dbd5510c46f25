"""The multi-stream VGG-16 checkpoint of Manglik et al. (IROS 2019) -> a ttczoo :class:`TTCNet`.

Source: Manglik, Weng, Ohn-Bar and Kitani, *Forecasting Time-to-Collision from Monocular Video:
Feasibility, Dataset, and Challenges* (IROS 2019); the checkpoint is the authors' plain PyTorch
state dict (its licence is the one its distributor gives; this converter only maps keys). It was
trained on ``labels - Mean`` of the paper's preprocessed windows, so the training ``Mean`` must be
given and becomes ``TTCNet.target_mean``:

    rgb_net.0.{0,2,...,28}.{weight,bias}   (vgg16 features)    -> backbone.features.*
    conv_layer.{weight,bias}               (16, 512, 3, 3)     -> fuser.conv.*
    final_layer.1.{weight,bias}            (2048, 16*7*7*F)    -> head.layers.1.*
    final_layer.4.{weight,bias}            (1, 2048)           -> head.layers.4.*

The result is ``create_model("vgg16", "concat", "regression", num_frames=F, target_mean=Mean)``
at 224 px (the dense layer fixes 7 x 7 maps). A ``module.`` prefix (DataParallel) and a
``{"state_dict": ...}`` or ``{"model": ...}`` wrapper are accepted.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from ttczoo.models import TTCNet, create_model
from ttczoo.models.weights import WeightLayout, load_weights, read_weights, unwrap_state_dict

__all__ = [
    "IMAGE_SIZE",
    "convert_nearcollision",
    "load_nearcollision_file",
    "nearcollision_config",
    "paper_layout",
]

IMAGE_SIZE = 224
"""Input size of the paper's net; VGG-16 maps it to the 7 x 7 maps the dense layer expects."""

# (source prefix, target prefix), matched on whole dotted components.
_PREFIX_MAP = (
    ("rgb_net.0.", "backbone.features."),
    ("conv_layer.", "fuser.conv."),
    ("final_layer.1.", "head.layers.1."),
    ("final_layer.4.", "head.layers.4."),
)


def _get(state: Mapping[str, Tensor], key: str, source: str) -> Tensor:
    if key not in state:
        raise KeyError(
            f"{source}: no {key!r}, so this is not the paper's multi-stream VGG-16 state dict "
            f"(first keys: {', '.join(list(state)[:6])})"
        )
    return state[key]


def nearcollision_config(
    state_dict: Mapping[str, Tensor], *, num_frames: int | None = None, source: str = "checkpoint"
) -> dict[str, Any]:
    """The ``create_model`` arguments the state dict's shapes imply.

    ``num_frames`` is read from ``final_layer.1``'s input width ``C * 7 * 7 * F`` (``C`` the
    output channels of ``conv_layer``); a given ``num_frames`` must agree with it.

    Returns:
        ``{"num_frames", "fuser_args", "head_args"}`` (the args ``None`` at the paper's widths).

    Raises:
        KeyError: If a key the shapes are read from is missing.
        ValueError: If the widths are inconsistent or contradict ``num_frames``.
    """
    conv = _get(state_dict, "conv_layer.weight", source)
    dense = _get(state_dict, "final_layer.1.weight", source)
    reduced, hidden, width = int(conv.shape[0]), int(dense.shape[0]), int(dense.shape[-1])
    side = IMAGE_SIZE // 32
    per_frame = reduced * side * side
    if dense.ndim != 2 or width % per_frame:
        raise ValueError(
            f"{source}: final_layer.1.weight has shape {tuple(dense.shape)}; expected "
            f"(hidden, {reduced}*{side}*{side}*num_frames) for {IMAGE_SIZE} px inputs"
        )
    inferred = width // per_frame
    if num_frames is not None and num_frames != inferred:
        raise ValueError(
            f"{source}: num_frames={num_frames} given, but final_layer.1's input width {width} "
            f"= {reduced}*{side}*{side}*{inferred} means {inferred} frames"
        )
    return {
        "num_frames": inferred,
        "fuser_args": None if reduced == 16 else {"reduced_channels": reduced},
        "head_args": None if hidden == 2048 else {"hidden_features": hidden},
    }


def _target_key(source_key: str) -> str | None:
    for src, dst in _PREFIX_MAP:
        if source_key.startswith(src):
            return dst + source_key[len(src) :]
    return None


def paper_layout(mean: float) -> WeightLayout:
    """The paper's checkpoint as a TTCNet's weights: keys renamed, ``target_mean`` set to ``mean``.

    A source key with no place keeps its name, so the strict check lists it as unexpected.
    """

    def convert(state: dict[str, Tensor], module) -> dict[str, Tensor]:
        renamed = {(_target_key(k) or k): v for k, v in state.items()}
        renamed["target_mean"] = torch.tensor(float(mean))  # not in the file: the labels' Mean
        return renamed

    return WeightLayout(what="the multi-stream VGG-16 layout", strict=True, convert=convert)


def convert_nearcollision(
    state_dict: Mapping[str, Any],
    *,
    mean: float,
    num_frames: int | None = None,
    source: str = "checkpoint",
) -> TTCNet:
    """Build the paper's multi-stream VGG-16 as a TTCNet and load the checkpoint into it.

    Args:
        state_dict: The paper's state dict (optionally wrapped / ``module.``-prefixed).
        mean: Training ``Mean`` of the labels in seconds (``seconds = output + mean``).
        num_frames: Frames per window; inferred from ``final_layer.1`` when None (paper: 6).
        source: Name used in error messages (e.g. the file).

    Returns:
        The TTCNet in eval mode; ``net.seconds(net(clip))`` is the paper's prediction + Mean
        (clamped to the 6 s horizon, as every ttczoo forecast).

    Raises:
        KeyError: If a key the widths are read from is missing.
        ValueError: On keys that do not map (all are listed), a shape mismatch (key, both
            shapes) or inconsistent widths.
    """
    state = unwrap_state_dict(state_dict, source=source)
    config = nearcollision_config(state, num_frames=num_frames, source=source)
    net = create_model(
        "vgg16",
        "concat",
        "regression",
        num_frames=config["num_frames"],
        backbone_args={"image_size": IMAGE_SIZE},
        fuser_args=config["fuser_args"],
        head_args=config["head_args"],
    )
    load_weights(net, state, paper_layout(mean), source=source)
    return net.eval()


def load_nearcollision_file(
    path: str | Path, *, mean: float, num_frames: int | None = None
) -> TTCNet:
    """:func:`convert_nearcollision` of a checkpoint file (``torch.load(weights_only=True)``)."""
    state = read_weights(path, what="the paper's multi-stream VGG-16")
    return convert_nearcollision(state, mean=mean, num_frames=num_frames, source=str(path))
