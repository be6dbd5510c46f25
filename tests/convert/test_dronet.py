"""DroNet Keras HDF5 -> PyTorch, checked against an independent NumPy run of the Keras graph.

The reference walks ``model_struct.json`` (inbound_nodes) and evaluates each Keras layer in
float64 NumPy with weights read straight from the HDF5 file, never through the converter.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from tests.models.helpers import (
    SHIPPED_DRONET,
    assert_states_equal,
    dronet_h5_path,
    keras_weights,
    random_dronet_state,
    require_dronet_h5,
    write_keras_h5,
)
from ttczoo.convert.dronet import DRONET_NUM_VALUES, dronet_from_h5, load_dronet_h5
from ttczoo.models.backbones import DroNet


@pytest.fixture(scope="module")
def published_h5() -> Path:
    """DroNet's ``model_weights.h5``; the tests that take it skip where it is absent."""
    return require_dronet_h5()


@pytest.fixture(scope="module")
def model_struct(published_h5: Path) -> Path:
    path = published_h5.with_name("model_struct.json")
    if not path.is_file():
        pytest.skip(f"DroNet's model_struct.json is not next to {published_h5}")
    return path


@pytest.fixture(scope="module")
def random_state() -> dict[str, torch.Tensor]:
    return random_dronet_state(seed=5)


@pytest.fixture
def keras_file(random_state, tmp_path: Path) -> Path:
    """Random DroNet weights in Keras 2's HDF5 layout (as the published file's)."""
    return write_keras_h5(tmp_path / "weights.h5", keras_weights(random_state))


# --- independent reference: the Keras graph in NumPy ------------------------------------------


def _same_pad(size: int, k: int, s: int) -> tuple[int, int]:
    out = -(-size // s)
    total = max((out - 1) * s + k - size, 0)
    return total // 2, total - total // 2  # TF puts the odd pixel after


def np_conv2d(x, kernel, bias, strides, padding):
    """Keras Conv2D, channels_last: x (N,H,W,C), kernel (kh,kw,C,O)."""
    kh, kw = kernel.shape[:2]
    if padding == "same":
        top, bottom = _same_pad(x.shape[1], kh, strides[0])
        left, right = _same_pad(x.shape[2], kw, strides[1])
        x = np.pad(x, ((0, 0), (top, bottom), (left, right), (0, 0)))
    win = np.lib.stride_tricks.sliding_window_view(x, (kh, kw), axis=(1, 2))
    win = win[:, :: strides[0], :: strides[1]]  # (N, H', W', C, kh, kw)
    return np.einsum("nhwcij,ijco->nhwo", win, kernel, optimize=True) + bias


def np_maxpool(x, pool, strides):
    """Keras MaxPooling2D, padding 'valid'."""
    win = np.lib.stride_tricks.sliding_window_view(x, tuple(pool), axis=(1, 2))
    return win[:, :: strides[0], :: strides[1]].max(axis=(-2, -1))


ACTIVATIONS = {
    "linear": lambda x: x,
    "relu": lambda x: np.maximum(x, 0),
    "sigmoid": lambda x: 1 / (1 + np.exp(-x)),
}


def keras_reference(images: np.ndarray, h5: Path, struct: Path) -> dict[str, np.ndarray]:
    """Every layer's output for gray images (N, 200, 200, 1) in [0, 1], keyed by layer name."""
    model = json.loads(struct.read_text())["config"]
    with h5py.File(h5, "r") as f:
        root = f["model_weights"] if "model_weights" in f else f
        weights = {}
        for name in root:
            if isinstance(root[name].get(name), h5py.Group):
                group = root[name][name]
                weights[name] = {
                    k.split(":")[0]: np.asarray(v[()], np.float64) for k, v in group.items()
                }
    out: dict[str, np.ndarray] = {}
    for layer in model["layers"]:
        cls, name, cfg = layer["class_name"], layer["name"], layer["config"]
        nodes = layer["inbound_nodes"][0] if layer["inbound_nodes"] else []
        inputs = [out[node[0]] for node in nodes]
        w = weights.get(name, {})
        if cls == "InputLayer":
            y = images.astype(np.float64)
        elif cls == "Conv2D":
            assert cfg["data_format"] == "channels_last"
            assert tuple(cfg.get("dilation_rate", (1, 1))) == (1, 1)
            y = np_conv2d(inputs[0], w["kernel"], w["bias"], cfg["strides"], cfg["padding"])
            y = ACTIVATIONS[cfg["activation"]](y)
        elif cls == "MaxPooling2D":
            assert cfg["padding"] == "valid"
            y = np_maxpool(inputs[0], cfg["pool_size"], cfg["strides"])
        elif cls == "BatchNormalization":
            assert cfg["axis"] in (-1, 3)
            std = np.sqrt(w["moving_variance"] + cfg["epsilon"])
            y = w["gamma"] * (inputs[0] - w["moving_mean"]) / std + w["beta"]
        elif cls == "Activation":
            y = ACTIVATIONS[cfg["activation"]](inputs[0])
        elif cls == "Add":
            y = sum(inputs)
        elif cls == "Flatten":
            y = inputs[0].reshape(len(inputs[0]), -1)  # row-major NHWC: H, W, C order
        elif cls == "Dropout":
            y = inputs[0]  # inference
        elif cls == "Dense":
            y = ACTIVATIONS[cfg["activation"]](inputs[0] @ w["kernel"] + w["bias"])
        else:
            raise ValueError(f"the NumPy reference has no Keras layer {cls}")
        out[name] = y
    out["outputs"] = [out[o[0]] for o in model["output_layers"]]
    return out


# --- inputs -----------------------------------------------------------------------------------


def natural_frames(num: int = 3, size: int = 200, seed: int = 0) -> tuple[np.ndarray, str]:
    """Gray frames (N, size, size) in [0, 1] and their source: the project's synthetic hallway
    when ``ttczoo.world.synthetic`` is there, else scenes of gradients, shapes, edges, blur,
    noise."""
    try:
        from ttczoo.world.synthetic import SyntheticWorld

        world = SyntheticWorld(num_recordings=1, duration_s=1, image_size=size, stereo=False)
        rendered = list(world.render(world.simulate(0)))
        picks = np.linspace(0, len(rendered) - 1, num).round().astype(int)
        rgb = np.stack([rendered[i] for i in picks]).astype(np.float64) / 255.0
        gray = rgb @ np.array([0.299, 0.587, 0.114])
        assert gray.shape == (num, size, size) and gray.std() > 0.02
        return gray, "SyntheticWorld"
    except (ImportError, AttributeError, TypeError, ValueError, AssertionError):
        pass  # no world in this checkout, or its API moved: use our own scenes
    import cv2

    rng = np.random.default_rng(seed)
    frames = []
    yy, xx = np.mgrid[0:size, 0:size] / size
    for _ in range(num):
        a, b, c = rng.uniform(-0.4, 0.4, 3)
        img = 0.5 + a * (xx - 0.5) + b * (yy - 0.5) + c * np.abs(xx - 0.5)  # hallway-ish shading
        for _ in range(rng.integers(4, 9)):
            value = float(rng.uniform(0, 1))
            p = rng.integers(0, size, 4)
            if rng.random() < 0.5:
                cv2.rectangle(img, (int(p[0]), int(p[1])), (int(p[2]), int(p[3])), value, -1)
            else:
                cv2.circle(img, (int(p[0]), int(p[1])), int(p[2] // 4 + 3), value, -1)
        cv2.line(img, (0, size // 2), (size, int(rng.integers(0, size))), 0.1, 2)
        img = cv2.GaussianBlur(img, (5, 5), 1.2) + rng.normal(0, 0.03, img.shape)
        frames.append(np.clip(img, 0, 1))
    return np.stack(frames), "drawn scenes"


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    images, source = natural_frames()
    print(f"DroNet test frames: {source}")
    return images


@pytest.fixture(scope="module")
def reference(frames, published_h5, model_struct) -> dict[str, np.ndarray]:
    return keras_reference(frames[..., None], published_h5, model_struct)


# --- the published file ----------------------------------------------------------------------


def test_published_file_is_looked_for_where_ttczoo_shared_says(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("TTCZOO_SHARED", str(tmp_path))
    assert dronet_h5_path() == tmp_path / "dronet" / "model_weights.h5"
    with pytest.raises(pytest.skip.Exception, match=f"not at {tmp_path}.*TTCZOO_SHARED"):
        require_dronet_h5()


def test_dronet_matches_keras_graph(published_h5, frames, reference) -> None:
    model = dronet_from_h5(published_h5)
    assert not model.training
    captured = {}
    model.collision.register_forward_hook(lambda m, i, o: captured.update(logit=o))
    with torch.no_grad():
        x = torch.from_numpy(frames[:, None].astype(np.float32))
        steering, collision = model(x)
        maps = model.backbone.forward_frames(x)
    ref_steering, ref_collision = reference["outputs"]
    diffs = {
        "steering": np.abs(steering.numpy() - ref_steering).max(),
        "collision": np.abs(collision.numpy() - ref_collision).max(),
        "collision_logit": np.abs(captured["logit"].numpy() - reference["dense_2"]).max(),
        "features": np.abs(
            maps.permute(0, 2, 3, 1).numpy() - np.maximum(reference["add_3"], 0)
        ).max(),
    }
    print("max abs diff vs Keras graph:", {k: f"{v:.2e}" for k, v in diffs.items()})
    assert steering.shape == collision.shape == (len(frames), 1)
    for name, diff in diffs.items():
        assert diff < 1e-4, (name, diff)
    # The frames differ, and so do the predictions: the check is not on a constant.
    assert np.ptp(ref_steering) > 1e-3 and np.ptp(reference["dense_2"]) > 1e-3


def test_published_state_dict_is_complete_and_counted(published_h5) -> None:
    state = load_dronet_h5(published_h5)
    target = DroNet(in_channels=1).state_dict()
    assert set(state) == set(target)
    assert all(state[k].shape == target[k].shape and state[k].is_contiguous() for k in state)
    values = sum(v.numel() for k, v in state.items() if not k.endswith("num_batches_tracked"))
    assert values == DRONET_NUM_VALUES == 321_634
    with h5py.File(published_h5, "r") as f:
        root = f["model_weights"] if "model_weights" in f else f
        kernel = np.asarray(root["conv2d_1/conv2d_1/kernel:0"][()])
    np.testing.assert_array_equal(state["backbone.conv1.weight"][3, 0].numpy(), kernel[:, :, 0, 3])


def test_shipped_zoo_entry_is_the_conversion_of_the_published_file(published_h5) -> None:
    from safetensors.torch import load_file

    assert_states_equal(load_file(SHIPPED_DRONET), load_dronet_h5(published_h5))


# --- Keras files written here ----------------------------------------------------------------


def test_shipped_zoo_entry_is_a_complete_dronet() -> None:
    from safetensors.torch import load_file

    state = load_file(SHIPPED_DRONET)
    model = DroNet()
    model.load_state_dict(state)  # strict
    values = sum(v.numel() for k, v in state.items() if not k.endswith("num_batches_tracked"))
    assert values == DRONET_NUM_VALUES


@pytest.mark.parametrize("model_save", [False, True], ids=["save_weights", "model.save"])
def test_load_dronet_h5_inverts_the_keras_layout(random_state, tmp_path, model_save) -> None:
    """``save_weights`` files (layers at the top level) and ``model.save`` files both load."""
    path = write_keras_h5(tmp_path / "w.h5", keras_weights(random_state), model_save=model_save)
    state = load_dronet_h5(path)
    assert_states_equal(state, random_state)
    assert all(v.is_contiguous() for v in state.values())
    model = dronet_from_h5(path)
    assert not model.training
    assert_states_equal(model.state_dict(), random_state)


def _root(f: h5py.File):
    return f["model_weights"] if "model_weights" in f else f


def test_missing_layer_is_named(keras_file) -> None:
    with h5py.File(keras_file, "a") as f:
        del _root(f)["conv2d_5"]
    with pytest.raises(
        KeyError, match=r"no weights for Keras layer 'conv2d_5' \(PyTorch 'backbone.block2.conv1'\)"
    ):
        load_dronet_h5(keras_file)


def test_shape_mismatch_names_layer_and_shapes(keras_file) -> None:
    with h5py.File(keras_file, "a") as f:
        group = _root(f)["conv2d_2"]["conv2d_2"]
        del group["kernel:0"]
        group["kernel:0"] = np.zeros((3, 3, 32, 33), np.float32)
    with pytest.raises(ValueError, match=r"conv2d_2.*\(3, 3, 32, 32\).*\(3, 3, 32, 33\)"):
        load_dronet_h5(keras_file)


def test_unknown_weights_and_value_count_are_checked(keras_file, tmp_path) -> None:
    other = tmp_path / "other.h5"
    shutil.copy(keras_file, other)
    with h5py.File(keras_file, "a") as f:
        _root(f)["flatten_1"]["extra:0"] = np.zeros(3, np.float32)
    with pytest.raises(
        ValueError, match=r"Keras layers with weights that DroNet lacks: \['flatten_1'\]"
    ):
        load_dronet_h5(keras_file)
    with h5py.File(other, "a") as f:
        _root(f)["conv2d_1"]["conv2d_1"]["extra:0"] = np.zeros(3, np.float32)
    with pytest.raises(
        ValueError, match="expected 321,634 values in DroNet's weights, found 321,637"
    ):
        load_dronet_h5(other)


def test_a_missing_file_is_named(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="DroNet weights not found: .*absent.h5"):
        load_dronet_h5(tmp_path / "absent.h5")
