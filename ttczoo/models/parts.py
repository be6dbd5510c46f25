"""The part registries: every backbone, temporal fuser and head, by name.

``ttczoo.models`` imports each part module, whose decorators register it here; third-party parts
come in through the ``ttczoo.plugins`` entry-point group on the first look-up.

    BACKBONES.get("vgg16")        # the class
    BACKBONES.build("vgg16", image_size=112)
    HEADS.names()                 # ['bins', 'gaussian', 'regression', ...]
"""

from ttczoo.registry import Registry

__all__ = ["BACKBONES", "FUSERS", "HEADS"]

BACKBONES = Registry("backbone")
FUSERS = Registry("fuser")
HEADS = Registry("head")
