"""DroNet's ResNet-8 (Loquercio et al., *DroNet: Learning to Fly by Driving*, RA-L 2018).

A PyTorch port of the published Keras 2 model (``model_struct.json``, MIT licence), one of the
paper's baselines. Layer names are chosen so a Keras -> PyTorch converter maps them one to one
(:data:`KERAS_NAMES`); Keras kernels are ``(kh, kw, in, out)``, PyTorch's ``(out, in, kh, kw)``,
and Keras' dense kernel reads the flattened maps in H, W, C order.

    (N,1,200,200) -conv1 5x5/2 same-> (N,32,100,100) -maxpool 3x3/2 valid-> (N,32,49,49)
      -block1-> (N,32,25,25) -block2-> (N,64,13,13) -block3-> (N,128,7,7) -ReLU-> features
    block(x) = shortcut_1x1/2(x) + conv2_3x3/1(ReLU(BN2(conv1_3x3/2(ReLU(BN1(x))))))

Weights: random, initialised like the Keras model (Glorot-uniform stem, shortcuts and dense
layers; He-normal residual convs; zero biases), unless ``pretrained`` names a local file: DroNet's
published ``model_weights.h5`` (its Keras layout is declared here, :data:`KERAS_NAMES`), a torch
state dict / safetensors file of ``ResNet8`` or ``DroNet`` keys, or ``zoo:dronet``. With
``in_channels=3`` and gray weights the stem kernel is spread over R, G, B with the BT.601 luma
weights (0.299, 0.587, 0.114) -- the gray conversion DroNet was trained on -- so an RGB frame
gives exactly the features of its gray version. Training as DroNet also used L2 1e-4 on the
residual convs, which belongs to the optimiser, not here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ttczoo.models.backbones.base import FrameBackbone
from ttczoo.models.parts import BACKBONES
from ttczoo.models.spec import _GRAY_WEIGHTS, InputSpec
from ttczoo.models.weights import WeightLayout

__all__ = [
    "KERAS_NAMES",
    "Conv2dSame",
    "DroNet",
    "ResNet8",
    "ResidualBlock",
    "dronet_state_from_keras",
    "tf_same_padding",
]

# PyTorch module name (in ResNet8 / DroNet.backbone) -> Keras layer name in model_struct.json.
KERAS_NAMES: dict[str, str] = {
    "conv1": "conv2d_1",
    "block1.bn1": "batch_normalization_1",
    "block1.conv1": "conv2d_2",
    "block1.bn2": "batch_normalization_2",
    "block1.conv2": "conv2d_3",
    "block1.shortcut": "conv2d_4",
    "block2.bn1": "batch_normalization_3",
    "block2.conv1": "conv2d_5",
    "block2.bn2": "batch_normalization_4",
    "block2.conv2": "conv2d_6",
    "block2.shortcut": "conv2d_7",
    "block3.bn1": "batch_normalization_5",
    "block3.conv1": "conv2d_8",
    "block3.bn2": "batch_normalization_6",
    "block3.conv2": "conv2d_9",
    "block3.shortcut": "conv2d_10",
    # DroNet heads (relative to DroNet, not its backbone).
    "steering": "dense_1",
    "collision": "dense_2",
}

# PyTorch parameter suffix -> Keras weight name, per layer kind.
_CONV_OR_DENSE = {"weight": "kernel", "bias": "bias"}
_BATCH_NORM = {
    "weight": "gamma",
    "bias": "beta",
    "running_mean": "moving_mean",
    "running_var": "moving_variance",
}

# Keras BatchNormalization(momentum=0.99, epsilon=1e-3): PyTorch's momentum is 1 - Keras'.
_BN_EPS = 1e-3
_BN_MOMENTUM = 0.01


def tf_same_padding(size: int, kernel: int, stride: int) -> tuple[int, int]:
    """TensorFlow "same" padding ``(before, after)`` along one axis.

    The output has ``ceil(size / stride)`` samples; an odd total padding puts the extra pixel
    after (bottom/right), unlike PyTorch's symmetric ``padding=``.
    """
    out = math.ceil(size / stride)
    total = max((out - 1) * stride + kernel - size, 0)
    return total // 2, total - total // 2


class Conv2dSame(nn.Conv2d):
    """``nn.Conv2d`` with TensorFlow "same" padding computed from the input size at run time."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1):
        super().__init__(in_channels, out_channels, kernel_size, stride=stride, padding=0)

    def forward(self, x: Tensor) -> Tensor:
        top, bottom = tf_same_padding(x.shape[-2], self.kernel_size[0], self.stride[0])
        left, right = tf_same_padding(x.shape[-1], self.kernel_size[1], self.stride[1])
        if top or bottom or left or right:
            x = F.pad(x, (left, right, top, bottom))
        return super().forward(x)


def _glorot_uniform_(layer: nn.Conv2d | nn.Linear) -> None:
    nn.init.xavier_uniform_(layer.weight)
    nn.init.zeros_(layer.bias)


def _he_normal_(conv: nn.Conv2d) -> None:
    # Keras 2's he_normal draws from a normal truncated at 2 std, rescaled to keep the variance.
    fan_in = conv.weight[0].numel()
    std = math.sqrt(2.0 / fan_in) / 0.87962566103423978
    nn.init.trunc_normal_(conv.weight, std=std, a=-2 * std, b=2 * std)
    nn.init.zeros_(conv.bias)


class ResidualBlock(nn.Module):
    """DroNet's pre-activation block: halves the size, ``in_channels -> out_channels``."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.bn1 = nn.BatchNorm2d(in_channels, eps=_BN_EPS, momentum=_BN_MOMENTUM)
        self.conv1 = Conv2dSame(in_channels, out_channels, 3, stride=2)
        self.bn2 = nn.BatchNorm2d(out_channels, eps=_BN_EPS, momentum=_BN_MOMENTUM)
        self.conv2 = Conv2dSame(out_channels, out_channels, 3, stride=1)
        self.shortcut = Conv2dSame(in_channels, out_channels, 1, stride=2)
        _he_normal_(self.conv1)
        _he_normal_(self.conv2)
        _glorot_uniform_(self.shortcut)

    def forward(self, x: Tensor) -> Tensor:
        y = self.conv1(F.relu(self.bn1(x)))
        y = self.conv2(F.relu(self.bn2(y)))
        return self.shortcut(x) + y  # the shortcut reads the block input, before BN/ReLU


@BACKBONES.register("resnet8")
class ResNet8(FrameBackbone):
    """DroNet's ResNet-8 applied to every frame: ``(B,T,C,200,200) -> (B,T,128,7,7)``.

    The trunk of Loquercio et al. (2018).

    The returned maps are ``ReLU(add_3)``: DroNet applies its ReLU after flattening, which is the
    same thing, and a fuser wants the activated maps.

    Args:
        in_channels: 1 for gray like DroNet, 3 for RGB.
        image_size: Square input size in pixels (DroNet: 200).
        pretrained: Weights to load (a file or ``zoo:dronet``), see :meth:`weight_layout`.
    """

    def __init__(
        self, in_channels: int = 1, image_size: int = 200, pretrained: str | Path | None = None
    ) -> None:
        if in_channels not in (1, 3):
            raise ValueError(f"in_channels must be 1 (gray) or 3 (RGB), got {in_channels}")
        if image_size < 5:
            # The 5x5/2 conv halves the image before the 3x3 max-pool: 5 px leave it 3x3.
            raise ValueError(
                f"image_size must be >= 5 (the 3x3 max-pool runs on the stride-2 conv's output), "
                f"got {image_size}"
            )
        # DroNet takes pixels in [0, 1]: mean 0, std 1.
        spec = InputSpec(
            (image_size, image_size),
            channels=in_channels,
            mean=(0.0,) * in_channels,
            std=(1.0,) * in_channels,
        )
        super().__init__(out_channels=128, input_spec=spec)
        self.conv1 = Conv2dSame(in_channels, 32, 5, stride=2)
        self.pool = nn.MaxPool2d(kernel_size=3, stride=2)  # padding 0 == Keras "valid"
        self.block1 = ResidualBlock(32, 32)
        self.block2 = ResidualBlock(32, 64)
        self.block3 = ResidualBlock(64, 128)
        _glorot_uniform_(self.conv1)
        self.pretrained = None if pretrained is None else str(pretrained)
        if pretrained is not None:
            self.load_pretrained(pretrained)

    def weight_layout(self) -> WeightLayout:
        """ResNet-8 or DroNet keys (``backbone.*``; the dense layers ignored), or DroNet's Keras 2
        HDF5 (:data:`KERAS_NAMES`). Gray weights are spread over RGB when ``in_channels=3`` (see
        the module docstring); RGB weights do not fit a gray net."""
        return WeightLayout(what="ResNet-8", strict=True, convert=_resnet8_from_published)

    def forward_frames(self, x: Tensor) -> Tensor:
        x = self.pool(self.conv1(x))
        x = self.block3(self.block2(self.block1(x)))
        return F.relu(x)

    def feature_shape(self, num_frames: int) -> tuple[int, int, int]:
        def side(n: int) -> int:
            n = math.ceil(n / 2)  # conv1, "same"
            n = (n - 3) // 2 + 1  # max-pool, "valid"
            for _ in range(3):  # the blocks' stride-2 "same" convs
                n = math.ceil(n / 2)
            return n

        h, w = self.input_spec.image_size
        return num_frames, side(h), side(w)


class DroNet(nn.Module):
    """The whole DroNet: ResNet-8 + steering and collision outputs, for single frames.

    Args:
        in_channels: 1 for gray like DroNet, 3 for RGB.
        image_size: Square input size in pixels (DroNet: 200, giving 6272 features).
        dropout: Dropout before both dense layers.
    """

    def __init__(self, in_channels: int = 1, image_size: int = 200, dropout: float = 0.5) -> None:
        super().__init__()
        self.backbone = ResNet8(in_channels=in_channels, image_size=image_size)
        _, h, w = self.backbone.feature_shape(1)
        in_features = self.backbone.out_channels * h * w
        self.dropout = nn.Dropout(dropout)
        self.steering = nn.Linear(in_features, 1)
        self.collision = nn.Linear(in_features, 1)
        _glorot_uniform_(self.steering)
        _glorot_uniform_(self.collision)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Map frames ``(B, C, H, W)`` in [0, 1] to ``(steering, collision_probability)``, each
        ``(B, 1)``."""
        maps = self.backbone.forward_frames(x)  # already ReLU'd: DroNet's post-flatten ReLU
        # Keras flattens channels-last maps: H, W, C order, which its dense kernels expect.
        flat = self.dropout(torch.flatten(maps.permute(0, 2, 3, 1), start_dim=1))
        return self.steering(flat), torch.sigmoid(self.collision(flat))

    def weight_layout(self) -> WeightLayout:
        """DroNet keys, or DroNet's Keras 2 HDF5 (``model_weights.h5``, :data:`KERAS_NAMES`)."""

        def convert(state: dict[str, Tensor], module: nn.Module) -> dict[str, Tensor]:
            return dronet_state_from_keras(state) if _is_keras(state) else state

        return WeightLayout(what="DroNet", strict=True, convert=convert)


def _is_keras(state: Mapping[str, Tensor]) -> bool:
    """Keys ``layer/weight``, as :func:`ttczoo.models.weights.read_weights` reads a Keras file."""
    return bool(state) and all("/" in k for k in state)


def _keras_shape(kind: str, torch_shape: tuple[int, ...]) -> tuple[int, ...]:
    """The Keras shape of a weight whose PyTorch shape is ``torch_shape``."""
    if kind == "conv":
        out, inp, kh, kw = torch_shape
        return kh, kw, inp, out
    if kind == "dense":
        return tuple(reversed(torch_shape))
    return torch_shape


def _to_torch(kind: str, keras: Tensor) -> Tensor:
    if kind == "conv":
        return keras.permute(3, 2, 0, 1)  # (kh, kw, in, out) -> (out, in, kh, kw)
    if kind == "dense":
        return keras.T  # (in, out) -> (out, in)
    return keras


def dronet_state_from_keras(keras: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """DroNet's Keras 2 weights (``layer/weight`` keys) -> a ``DroNet(in_channels=1)`` state dict.

    Keras kernels are ``(kh, kw, in, out)`` (conv) and ``(in, out)`` (dense); BatchNormalization
    holds ``gamma, beta, moving_mean, moving_variance``. Keras flattens channels-last maps in H, W,
    C order before its dense layers, and :meth:`DroNet.forward` flattens in the same order, so the
    dense kernels need a transpose only.

    Raises:
        KeyError: A layer or weight DroNet needs is missing (named, with the PyTorch key).
        ValueError: A shape differs (layer, expected, found), or a layer with weights DroNet lacks.
    """
    layers: dict[str, dict[str, Tensor]] = {}
    for key, value in keras.items():
        layer, _, weight = key.rpartition("/")
        layers.setdefault(layer, {})[weight] = value
    with torch.device("meta"):
        target = DroNet(in_channels=1).state_dict()
    state: dict[str, Tensor] = {}
    for module, layer in KERAS_NAMES.items():
        prefix = module if module in ("steering", "collision") else f"backbone.{module}"
        is_bn = f"{prefix}.running_mean" in target
        if layer not in layers:
            raise KeyError(
                f"no weights for Keras layer {layer!r} (PyTorch {prefix!r}); "
                f"layers with weights: {', '.join(sorted(layers)) or '(none)'}"
            )
        for suffix, keras_name in (_BATCH_NORM if is_bn else _CONV_OR_DENSE).items():
            key = f"{prefix}.{suffix}"
            shape = tuple(target[key].shape)
            kind = "vector" if len(shape) == 1 else ("conv" if len(shape) == 4 else "dense")
            if keras_name not in layers[layer]:
                raise KeyError(
                    f"Keras layer {layer!r} has no {keras_name!r} (needed for {key!r}); "
                    f"it holds {', '.join(sorted(layers[layer]))}"
                )
            value = layers[layer][keras_name]
            expected = _keras_shape(kind, shape)
            if tuple(value.shape) != expected:
                raise ValueError(
                    f"Keras layer {layer!r} weight {keras_name!r}: expected shape "
                    f"{expected}, found {tuple(value.shape)}"
                )
            state[key] = _to_torch(kind, value.float()).contiguous()
        if is_bn:
            state[f"{prefix}.num_batches_tracked"] = torch.tensor(0, dtype=torch.long)
    unknown = sorted(set(layers) - set(KERAS_NAMES.values()))
    if unknown:
        raise ValueError(f"Keras layers with weights that DroNet lacks: {unknown}")
    return state


def _resnet8_from_published(state: dict[str, Tensor], module: nn.Module) -> dict[str, Tensor]:
    """ResNet-8 keys from a Keras file or a DroNet state dict, with the stem fitted to RGB."""
    if _is_keras(state):
        state = dronet_state_from_keras(state)
    if any(k.startswith("backbone.") for k in state):  # a DroNet state dict
        state = {k[len("backbone.") :]: v for k, v in state.items() if k.startswith("backbone.")}
    stem = state.get("conv1.weight")
    channels = module.input_spec.channels
    if stem is not None and stem.ndim == 4 and stem.shape[1] != channels:
        if stem.shape[1] == 1 and channels == 3:
            luma = stem.new_tensor(_GRAY_WEIGHTS).view(1, 3, 1, 1)
            state = {**state, "conv1.weight": stem * luma}
        else:
            raise ValueError(
                f"conv1.weight has {stem.shape[1]} input channel(s); this ResNet8 takes "
                f"{channels} (only gray -> RGB is converted)"
            )
    return state
