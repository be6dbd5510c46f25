"""AlexNet trunk, the single-image baseline of Gandhi, Pinto and Gupta, *Learning to Fly by
Crashing* (IROS 2017), as compared against in Manglik et al. (IROS 2019).

Architecture: Krizhevsky, *One weird trick for parallelizing convolutional neural networks*
(2014), the single-tower AlexNet laid out exactly like torchvision's ``alexnet().features``
(13 layers, last max-pool included: 256 x 6 x 6 at 224 px), so its state-dict keys are
``features.0.weight`` ... ``features.10.bias``.

    (N,3,224,224) -11x11/4 conv-> 55 -3x3/2 pool-> 27 -5x5 conv, pool-> 13 -3 convs, pool-> 6

Weights: random (PyTorch's default initialisation, as torchvision's AlexNet) unless
``pretrained`` names a local file holding a torchvision-format AlexNet state dict, e.g. ImageNet
weights saved from torchvision. Only ``features.*`` is used; ``classifier.*`` is ignored and
nothing is downloaded.
"""

from __future__ import annotations

from torch import nn

from ttczoo.models.backbones.features import FeaturesBackbone
from ttczoo.models.parts import BACKBONES

__all__ = ["AlexNet", "make_alexnet_features"]

# Smallest side the three 3x3/2 max-pools still leave a pixel of: (63 - 7) // 4 + 1 = 15 -> 1.
_MIN_SIZE = 63


def make_alexnet_features() -> nn.Sequential:
    """torchvision's ``alexnet(weights=None).features``, without the 58M-value classifier."""
    return nn.Sequential(
        nn.Conv2d(3, 64, kernel_size=11, stride=4, padding=2),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(kernel_size=3, stride=2),
        nn.Conv2d(64, 192, kernel_size=5, padding=2),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(kernel_size=3, stride=2),
        nn.Conv2d(192, 384, kernel_size=3, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(384, 256, kernel_size=3, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(256, 256, kernel_size=3, padding=1),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(kernel_size=3, stride=2),
    )


@BACKBONES.register("alexnet")
class AlexNet(FeaturesBackbone):
    """AlexNet ``features`` applied to every frame: ``(B,T,3,H,W) -> (B,T,256,h,w)``.

    The trunk of Gandhi et al. (2017)'s single-image baseline.

    Args:
        image_size: Square input size in pixels (torchvision's AlexNet: 224, giving 6 x 6).
        pretrained: Path of a torchvision-format AlexNet state dict to load ``features.*`` from.
    """

    what = "AlexNet"

    def __init__(self, image_size: int = 224, pretrained: str | None = None) -> None:
        if image_size < _MIN_SIZE:
            raise ValueError(
                f"image_size must be >= {_MIN_SIZE} (AlexNet's stride-4 conv and three "
                f"3x3/2 max-pools leave no pixel below it), got {image_size}"
            )
        super().__init__(
            make_alexnet_features(), out_channels=256, image_size=image_size, pretrained=pretrained
        )

    def feature_shape(self, num_frames: int) -> tuple[int, int, int]:
        def side(n: int) -> int:
            n = (n + 2 * 2 - 11) // 4 + 1  # conv 11x11/4, padding 2
            for _ in range(3):  # the 3x3/2 max-pools; the other convs keep the size
                n = (n - 3) // 2 + 1
            return n

        h, w = self.input_spec.image_size
        return num_frames, side(h), side(w)
