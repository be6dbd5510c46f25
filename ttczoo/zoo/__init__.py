"""The zoo: published checkpoints by name — verified, offline-friendly, reproducible.

    import ttczoo.zoo
    ttczoo.zoo.list()                                   # entry names
    ttczoo.zoo.info("resnet8_concat6.synth")            # its manifest (metrics, input spec, ...)
    net = ttczoo.zoo.load("resnet8_concat6.synth")      # TTCNet, eval mode, weights verified
    ttc_s = net.predict_seconds(clip_uint8)             # clip (B, T, 3, H, W) -> [0, 6] s

Manifests live in ``zoo/`` (one YAML per entry, see :mod:`ttczoo.zoo.manifest`); files are
safetensors, hashed before use, shipped in ``zoo/`` or downloaded into ``$TTCZOO_HOME/zoo``.
``zoo:NAME`` names an entry's weights anywhere weights are named: ``init_weights: zoo:NAME`` for
a whole net, ``pretrained: zoo:dronet`` for a backbone; ``--config zoo:NAME`` reads an entry as
a config (:func:`entry_config`). This package imports :mod:`ttczoo.models` only.
CLI: ``python -m ttczoo zoo list|show|config|get|verify|add|import|table``.
"""

from __future__ import annotations

from ttczoo.registry import WEIGHT_SOURCES
from ttczoo.zoo.core import (
    build_model,
    entry_config,
    entry_config_yaml,
    entry_file,
    get,
    info,
    list,
    load,
    manifests,
    resolve_weights,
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
    "entry_config",
    "entry_config_yaml",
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

# ``zoo:NAME`` wherever weights are named (init_weights, a backbone's pretrained). The package
# is also a ``ttczoo.plugins`` entry point, so the first weights look-up imports it.
WEIGHT_SOURCES.register("zoo")(resolve_weights)
