"""Models: backbones, fusers and heads found by name, assembled into a :class:`TTCNet`.

Importing this package registers every built-in part in :mod:`ttczoo.models.parts`. Nothing here
imports Lightning, the data, the zoo or the converters.
"""

from ttczoo.models.parts import BACKBONES, FUSERS, HEADS

# Importing each part module runs its @register decorators.
from ttczoo.models import backbones as backbones  # isort: skip
from ttczoo.models import fusers as fusers  # isort: skip
from ttczoo.models import heads as heads  # isort: skip
from ttczoo.models.backbones.base import Backbone, FrameBackbone
from ttczoo.models.heads import Head
from ttczoo.models.net import TTCNet, create_model, list_models, set_channels_last
from ttczoo.models.spec import InputSpec
from ttczoo.models.weights import LoadReport, WeightLayout, load_weights

__all__ = [
    "BACKBONES",
    "FUSERS",
    "HEADS",
    "Backbone",
    "FrameBackbone",
    "Head",
    "InputSpec",
    "LoadReport",
    "TTCNet",
    "WeightLayout",
    "create_model",
    "list_models",
    "load_weights",
    "set_channels_last",
]
