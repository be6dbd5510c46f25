"""What the zoo tests share: tiny entries (a resnet8 TTCNet at 32 px, its weights and manifest),
a valid manifest to damage, the paper's weight layouts at full size, and one tiny trained run."""

from __future__ import annotations

import copy
import functools
import json
import math
import os
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from tests.conftest import QUIET_TRAINER_ARGS
from ttczoo.models import create_model
from ttczoo.publish import save_safetensors, ttcnet_manifest
from ttczoo.zoo.manifest import FORMAT_VERSION, write_manifest

REPO_ZOO = Path(__file__).resolve().parents[2] / "zoo"
FORMAT1_DIR = Path(__file__).resolve().parent / "fixtures" / "format1"
FORMAT1_NAME = "resnet8_concat2.format1"

FORMAT2_DIR = Path(__file__).resolve().parent / "fixtures" / "format2"

TINY_FRAMES, TINY_SIZE, TINY_MEAN = 2, 32, 2.5
# The architecture of the format-1 fixture and of the tiny entries the tests write: a TTCModule
# config (``ttczoo.zoo.core.ARCHITECTURE_KEYS``), the image size a backbone argument.
TINY_ARCH: dict[str, Any] = {
    "backbone": "resnet8",
    "backbone_args": {"in_channels": 3, "image_size": TINY_SIZE},
    "fuser": "concat",
    "fuser_args": {"reduced_channels": 4},
    "head": "regression",
    "head_args": {"hidden_features": 8},
    "num_frames": TINY_FRAMES,
    "horizon_s": 6.0,
}
TINY_PARAMETERS = 314_677


def _build_tiny_net(target_mean: float = TINY_MEAN):
    a = TINY_ARCH
    return create_model(
        a["backbone"],
        a["fuser"],
        a["head"],
        num_frames=a["num_frames"],
        backbone_args=a["backbone_args"],
        fuser_args=a["fuser_args"],
        head_args=a["head_args"],
        horizon_s=a["horizon_s"],
        target_mean=target_mean,
    )


@functools.cache
def _tiny_state(seed: int, target_mean: float) -> dict[str, torch.Tensor]:
    torch.manual_seed(seed)
    return _build_tiny_net(target_mean).state_dict()


def tiny_net(seed: int = 0, target_mean: float = TINY_MEAN):
    """The tiny TTCNet, randomly initialised from ``seed``, in eval mode.

    The initialisation (seconds, for resnet8's truncated normals) runs once per seed; later
    calls build the net on the meta device and fill it with a copy of those tensors.
    """
    state = _tiny_state(seed, target_mean)
    with torch.device("meta"):
        net = _build_tiny_net(target_mean)
    net = net.to_empty(device="cpu")
    net.load_state_dict(state)  # strict: every parameter and buffer is filled
    return net.eval()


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


def flip_byte(path: Path, offset: int = -100) -> None:
    """Damage a file in place (one byte inverted), keeping its size."""
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


def current_manifest() -> dict[str, Any]:
    """A valid current-format ttcnet manifest (values need not match any file here)."""
    return {
        "format_version": FORMAT_VERSION,
        "name": "x.tiny",
        "description": "a tiny entry",
        "kind": "ttcnet",
        "model": {**copy.deepcopy(TINY_ARCH), "target_mean": 2.5, "parameters": TINY_PARAMETERS},
        "input": {
            "image_size": [TINY_SIZE, TINY_SIZE],
            "fps": 10.0,
            "frame_stride": 1,
            "channels": 3,
            "channel_order": "rgb",
            "mean": [0.0, 0.0, 0.0],
            "std": [1.0, 1.0, 1.0],
        },
        "file": {
            "path": "x.tiny.safetensors",
            "sha256": "ab" * 32,
            "size": 10,
            "format": "safetensors",
        },
        "trained_on": {"data": "nothing"},
        "metrics": {"benchmark": "b", "split": "test", "samples": 3, "mae_s": 1.0},
        "licence": "MIT",
        "citation": "the tests",
    }


def dronet_h5() -> Path:
    """DroNet's published Keras weights: ``../shared/dronet/model_weights.h5`` from the repository
    root, or under ``$TTCZOO_SHARED`` (absent on most clones)."""
    shared = os.environ.get("TTCZOO_SHARED")
    root = Path(shared) if shared else REPO_ZOO.parents[1] / "shared"
    return root / "dronet" / "model_weights.h5"


needs_dronet_h5 = pytest.mark.skipif(
    not dronet_h5().is_file(), reason=f"DroNet's Keras weights are not at {dronet_h5()}"
)


# --- the paper's two published layouts (ttczoo/convert/nearcollision.py), at full size -------

VGG_CFG = (64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M")


def vgg_features(gen: torch.Generator, prefix: str) -> dict[str, torch.Tensor]:
    """torchvision ``vgg16().features`` keys under ``prefix``, He-scaled random weights."""
    state, index, in_ch = {}, 0, 3
    for item in VGG_CFG:
        if item == "M":
            index += 1
            continue
        std = math.sqrt(2.0 / (in_ch * 9))
        state[f"{prefix}{index}.weight"] = torch.randn(item, in_ch, 3, 3, generator=gen) * std
        state[f"{prefix}{index}.bias"] = torch.randn(item, generator=gen) * 0.01
        in_ch, index = item, index + 2
    return state


def multistream_state(seed: int = 0) -> dict[str, torch.Tensor]:
    """The paper's multi-stream VGG-16 over 6 frames (the dense layer fixes 224 px inputs)."""
    gen = torch.Generator().manual_seed(seed)
    state = vgg_features(gen, "rgb_net.0.")
    width = 16 * 7 * 7 * 6
    state["conv_layer.weight"] = torch.randn(16, 512, 3, 3, generator=gen) * math.sqrt(2 / 4608)
    state["conv_layer.bias"] = torch.randn(16, generator=gen) * 0.01
    state["final_layer.1.weight"] = torch.randn(2048, width, generator=gen) / math.sqrt(width)
    state["final_layer.1.bias"] = torch.randn(2048, generator=gen) * 0.01
    state["final_layer.4.weight"] = torch.randn(1, 2048, generator=gen) / math.sqrt(2048)
    state["final_layer.4.bias"] = torch.randn(1, generator=gen) * 0.01
    return state


def torchvision_vgg16_state(classes: int, seed: int = 1) -> dict[str, torch.Tensor]:
    """A torchvision ``vgg16`` state dict with a ``classes``-way classifier.

    The importer keeps only ``features.*``; the two big dense layers (120M values) are one
    stored value broadcast to their shape, so the file stays as small as the features.
    """
    gen = torch.Generator().manual_seed(seed)
    state = vgg_features(gen, "features.")
    state["classifier.0.weight"] = torch.zeros(1).expand(4096, 512 * 7 * 7)
    state["classifier.0.bias"] = torch.zeros(4096)
    state["classifier.3.weight"] = torch.zeros(1).expand(4096, 4096)
    state["classifier.3.bias"] = torch.zeros(4096)
    state["classifier.6.weight"] = torch.randn(classes, 4096, generator=gen) * 0.01
    state["classifier.6.bias"] = torch.zeros(classes)
    return state


# --- one tiny trained run, shared by the publishing tests ----------------------------------

#: Quiet CPU training: no progress bar, summary or logger.
QUIET = [*QUIET_TRAINER_ARGS, "--trainer.logger", "false"]
#: The tiny world a run can train on: six 4 s recordings of 16 px, generated in a few seconds,
#: with a busy, careless crowd so that every few seconds hold near collisions.
TINY_WORLD = {
    "seed": 7,
    "num_recordings": 6,
    "duration_s": 4.0,
    "image_size": 16,
    "encounter_rate_hz": 2.0,
    "lateral_offset_m": [0.0, 1.0],
    "react_p": 0.2,
}


def fit_args(data: list[str], workdir: Path, head: str = "regression") -> list[str]:
    """``fit``: a resnet8 over 3 frames of 16 px, a tiny head, four steps, into ``workdir``."""
    return [
        "fit",
        *data,
        "--data.batch_size",
        "8",
        "--model.num_frames",
        "3",
        "--model.backbone",
        "resnet8",
        "--model.backbone_args",
        "{in_channels: 3, image_size: 16}",
        "--model.head",
        head,
        "--model.head_args",
        "{hidden_features: 8}",
        "--trainer.max_epochs",
        "1",
        "--trainer.limit_train_batches",
        "4",
        "--trainer.limit_val_batches",
        "2",
        "--trainer.default_root_dir",
        str(workdir),
        "--checkpoint.dirpath",
        str(workdir / "ckpt"),
        *QUIET,
    ]


@dataclass(frozen=True)
class TinyRun:
    """A finished run: its last checkpoint, the data it trained on, and its ``TTCZOO_HOME``."""

    ckpt: Path
    data: list[str]
    home: Path
    recordings: Path | None = None


_RUNS: dict[tuple[str, str], TinyRun] = {}


def tiny_run(tmp_path_factory, source: str = "recordings") -> TinyRun:
    """One tiny run per test session and ``source`` (``recordings`` or ``world``), trained on
    first use through ``python -m ttczoo fit``; module fixtures of several files share it.

    The run has its own ``TTCZOO_HOME`` (a world is generated there) and working directory.
    """
    from ttczoo.cli import main

    key = (str(tmp_path_factory.getbasetemp()), source)
    if key in _RUNS:
        return _RUNS[key]
    workdir = tmp_path_factory.mktemp(f"run_{source}")
    home = workdir / "home"
    recordings = None
    if source == "recordings":
        from tests.conftest import periodic_labels, write_tiny_recording

        recordings = workdir / "recordings"
        for r in range(6):
            write_tiny_recording(recordings / f"rec_{r:02d}", periodic_labels(80, offset=r), seed=r)
        data = ["--data.source", "Recordings", "--data.source.path", str(recordings)]
    elif source == "world":
        from ttczoo.world import SyntheticWorld

        with pytest.MonkeyPatch.context() as mp:  # in-process: no pool of spawned renderers
            mp.setenv("TTCZOO_HOME", str(home))
            SyntheticWorld(**TINY_WORLD).generate(workers=1, progress=False)
        world = ", ".join(f"{k}: {v}" for k, v in TINY_WORLD.items())
        data = ["--data.source", f"{{class_path: SyntheticWorld, init_args: {{{world}}}}}"]
    else:
        raise ValueError(source)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("TTCZOO_HOME", str(home))
        mp.chdir(workdir)
        main(fit_args(data, workdir))
    run = TinyRun(workdir / "ckpt" / "last.ckpt", data, home, recordings)
    assert run.ckpt.is_file(), f"the tiny {source} run wrote no last.ckpt"
    _RUNS[key] = run
    return run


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


def cli_error(capsys, argv: list[str], *, code: int = 1, says: str | None = None) -> str:
    """Run ``python -m ttczoo ARGV`` in-process; it must fail with exit status ``code`` and one
    ``error:`` message (matching the regular expression ``says``, at a line start), no
    traceback. Returns what it wrote to stderr."""
    from ttczoo.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    err, status = capsys.readouterr().err, exit_info.value.code
    if isinstance(status, str):  # SystemExit("message"): Python prints it and exits with 1
        err, status = err + status + "\n", 1
    assert status == code, err
    assert err.count("error:") == 1 and "Traceback" not in err, err
    assert says is None or re.search(says, err, re.MULTILINE), err
    return err
