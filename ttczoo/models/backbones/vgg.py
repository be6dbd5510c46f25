"""VGG-16 convolutional trunk, the per-frame stream of Manglik et al. (IROS 2019).

Architecture: Simonyan & Zisserman, *Very Deep Convolutional Networks for Large-Scale Image
Recognition* (ICLR 2015), configuration D, laid out exactly like torchvision's
``vgg16().features`` (31 layers, final max-pool included: 512 x 7 x 7 at 224 px), so its
state-dict keys are ``features.0.weight`` ... ``features.28.bias``.

Weights: random (torchvision's initialisation) unless ``pretrained`` names a local file holding a
torchvision-format VGG-16 state dict, e.g. ImageNet weights saved from torchvision or the paper's
PASCAL-VOC fine-tuned net with its 20-way classifier. Only ``features.*`` is used; nothing is
downloaded.
"""

from __future__ import annotations

from torch import nn

from ttczoo.models.backbones.features import FeaturesBackbone
from ttczoo.models.parts import BACKBONES

__all__ = ["VGG16", "make_vgg16_features"]

# Configuration D: output channels of each 3x3 conv, "M" = 2x2/2 max-pool.
_VGG16_LAYERS: tuple[int | str, ...] = (
    64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M",
)  # fmt: skip


def make_vgg16_features() -> nn.Sequential:
    """torchvision's ``vgg16(weights=None).features``, built without the 120M-value classifier."""
    layers: list[nn.Module] = []
    in_channels = 3
    for item in _VGG16_LAYERS:
        if item == "M":
            layers.append(nn.MaxPool2d(kernel_size=2, stride=2))
        else:
            conv = nn.Conv2d(in_channels, int(item), kernel_size=3, padding=1)
            # Same initialisation as torchvision's VGG, so training from scratch matches it.
            nn.init.kaiming_normal_(conv.weight, mode="fan_out", nonlinearity="relu")
            nn.init.zeros_(conv.bias)
            layers += [conv, nn.ReLU(inplace=True)]
            in_channels = int(item)
    return nn.Sequential(*layers)


@BACKBONES.register("vgg16")
class VGG16(FeaturesBackbone):
    """VGG-16 ``features`` applied to every frame: ``(B,T,3,H,W) -> (B,T,512,H/32,W/32)``.

    Manglik et al. (2019)'s per-frame stream.

    Args:
        image_size: Square input size in pixels (the paper: 224).
        pretrained: Path of a torchvision-format VGG-16 state dict to load ``features.*`` from.
    """

    what = "VGG-16"

    def __init__(self, image_size: int = 224, pretrained: str | None = None) -> None:
        if image_size < 32:
            raise ValueError(
                f"image_size must be >= 32 (VGG-16 halves it 5 times), got {image_size}"
            )
        super().__init__(
            make_vgg16_features(), out_channels=512, image_size=image_size, pretrained=pretrained
        )

    def feature_shape(self, num_frames: int) -> tuple[int, int, int]:
        # Convs keep the size (3x3, padding 1); each of the 5 pools floors a halving.
        h, w = self.input_spec.image_size
        return num_frames, h // 32, w // 32
