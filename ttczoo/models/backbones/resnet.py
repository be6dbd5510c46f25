"""ResNet-18/34/50 trunks: He, Zhang, Ren and Sun, *Deep Residual Learning for Image
Recognition* (CVPR 2016), as a per-frame stream for the TTC nets of Manglik et al. (IROS 2019).

Built with torchvision's own ``ResNet`` class and laid out like ``resnet18()`` etc. without
``avgpool`` and ``fc``: the state-dict keys are ``conv1.weight``, ``bn1.*``,
``layer1.0.conv1.weight`` ... ``layer4.*``, and the output is the last stage's feature maps
(512, 512 or 2048 channels; 7 x 7 at 224 px).

    (N,3,224,224) -conv1 7x7/2-> 112 -maxpool 3x3/2-> 56 -layer1-> 56 -layer2-> 28
      -layer3-> 14 -layer4-> (N, C', 7, 7)

Weights: random (torchvision's initialisation) unless ``pretrained`` names a local file holding a
torchvision-format state dict of the same depth, e.g. ImageNet weights saved from torchvision.
``fc.*`` is ignored; nothing is downloaded.
"""

from __future__ import annotations

import math
from typing import ClassVar

from torch import Tensor

from ttczoo.models.backbones.base import FrameBackbone
from ttczoo.models.parts import BACKBONES
from ttczoo.models.spec import InputSpec
from ttczoo.models.weights import WeightLayout

__all__ = ["RESNET_DEPTHS", "ResNet", "ResNet18", "ResNet34", "ResNet50"]

# depth -> (torchvision block class name, blocks per stage); torchvision's resnet18/34/50.
RESNET_DEPTHS: dict[int, tuple[str, tuple[int, int, int, int]]] = {
    18: ("BasicBlock", (2, 2, 2, 2)),
    34: ("BasicBlock", (3, 4, 6, 3)),
    50: ("Bottleneck", (3, 4, 6, 3)),
}

_STEM = ("conv1", "bn1", "relu", "maxpool")
_STAGES = ("layer1", "layer2", "layer3", "layer4")


class ResNet(FrameBackbone):
    """A torchvision ResNet up to ``layer4``, applied to every frame.

    ``(B,T,3,H,W) -> (B,T,C',h,w)`` with ``C' = 512`` (18, 34) or ``2048`` (50) and
    ``h = ceil(H / 32)``.

    Args:
        depth: 18, 34 or 50.
        image_size: Square input size in pixels (the paper: 224).
        pretrained: Path of a torchvision-format state dict of that depth.
    """

    def __init__(self, depth: int = 18, image_size: int = 224, pretrained: str | None = None):
        if depth not in RESNET_DEPTHS:
            raise ValueError(f"depth must be one of {sorted(RESNET_DEPTHS)}, got {depth}")
        # Imported here: torchvision takes seconds to import, and most commands never need it.
        from torchvision.models import resnet as tv_resnet

        block_name, layers = RESNET_DEPTHS[depth]
        block = getattr(tv_resnet, block_name)
        out_channels = 512 * block.expansion
        spec = InputSpec((image_size, image_size))  # RGB, ImageNet mean and std
        super().__init__(out_channels=out_channels, input_spec=spec)
        self.depth = depth
        # torchvision's builder, with a 1-way fc instead of 1000-way; the fc is then dropped.
        full = tv_resnet.ResNet(block, list(layers), num_classes=1)
        for name in (*_STEM, *_STAGES):
            self.add_module(name, getattr(full, name))
        self.pretrained = pretrained
        if pretrained is not None:
            self.load_pretrained(pretrained)

    def forward_frames(self, x: Tensor) -> Tensor:
        for name in (*_STEM, *_STAGES):
            x = getattr(self, name)(x)
        return x

    def feature_shape(self, num_frames: int) -> tuple[int, int, int]:
        # conv1 (7x7/2, pad 3), maxpool (3x3/2, pad 1) and the first convs of layer2-4
        # (3x3/2, pad 1) each map n to (n - 1) // 2 + 1 = ceil(n / 2).
        h, w = self.input_spec.image_size
        return num_frames, math.ceil(h / 32), math.ceil(w / 32)

    def weight_layout(self) -> WeightLayout:
        """A torchvision ResNet state dict of this depth; ``fc.*`` is ignored."""
        return WeightLayout(what=f"ResNet-{self.depth}", ignore=("fc.",))


class _FixedDepth(ResNet):
    """A :class:`ResNet` of the class's ``DEPTH``: the registered ``resnet18/34/50``.

    Args:
        image_size: Square input size in pixels (the paper: 224).
        pretrained: Path of a torchvision-format state dict of that depth.
    """

    DEPTH: ClassVar[int]

    def __init__(self, image_size: int = 224, pretrained: str | None = None) -> None:
        super().__init__(self.DEPTH, image_size=image_size, pretrained=pretrained)


@BACKBONES.register("resnet18")
class ResNet18(_FixedDepth):
    """ResNet-18 trunk (512 channels); see :class:`ResNet`."""

    DEPTH = 18


@BACKBONES.register("resnet34")
class ResNet34(_FixedDepth):
    """ResNet-34 trunk (512 channels); see :class:`ResNet`."""

    DEPTH = 34


@BACKBONES.register("resnet50")
class ResNet50(_FixedDepth):
    """ResNet-50 trunk (2048 channels); see :class:`ResNet`."""

    DEPTH = 50
