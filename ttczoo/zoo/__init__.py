"""The zoo: published checkpoints by name — verified, offline-friendly, reproducible.

    import ttczoo.zoo
    ttczoo.zoo.list()                                   # entry names
    ttczoo.zoo.info("resnet8_concat6.synth")            # its manifest (metrics, input spec, ...)
    net = ttczoo.zoo.load("resnet8_concat6.synth")      # TTCNet, eval mode, weights verified
    ttc_s = net.seconds(net(clip_uint8))                # clip (B, T, 3, H, W)

Manifests live in ``zoo/`` (one YAML per entry, see :mod:`ttczoo.zoo.manifest`); files are
safetensors, hashed before use, shipped in ``zoo/`` or downloaded into ``$TTCZOO_HOME/zoo``.
Backbone initialisations load by name too: ``resnet8`` with ``pretrained: zoo:dronet``.
CLI: ``python -m ttczoo zoo list|show|get|verify|add|import|table``.
"""

from __future__ import annotations

from ttczoo.zoo.core import (
    build_model,
    entry_file,
    get,
    info,
    list,
    load,
    manifests,
    verify,
    zoo_dirs,
)
from ttczoo.zoo.errors import ZooError
from ttczoo.zoo.manifest import FORMAT_VERSION, Manifest

__all__ = [
    "FORMAT_VERSION",
    "Manifest",
    "ZooError",
    "build_model",
    "entry_file",
    "get",
    "info",
    "list",
    "load",
    "manifests",
    "resolve_weights",
    "verify",
    "zoo_dirs",
]


def resolve_weights(reference: str) -> str:
    """``zoo:NAME`` -> the verified local file of entry NAME (for a backbone's ``pretrained``)."""
    name = reference.removeprefix("zoo:")
    manifest = info(name)
    if manifest.kind == "ttcnet":
        raise ZooError(
            f"zoo entry {name!r} is a whole TTCNet, not a backbone initialisation; start from it "
            f"with model.zoo: {name} (TTCModule.from_zoo), or pick a backbone or dronet entry"
        )
    return str(entry_file(manifest))
