"""What AlexNet and VGG-16 share: a torchvision classifier's ``features`` trunk, frame by frame.

    (B,T,3,H,W) -fold-> (B*T,3,H,W) -features-> (B*T,C',h,w) -unfold-> (B,T,C',h,w)

Both read ImageNet-normalised RGB and take their weights from a torchvision-format state dict
of the whole classifier: ``features.*`` is loaded, ``classifier.*`` ignored, nothing downloaded.
"""

from __future__ import annotations

from typing import ClassVar

from torch import Tensor, nn

from ttczoo.models.backbones.base import FrameBackbone
from ttczoo.models.spec import InputSpec
from ttczoo.models.weights import WeightLayout

__all__ = ["FeaturesBackbone"]


class FeaturesBackbone(FrameBackbone):
    """Base class for a torchvision ``features`` trunk applied to every frame.

    Subclasses check ``image_size``, build the trunk and set ``what``, the model's name in
    messages (``"VGG-16"``).

    Args:
        features: The trunk, laid out like torchvision's ``<model>().features``.
        out_channels: Channels of the trunk's output.
        image_size: Square input size in pixels.
        pretrained: A torchvision-format state dict file (or ``zoo:NAME``) to load
            ``features.*`` from.
    """

    what: ClassVar[str]

    def __init__(
        self,
        features: nn.Sequential,
        *,
        out_channels: int,
        image_size: int,
        pretrained: str | None,
    ) -> None:
        spec = InputSpec((image_size, image_size))  # RGB, ImageNet mean and std
        super().__init__(out_channels=out_channels, input_spec=spec)
        self.features = features
        self.pretrained = pretrained
        if pretrained is not None:
            self.load_pretrained(pretrained)

    def forward_frames(self, x: Tensor) -> Tensor:
        return self.features(x)

    def weight_layout(self) -> WeightLayout:
        """A torchvision classifier's state dict: ``features.*`` loaded, ``classifier.*`` not."""
        # The trunk sits under ``features`` here as in torchvision, so the keys match as they are.
        return WeightLayout(what=self.what, ignore=("classifier.",))
