"""Tiny zoo entries written by the tests: a resnet8 TTCNet at 32 px, its weights and manifest."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ttczoo.models import create_model
from ttczoo.zoo.manifest import write_manifest
from ttczoo.zoo.publish import save_safetensors, ttcnet_manifest

REPO_ZOO = Path(__file__).resolve().parents[2] / "zoo"
FORMAT1_DIR = Path(__file__).resolve().parent / "fixtures" / "format1"
FORMAT1_NAME = "resnet8_concat2.format1"

# The architecture of the format-1 fixture and of the tiny entries the tests write.
TINY_ARCH: dict[str, Any] = {
    "backbone": "resnet8",
    "backbone_args": {"in_channels": 3},
    "fuser": "concat",
    "fuser_args": {"reduced_channels": 4},
    "head": "regression",
    "head_args": {"hidden_features": 8},
}
TINY_FRAMES, TINY_SIZE, TINY_MEAN = 2, 32, 2.5


def tiny_net(seed: int = 0, target_mean: float = TINY_MEAN):
    """The tiny TTCNet, randomly initialised from ``seed``."""
    torch.manual_seed(seed)
    return create_model(
        TINY_ARCH["backbone"],
        TINY_ARCH["fuser"],
        TINY_ARCH["head"],
        num_frames=TINY_FRAMES,
        image_size=TINY_SIZE,
        backbone_args=TINY_ARCH["backbone_args"],
        fuser_args=TINY_ARCH["fuser_args"],
        head_args=TINY_ARCH["head_args"],
        target_mean=target_mean,
    ).eval()


def tiny_clip(seed: int = 1, frames: int = TINY_FRAMES, size: int = TINY_SIZE) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (1, frames, 3, size, size), generator=gen, dtype=torch.uint8)


def write_tiny_entry(
    folder: Path,
    name: str = "resnet8_concat2.tiny",
    *,
    seed: int = 0,
    url_source: Path | None = None,
    metrics: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """A tiny ttcnet entry in ``folder``: shipped next to its manifest, or (``url_source``) a
    ``file://`` URL entry whose file is written at ``url_source`` and not shipped.

    Returns:
        The manifest fields and the state dict the file holds.
    """
    net = tiny_net(seed)
    state = {k: v.clone() for k, v in net.state_dict().items()}
    weights = url_source if url_source is not None else folder / f"{name}.safetensors"
    sha, size = save_safetensors(state, weights)
    data = ttcnet_manifest(
        net,
        name=name,
        description=f"tiny test entry {name}",
        architecture=TINY_ARCH,
        horizon_s=6.0,
        fps=10.0,
        frame_stride=1,
        file_name=weights.name,
        sha256=sha,
        size=size,
        licence="MIT",
        citation="the tests",
    )
    if url_source is not None:
        del data["file"]["path"]
        data["file"]["url"] = url_source.resolve().as_uri()
    if metrics is not None:
        data["metrics"] = metrics
    write_manifest(data, folder / f"{name}.yaml")
    return data, state


# --- the format-1 fixture's weights, written byte for byte ----------------------------------
#
# tests/zoo/fixtures/format1/resnet8_concat2.format1.yaml states the sha256 of this file. A
# checkpoint of the tiny architecture is ~1.2 MB, too big to keep in the repo, so the file is
# made here from a formula (no random generator) and serialised by hand (no library version can
# change its bytes). Run `python -m tests.zoo.helpers` to print its hash.


def format1_state() -> dict[str, torch.Tensor]:
    """Deterministic tensors with the tiny architecture's keys and shapes."""
    own = tiny_net().state_dict()
    state: dict[str, torch.Tensor] = {}
    for i, (key, ref) in enumerate(sorted(own.items())):
        n = ref.numel()
        ramp = (np.arange(n, dtype=np.int64) * 7919 + 104729 * i) % 2001 - 1000  # [-1000, 1000]
        if key.endswith("num_batches_tracked"):
            values = np.zeros(n, dtype=np.int64)
        elif key == "target_mean":
            values = np.full(n, TINY_MEAN)
        elif key.endswith("running_var"):
            values = 1.0 + ramp / 2000.0
        else:
            fan_in = int(np.prod(ref.shape[1:])) if ref.ndim > 1 else 1
            values = ramp / 1000.0 / math.sqrt(fan_in)
        dtype = np.int64 if ref.dtype == torch.int64 else np.float32
        state[key] = torch.from_numpy(values.astype(dtype).reshape(tuple(ref.shape)))
    return state


_DTYPES = {torch.float32: "F32", torch.int64: "I64"}


def write_safetensors_bytes(state: dict[str, torch.Tensor], path: Path) -> Path:
    """The safetensors format by hand: u64 header length, JSON header, little-endian data."""
    header: dict[str, Any] = {}
    chunks, offset = [], 0
    for key in sorted(state):
        data = state[key].contiguous().numpy().astype(state[key].numpy().dtype.newbyteorder("<"))
        raw = data.tobytes()
        header[key] = {
            "dtype": _DTYPES[state[key].dtype],
            "shape": list(state[key].shape),
            "data_offsets": [offset, offset + len(raw)],
        }
        chunks.append(raw)
        offset += len(raw)
    text = json.dumps(header, separators=(",", ":"), sort_keys=True).encode()
    text += b" " * (-len(text) % 8)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(struct.pack("<Q", len(text)) + text + b"".join(chunks))
    return path


if __name__ == "__main__":
    import tempfile

    from ttczoo.zoo.store import sha256_file

    with tempfile.TemporaryDirectory() as tmp:
        out = write_safetensors_bytes(format1_state(), Path(tmp) / "w.safetensors")
        print(sha256_file(out), out.stat().st_size)
