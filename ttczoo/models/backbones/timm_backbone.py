"""Any timm model as a frame-wise backbone: ``timm`` with ``model_name``.

timm is Wightman, *PyTorch Image Models* (github.com/huggingface/pytorch-image-models, Apache-2.0);
each architecture cites its own paper (``timm/resnet18``: He et al., CVPR 2016). The model is
``timm.create_model(name, pretrained=False, features_only=True, out_indices=(-1,))``, its last
stage's feature maps, with the input spec (mean, std, default size) of timm's pretrained config:

    (B,T,3,H,W) -fold-> (B*T,3,H,W) -timm features, last stage-> (B*T,C',h,w) -unfold-> (B,T,C',h,w)

In a config: ``backbone: timm`` with ``backbone_args: {model_name: resnet18.a1_in1k}``; an
unknown name suggests close ones from ``timm.list_models()``.

Weights: random (timm's initialisation) unless ``pretrained`` names a local timm checkpoint (a state
dict in a ``.pth``/``.bin``, or ``.safetensors``, as timm or the Hugging Face hub ship them) of the
whole model; keys the features model has no place for (classifier, head) are dropped and reported.
Nothing is downloaded: timm's own ``pretrained=True`` is never used.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from torch import Tensor, nn

from ttczoo.models.backbones.base import FrameBackbone
from ttczoo.models.parts import BACKBONES
from ttczoo.models.spec import IMAGENET_MEAN, IMAGENET_STD, InputSpec
from ttczoo.models.weights import WeightLayout

__all__ = ["TimmBackbone", "is_timm_model", "timm_model_names"]

# create_model arguments this backbone sets itself.
_RESERVED = ("pretrained", "features_only", "out_indices")


def is_timm_model(model_name: str) -> bool:
    """Whether timm builds ``model_name`` (``arch`` or ``arch.tag``) locally."""
    import timm

    return ":" not in model_name and timm.is_model(model_name)  # "hf-hub:..." would download


def timm_model_names() -> list[str]:
    """Every architecture timm registers (``timm.list_models()``)."""
    import timm

    return timm.list_models()


def match_checkpoint_keys(own: Iterable[str], file_keys: Iterable[str]) -> dict[str, str]:
    """Map a whole-model checkpoint's keys to a timm features model's: ``{file key: own key}``.

    timm's feature wrappers rename modules: a flattened ``Sequential`` turns ``stem.0`` into
    ``stem_0`` and a getter wrapper puts the model under ``model.``. A key matches exactly, else
    after those two changes when that is unambiguous.
    """

    def norm(key: str) -> str:
        return key.replace("_", ".")

    file_keys = list(file_keys)
    exact = set(file_keys)
    by_norm: dict[str, list[str]] = {}
    for key in file_keys:
        by_norm.setdefault(norm(key), []).append(key)
    mapping: dict[str, str] = {}
    for key in own:
        for candidate in dict.fromkeys((key, key.removeprefix("model."))):
            hits = [candidate] if candidate in exact else by_norm.get(norm(candidate), [])
            if len(hits) == 1 and hits[0] not in mapping:
                mapping[hits[0]] = key
                break
    return mapping


@BACKBONES.register("timm")
class TimmBackbone(FrameBackbone):
    """``timm``: a timm model's last feature stage applied to every frame.

    Args:
        model_name: A timm model name, optionally with a pretrained tag (``"resnet18.a1_in1k"``).
        image_size: Square input size in pixels; default: the pretrained config's.
        pretrained: Path of a local timm checkpoint of the whole model.
        **timm_kwargs: Passed on to ``timm.create_model`` (``in_chans``, ``drop_path_rate``...).
    """

    def __init__(
        self,
        model_name: str = "resnet18",
        image_size: int | None = None,
        pretrained: str | None = None,
        **timm_kwargs: Any,
    ) -> None:
        import timm

        if not is_timm_model(str(model_name)):
            close = difflib.get_close_matches(str(model_name), timm_model_names(), n=3)
            hint = f"; did you mean {' or '.join(map(repr, close))}?" if close else ""
            raise ValueError(f"timm has no model {model_name!r}{hint} (timm.list_models())")
        reserved = sorted(set(timm_kwargs) & set(_RESERVED))
        if reserved:
            raise TypeError(
                f"timm {model_name}: {', '.join(map(repr, reserved))} are set by the backbone "
                "(pretrained takes a local file; features_only/out_indices give the last stage)"
            )
        if pretrained is not None and not isinstance(pretrained, (str, Path)):
            raise TypeError(
                f"timm {model_name}: pretrained takes the path of a local checkpoint, got "
                f"{pretrained!r}; nothing is downloaded"
            )
        cfg = timm.models.get_pretrained_cfg(model_name)
        default_size = int(cfg.input_size[-1]) if cfg is not None and cfg.input_size else 224
        image_size = default_size if image_size is None else int(image_size)
        if cfg is not None and cfg.fixed_input_size and image_size != default_size:
            timm_kwargs.setdefault("img_size", image_size)  # ViTs etc. fix their size at build
        try:
            model = timm.create_model(
                model_name, pretrained=False, features_only=True, out_indices=(-1,), **timm_kwargs
            )
        except TypeError as e:  # a keyword this timm model does not take: say whose it is
            raise TypeError(
                f"timm {model_name} does not take {', '.join(map(repr, sorted(timm_kwargs)))} "
                f"as given ({e}); backbone_args are timm.create_model's keyword arguments "
                "(e.g. in_chans, drop_rate, drop_path_rate) plus image_size and pretrained"
            ) from None
        channels = int(timm_kwargs.get("in_chans", 3))
        spec = InputSpec(
            (image_size, image_size),
            channels=channels,
            mean=_per_channel(model.pretrained_cfg.get("mean") or IMAGENET_MEAN, channels),
            std=_per_channel(model.pretrained_cfg.get("std") or IMAGENET_STD, channels),
        )
        super().__init__(out_channels=int(model.feature_info.channels()[-1]), input_spec=spec)
        self.model_name = model_name
        self.model = model
        fmt = getattr(model, "output_fmt", "NCHW")
        self.channels_last_output = str(getattr(fmt, "value", fmt)) == "NHWC"
        self.pretrained = pretrained
        if pretrained is not None:
            self.load_pretrained(pretrained)

    def forward_frames(self, x: Tensor) -> Tensor:
        out = self.model(x)[-1]
        return out.permute(0, 3, 1, 2) if self.channels_last_output else out

    def feature_shape(self, num_frames: int) -> tuple[int, int, int]:
        # Frame-wise: one frame's dry run gives h, w for any T (strides vary across timm).
        _, h, w = super().feature_shape(1)
        return num_frames, h, w

    def weight_layout(self) -> WeightLayout:
        """A local timm checkpoint of the whole model, renamed to the features model's keys.

        Keys the features model has no place for (classifier, head, later stages) are dropped
        with a warning that names them; every features-model key must be in the file.
        """
        what = f"timm {self.model_name}"

        def rename(state: dict[str, Tensor], module: nn.Module) -> dict[str, Tensor]:
            # File keys matched to the features model's become this module's ("model." + key);
            # the rest keep their names and are dropped, if they belong to modules the features
            # model does not have (a classifier, a head): keys under one of its own modules mean
            # another depth or variant.
            own = module.model.state_dict()
            mapping = match_checkpoint_keys(own, state)
            tops = {k.removeprefix("model.").split(".")[0] for k in own}
            foreign = [k for k in state if k not in mapping and not tops.isdisjoint(_tops(k))]
            if foreign:
                listed = ", ".join(foreign[:6]) + (" ..." if len(foreign) > 6 else "")
                raise ValueError(
                    f"{listed} belong to modules of {what} but fit none of its weights: a "
                    "checkpoint of another depth or variant?"
                )
            return {(f"model.{mapping[k]}" if k in mapping else k): v for k, v in state.items()}

        return WeightLayout(
            what=what,
            strict=True,
            drop_unmatched=f"not part of {what}'s features model",
            convert=rename,
        )


def _tops(key: str) -> set[str]:
    """The names a whole-model key's top-level module may have in a features model: its first
    component, and its first two joined (timm's feature wrappers flatten ``stages.0`` into
    ``stages_0``)."""
    parts = key.split(".")
    return {parts[0], "_".join(parts[:2])} if len(parts) > 2 else {parts[0]}


def _per_channel(values: Iterable[float], channels: int) -> tuple[float, ...]:
    values = tuple(float(v) for v in values)
    if len(values) == channels:
        return values
    if channels == 1:  # a gray model from RGB statistics
        return (sum(values) / len(values),)
    return (values[0],) * channels
