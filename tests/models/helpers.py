"""What the model and converter tests share: inputs, state dicts, Keras files, published files.

DroNet's published ``model_weights.h5`` lives in ``../shared/dronet/`` next to the repository on
a development machine and is absent on a user's clone; set ``TTCZOO_SHARED`` to the folder that
holds ``dronet/`` to point the tests elsewhere. Tests that need it call :func:`require_dronet_h5`,
which skips them with the path it looked at. :func:`write_keras_h5` writes a DroNet state dict
in Keras 2's HDF5 layout, so the Keras code paths are tested without the published file.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

REPO = Path(__file__).resolve().parents[2]
#: The shipped DroNet entry (``zoo/dronet.safetensors``): DroNet's published weights, converted.
SHIPPED_DRONET = REPO / "zoo" / "dronet.safetensors"

# Keras weight names of DroNet's layers, per PyTorch parameter suffix (written out here, not
# taken from ttczoo, so the Keras files below check the package's own mapping).
_KERAS_CONV = {"weight": "kernel", "bias": "bias"}
_KERAS_BN = {
    "weight": "gamma",
    "bias": "beta",
    "running_mean": "moving_mean",
    "running_var": "moving_variance",
}
# Layers a Keras file lists without weights (they are groups with no datasets).
_KERAS_EMPTY_LAYERS = ("input_1", "activation_1", "add_1", "flatten_1", "dropout_1")


def shared_dir() -> Path:
    """The folder of large published files: ``$TTCZOO_SHARED``, else ``../shared``."""
    override = os.environ.get("TTCZOO_SHARED")
    return Path(override) if override else REPO.parent / "shared"


def dronet_h5_path() -> Path:
    """Where DroNet's published ``model_weights.h5`` is looked for (it may be absent)."""
    return shared_dir() / "dronet" / "model_weights.h5"


def require_dronet_h5() -> Path:
    """DroNet's published ``model_weights.h5``; skips the calling test when it is absent."""
    path = dronet_h5_path()
    if not path.is_file():
        pytest.skip(
            f"DroNet's published weights are not at {path} (a development checkout has them in "
            "../shared/dronet/; set TTCZOO_SHARED to the folder holding dronet/)"
        )
    return path


def uint8_clip(*shape: int, seed: int = 0) -> torch.Tensor:
    """Random uint8 pixels of ``shape``, e.g. a clip ``(B, T, 3, H, W)``."""
    generator = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, shape, dtype=torch.uint8, generator=generator)


def on_meta(builder, *args, **kwargs) -> nn.Module:
    """Build a module on the meta device: shapes and counts without allocating any values."""
    with torch.device("meta"):
        return builder(*args, **kwargs)


def num_params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def shapes(state: Mapping[str, torch.Tensor]) -> dict[str, tuple[int, ...]]:
    return {k: tuple(v.shape) for k, v in state.items()}


def random_like(state: Mapping[str, torch.Tensor], seed: int = 0) -> dict[str, torch.Tensor]:
    """Random values of the same shapes (meta tensors are fine); BN variances positive,
    counters zero."""
    generator = torch.Generator().manual_seed(seed)
    out = {}
    for key, value in state.items():
        if key.endswith("num_batches_tracked"):
            out[key] = torch.tensor(0)
        elif key.endswith("running_var"):
            out[key] = torch.rand(value.shape, generator=generator) + 0.5
        else:
            out[key] = 0.1 * torch.randn(value.shape, generator=generator)
    return out


def assert_states_equal(got: Mapping[str, torch.Tensor], expected: Mapping[str, torch.Tensor]):
    """Same keys, and every tensor equal (values, shape and dtype)."""
    assert set(got) == set(expected)
    for key, value in expected.items():
        assert got[key].dtype == value.dtype and torch.equal(got[key], value), key


def random_dronet_state(seed: int = 0) -> dict[str, torch.Tensor]:
    """A ``DroNet(in_channels=1)`` state dict with random values (BN statistics included)."""
    from ttczoo.models.backbones import DroNet

    return random_like(on_meta(DroNet, in_channels=1).state_dict(), seed=seed)


def keras_weights(state: Mapping[str, torch.Tensor]) -> dict[str, dict[str, np.ndarray]]:
    """A DroNet state dict in Keras 2's layout: ``{layer: {weight: array}}``.

    Conv kernels ``(out, in, kh, kw)`` become ``(kh, kw, in, out)``, dense ``(out, in)`` become
    ``(in, out)``; batch-norm weights are renamed; ``num_batches_tracked`` has no Keras twin.
    """
    from ttczoo.models.backbones.resnet8 import KERAS_NAMES

    layers: dict[str, dict[str, np.ndarray]] = {}
    for module, layer in KERAS_NAMES.items():
        prefix = module if module in ("steering", "collision") else f"backbone.{module}"
        names = _KERAS_BN if f"{prefix}.running_mean" in state else _KERAS_CONV
        for suffix, keras_name in names.items():
            value = state[f"{prefix}.{suffix}"].detach().numpy()
            if value.ndim == 4:
                value = value.transpose(2, 3, 1, 0)
            elif value.ndim == 2:
                value = value.T
            layers.setdefault(layer, {})[keras_name] = np.ascontiguousarray(value)
    return layers


def write_keras_h5(
    path: Path,
    layers: Mapping[str, Mapping[str, np.ndarray]],
    *,
    model_save: bool = False,
    dtype: type = np.float32,
) -> Path:
    """Write ``{layer: {weight: array}}`` as a Keras 2 HDF5 weights file.

    ``save_weights`` puts the layers at the top level (as DroNet's ``model_weights.h5``),
    ``model.save`` (``model_save=True``) under ``model_weights``; either way each layer is a group
    holding a group of its own name with the ``<weight>:0`` datasets.
    """
    import h5py

    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        root = f.create_group("model_weights") if model_save else f
        for layer in _KERAS_EMPTY_LAYERS:
            root.create_group(layer)
        for layer, weights in layers.items():
            group = root.create_group(layer).create_group(layer)
            for name, value in weights.items():
                group[f"{name}:0"] = np.asarray(value, dtype=dtype)
    return path


# --- a pickle that runs code (what weights_only and safetensors keep out) --------------------


class RunsCode:
    """Unpickling this creates ``marker``: any code could run there instead."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').close()",))


def malicious_file(
    path: Path, marker: Path, *, checkpoint: bool = False, zipfile: bool = True
) -> Path:
    """A ``torch.save`` file of real tensors that creates ``marker`` when fully unpickled: a
    state dict (``.pt``), or (``checkpoint``) a Lightning checkpoint's layout (``.ckpt``); in
    torch's zip format, or (not ``zipfile``) its legacy one."""
    payload = RunsCode(marker)
    state = {"w": torch.zeros(2)}
    content = (
        {"state_dict": state, "hyper_parameters": {"backbone": "resnet8"}, "loops": payload}
        if checkpoint
        else {**state, "extra": payload}
    )
    torch.save(content, path, _use_new_zipfile_serialization=zipfile)
    return path


def assert_payload_runs(tmp_path: Path, **kwargs) -> None:
    """The file :func:`malicious_file` writes holds a payload that runs code (so a test that
    finds no marker has shown the refusal, not a dud payload), shown without unpickling the file
    unsafely: the payload's own reduction creates the marker, and torch's safe loader stops at
    that very call inside the file."""
    marker = tmp_path / "live.marker"
    call, args = RunsCode(marker).__reduce__()
    call(*args)
    assert marker.exists()
    marker.unlink()
    path = malicious_file(tmp_path / "live.pt", marker, **kwargs)
    with pytest.raises(pickle.UnpicklingError, match=r"GLOBAL (builtins\.)?exec "):
        torch.load(path, map_location="cpu", weights_only=True)
    assert not marker.exists()
    path.unlink()


def full_disk(tensors, filename, metadata=None) -> None:
    """``safetensors.torch.save_file`` on a full disk: a few bytes written, then ENOSPC."""
    import errno

    Path(filename).write_bytes(b"the first bytes of the weights")
    raise OSError(errno.ENOSPC, "No space left on device")
