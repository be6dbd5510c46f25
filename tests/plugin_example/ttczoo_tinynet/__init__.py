"""ttczoo-tinynet: a worked example of a backbone shipped as a ttczoo plugin.

Not from a paper; weights are random. Installed, the package's entry point (``pyproject.toml``,
group ``ttczoo.plugins``) makes ttczoo import it on the first registry look-up, and the decorator
below registers ``tinynet``; like every backbone, it takes its input size as an argument::

    python -m ttczoo fit --config configs/quickstart.yaml --model.backbone tinynet \
        --model.backbone_args '{image_size: 64, width: 16}'

    (B,T,3,H,W) --fold T into B--> (B*T,3,H,W) --conv 3x3/2, ReLU, conv 3x3/2, ReLU-->
      (B*T,width,H/4,W/4) --unfold--> (B,T,width,H/4,W/4)
"""

from __future__ import annotations

import math

from torch import Tensor, nn

from ttczoo.models import BACKBONES, FrameBackbone, InputSpec

__all__ = ["TinyNet", "tinynet"]


class TinyNet(FrameBackbone):
    """Two strided 3x3 convs applied to every frame: ``(B,T,3,H,W) -> (B,T,width,H/4,W/4)``.

    Args:
        image_size: Square input size in pixels (``model.backbone_args.image_size``); the net
            resizes the frames the data serves to it.
        width: Channels of the output maps (``out_channels``; the fuser's width follows).
    """

    def __init__(self, image_size: int = 64, width: int = 16) -> None:
        # RGB with ImageNet mean/std; the net's input adapter resizes and normalises for us.
        spec = InputSpec((image_size, image_size), channels=3)
        super().__init__(out_channels=width, input_spec=spec)
        self.layers = nn.Sequential(
            nn.Conv2d(3, width // 2, kernel_size=3, stride=2, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(width // 2, width, kernel_size=3, stride=2, padding=1),
            nn.ReLU(inplace=True),
        )

    def forward_frames(self, x: Tensor) -> Tensor:
        """Frames ``(N, 3, H, W)`` -> maps ``(N, width, ceil(H/4), ceil(W/4))``."""
        return self.layers(x)

    def feature_shape(self, num_frames: int) -> tuple[int, int, int]:
        # Optional: the base class finds (T', h, w) by a dry run; a formula is just cheaper.
        h, w = self.input_spec.image_size
        return num_frames, math.ceil(h / 4), math.ceil(w / 4)


@BACKBONES.register("tinynet")
def tinynet(image_size: int = 64, width: int = 16) -> TinyNet:
    """A two-layer example backbone; see :class:`TinyNet`."""
    return TinyNet(image_size=image_size, width=width)
