"""TTCNet: backbone -> fuser -> head, and ``create_model`` that wires parts by registry name.

    clip uint8 (B,T,3,H,W) --preprocess--> (B,T,C,H',W') --backbone--> (B,T',C',h,w)
      --fuser--> (B,D) --head--> prediction (B,K) --seconds--> ttc_s (B,) in [0, horizon_s]

One prediction rule everywhere: :meth:`TTCNet.seconds` clamps to ``[0, horizon_s]`` as the
Lightning module's metrics, ``predict``, ``stream`` and the zoo's published figures do
(:func:`~ttczoo.models.forecast.seconds_in_horizon`), and :meth:`TTCNet.predict_seconds` always
runs in eval mode, so the same clip gives the same seconds from Python and from the CLI.

The default assembly, ``create_model("vgg16", "concat", "regression", num_frames=6)``, is the
multi-stream VGG-16 of Manglik et al. (IROS 2019), 24,426,321 parameters. The net is a plain
``nn.Module``; losses over batches, optimisers and metrics belong to the Lightning module.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from ttczoo.models.backbones.base import Backbone
from ttczoo.models.forecast import seconds_in_horizon
from ttczoo.models.heads import Head
from ttczoo.models.parts import BACKBONES, FUSERS, HEADS
from ttczoo.models.spec import InputSpec
from ttczoo.models.weights import (
    LoadReport,
    WeightLayout,
    load_weights,
    read_weights,
    resolve_weights,
)
from ttczoo.task import HORIZON_S

__all__ = ["TTCNet", "create_model", "list_models", "set_channels_last"]


class TTCNet(nn.Module):
    """Forecasts time to near-collision from a window of frames.

    Args:
        backbone: Per-window feature extractor.
        fuser: Maps the backbone's ``(B, T', C', h, w)`` to ``(B, D)``.
        head: Maps ``(B, D)`` to a prediction in centred seconds.
        num_frames: Frames ``T`` per input window.
        target_mean: Training mean of ``ttc_s``, added back by :meth:`seconds`; kept as a buffer
            so it travels with state dicts and checkpoints. A head that keeps its own copy
            (``bins``: ``head.target_mean``) gets the same value from ``create_model``, and
            ``load_state_dict`` restores both.
        horizon_s: The task's horizon; :meth:`seconds` clamps to ``[0, horizon_s]`` (a forecast
            past it means "not within it"). A setting, not a weight: ``create_model`` takes it.
    """

    target_mean: Tensor

    def __init__(
        self,
        backbone: Backbone,
        fuser: nn.Module,
        head: Head,
        *,
        num_frames: int,
        target_mean: float = 0.0,
        horizon_s: float = HORIZON_S,
    ) -> None:
        super().__init__()
        if num_frames < 1:
            raise ValueError(f"num_frames must be >= 1, got {num_frames}")
        if not horizon_s > 0:
            raise ValueError(f"horizon_s must be > 0 seconds, got {horizon_s}")
        self.backbone = backbone
        self.fuser = fuser
        self.head = head
        self.num_frames = num_frames
        self.horizon_s = float(horizon_s)
        self.register_buffer(
            "target_mean", torch.tensor(float(target_mean), dtype=torch.float32), persistent=True
        )
        # State dicts come out NCHW whatever the layout in memory (set_channels_last), so that
        # any writer takes them (safetensors refuses strided tensors) and files do not differ.
        self.register_state_dict_post_hook(_contiguous_state)

    @property
    def input_spec(self) -> InputSpec:
        """Image size, channels and mean/std the backbone expects."""
        return self.backbone.input_spec

    def preprocess(self, clip: Tensor) -> Tensor:
        """uint8 RGB ``(B, T, 3, H, W)`` -> normalised float ``(B, T, C, *image_size)``."""
        return self.input_spec.normalize(clip)

    def forward(self, clip: Tensor) -> Tensor:
        """Predict from a clip ``(B, T, C, H, W)``.

        Args:
            clip: uint8 RGB (preprocessed here) or float, already normalised per ``input_spec``.

        Returns:
            The head's prediction ``(B, K)``; :meth:`seconds` reads it in seconds.
        """
        if clip.ndim != 5:
            raise ValueError(f"expected a clip (B, T, C, H, W), got shape {tuple(clip.shape)}")
        if clip.shape[1] != self.num_frames:
            raise ValueError(
                f"this TTCNet takes windows of num_frames={self.num_frames} frames, got a clip "
                f"with {clip.shape[1]} (shape {tuple(clip.shape)}, dims (B, T, C, H, W))"
            )
        if clip.dtype == torch.uint8:
            clip = self.preprocess(clip)
        elif not clip.is_floating_point():
            raise TypeError(f"expected a uint8 or float clip, got dtype {clip.dtype}")
        return self.head(self.fuser(self.backbone(clip)))

    def seconds(self, prediction: Tensor) -> Tensor:
        """Time to near-collision in seconds ``(B,)`` from a prediction of :meth:`forward`,
        clamped to ``[0, horizon_s]``: the rule of every figure ttczoo reports (the head's raw
        point estimate is ``head.seconds(prediction) + target_mean``)."""
        return seconds_in_horizon(self.head, prediction, self.target_mean, self.horizon_s)

    def load_weights(self, weights: str | Path | Mapping[str, Tensor]) -> LoadReport:
        """Load weights of the whole net; they must fit its architecture exactly.

        Args:
            weights: A TTCNet file (safetensors or a state dict), a TTCModule checkpoint (its
                ``net.*`` keys), ``zoo:NAME``, or a state dict.

        Raises:
            FileNotFoundError: No such file (a weights source such as the zoo raises its own
                error for a name it does not know).
            ValueError: Keys or shapes that do not fit (named, with both shapes).
        """
        source = None if isinstance(weights, Mapping) else weights
        state = (
            dict(weights)
            if isinstance(weights, Mapping)
            else read_weights(resolve_weights(weights), what="TTCNet")
        )
        if any(k.startswith("net.") for k in state):  # a TTCModule's state dict (checkpoint)
            state = {k[len("net.") :]: v for k, v in state.items() if k.startswith("net.")}
        return load_weights(
            self, state, WeightLayout(what="this TTCNet", strict=True), source=source
        )

    @torch.no_grad()
    def set_target_mean(self, target_mean: float) -> None:
        """Centre the targets on ``target_mean`` seconds (the net's and a head's own copy)."""
        self.target_mean.fill_(float(target_mean))
        head_mean = getattr(self.head, "target_mean", None)
        if isinstance(head_mean, Tensor):
            head_mean.fill_(float(target_mean))

    def predict_seconds(self, clip: Tensor) -> Tensor:
        """Seconds ``(B,)`` in ``[0, horizon_s]`` for a clip: ``seconds(forward(clip))`` in eval
        mode and without gradients, whatever mode the net is in.

        A net fresh from ``create_model`` is in training mode (as any ``nn.Module``), where
        BatchNorm would use, and update, the batch's statistics and dropout would drop; here
        every module is in eval mode for the call and gets its own mode back afterwards, so
        repeated calls give the same seconds as ``python -m ttczoo predict`` does.
        """
        modes = [(m, m.training) for m in self.modules()]
        self.eval()
        try:
            with torch.no_grad():
                return self.seconds(self(clip))
        finally:
            for module, training in modes:  # each its own: a frozen part stays in eval
                module.training = training


def create_model(
    backbone: str,
    fuser: str = "concat",
    head: str = "regression",
    *,
    num_frames: int = 6,
    backbone_args: dict[str, Any] | None = None,
    fuser_args: dict[str, Any] | None = None,
    head_args: dict[str, Any] | None = None,
    target_mean: float = 0.0,
    horizon_s: float = HORIZON_S,
) -> TTCNet:
    """Build a TTCNet from registered part names, wiring the widths between them.

    Args:
        backbone: Registered backbone name, e.g. ``"vgg16"``.
        fuser: Registered fuser name.
        head: Registered head name.
        num_frames: Frames per input window.
        backbone_args: Keyword arguments of the backbone (its ``image_size``, ``pretrained``...);
            the backbone's input spec is the net's.
        fuser_args: Keyword arguments of the fuser, besides the wired ``in_channels``,
            ``num_frames`` and ``feature_size``.
        head_args: Keyword arguments of the head, besides the wired ``in_features`` (and
            ``target_mean`` and ``horizon_s``, for a head whose factory takes them).
        target_mean: Training mean of ``ttc_s`` in seconds (see :meth:`TTCNet.set_target_mean`).
        horizon_s: The task's horizon: :meth:`TTCNet.seconds` clamps to it, and heads that size
            themselves by it (``bins``) cover it.

    Returns:
        The net in training mode, like any ``nn.Module``; :meth:`TTCNet.predict_seconds` runs
        in eval mode by itself (``ttczoo.zoo.load`` returns a net in eval mode).

    Raises:
        UnknownPartError: For an unregistered name (the message lists the registered ones).
        TypeError: For a keyword argument a part does not accept (the message lists the accepted).
    """
    net_backbone = BACKBONES.build(backbone, **(backbone_args or {}))
    for attr in ("out_channels", "input_spec", "feature_shape"):
        if not hasattr(net_backbone, attr):
            raise TypeError(f"backbone {backbone!r} has no {attr!r}; see ttczoo.models.Backbone")
    frames_out, h, w = net_backbone.feature_shape(num_frames)
    net_fuser = FUSERS.build(
        fuser, net_backbone.out_channels, frames_out, (h, w), **(fuser_args or {})
    )
    # Heads that work in absolute seconds (bins) need the mean the targets are centred on, and
    # the horizon their range must cover.
    net_head = HEADS.build(
        head,
        net_fuser.out_features,
        _wired={"target_mean": target_mean, "horizon_s": horizon_s},
        **(head_args or {}),
    )
    return TTCNet(
        net_backbone,
        net_fuser,
        net_head,
        num_frames=num_frames,
        target_mean=target_mean,
        horizon_s=horizon_s,
    )


def _contiguous_state(module: nn.Module, state: dict, prefix: str, local_metadata: dict) -> None:
    for key, value in state.items():
        # keep_vars=True asks for the parameters themselves: those stay as they are
        if key.startswith(prefix) and not isinstance(value, nn.Parameter):
            if not value.is_contiguous():
                state[key] = value.contiguous()


def set_channels_last(module: nn.Module, enabled: bool = True) -> nn.Module:
    """Store ``module``'s 4-D and 5-D parameters channels-last (NHWC, NDHWC), or contiguous
    (NCHW, NCDHW) with ``enabled=False``, in place; returns ``module``.

    A convolution whose weight is channels-last runs channels-last on its input too, and so do
    the layers after it. On CPU that is oneDNN's native layout: small nets such as ResNet-8 train
    1.3-1.6x and run a frame 1.2x as fast as in NCHW, which oneDNN reorders at every convolution
    (``benchmarks/memory_format.py``); on a GPU it is the layout tensor cores want under AMP.
    Values are unchanged, results equal up to float rounding. ``Module.to(memory_format=...)``
    is not enough: it gives every tensor one format, and 3-D convolutions' 5-D weights (I3D,
    the conv3d fuser) need ``channels_last_3d``.
    """
    formats = (
        {4: torch.channels_last, 5: torch.channels_last_3d}
        if enabled
        else {4: torch.contiguous_format, 5: torch.contiguous_format}
    )
    with torch.no_grad():
        for param in module.parameters():
            fmt = formats.get(param.dim())
            if fmt is not None and not param.is_contiguous(memory_format=fmt):
                param.data = param.data.contiguous(memory_format=fmt)
    return module


def list_models() -> dict[str, list[str]]:
    """Registered part names: ``{"backbones": [...], "fusers": [...], "heads": [...]}``."""
    return {"backbones": BACKBONES.names(), "fusers": FUSERS.names(), "heads": HEADS.names()}
