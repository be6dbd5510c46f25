"""DroNet's ResNet-8 and the whole DroNet: TF padding, sizes, Keras layout, weights files.

Keras files are written here from random DroNet weights
(:func:`tests.models.helpers.write_keras_h5`); the published ``model_weights.h5`` is needed only
to check the layer names against it, and the shipped ``zoo:dronet`` (its conversion) stands in
for real weights elsewhere.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from tests.models.helpers import (
    SHIPPED_DRONET,
    assert_states_equal,
    keras_weights,
    random_dronet_state,
    require_dronet_h5,
    write_keras_h5,
)
from ttczoo.models import Backbone, load_weights
from ttczoo.models.backbones import DroNet, ResNet8
from ttczoo.models.backbones.resnet8 import (
    KERAS_NAMES,
    Conv2dSame,
    dronet_state_from_keras,
    tf_same_padding,
)
from ttczoo.models.parts import BACKBONES
from ttczoo.models.weights import read_weights

LUMA = torch.tensor([0.299, 0.587, 0.114])


@pytest.fixture(scope="module")
def dronet_state() -> dict[str, torch.Tensor]:
    """Random DroNet weights (BN statistics included), as a converted file would hold them."""
    return random_dronet_state(seed=3)


def keras_state(state) -> dict[str, torch.Tensor]:
    """DroNet weights as ``read_weights`` reads a Keras file: ``{"layer/weight": tensor}``."""
    return {
        f"{layer}/{name}": torch.from_numpy(value)
        for layer, weights in keras_weights(state).items()
        for name, value in weights.items()
    }


def backbone_part(state) -> dict[str, torch.Tensor]:
    return {k.removeprefix("backbone."): v for k, v in state.items() if k.startswith("backbone.")}


# --- TensorFlow "same" padding ---------------------------------------------------------------


def test_tf_same_padding_by_hand() -> None:
    # 5x5/2 on 200: out 100, total pad (100-1)*2+5-200 = 3 -> 1 top/left, 2 bottom/right.
    assert tf_same_padding(200, 5, 2) == (1, 2)
    assert tf_same_padding(49, 3, 2) == (1, 1)  # (25-1)*2+3-49 = 2
    assert tf_same_padding(49, 1, 2) == (0, 0)  # 1x1 shortcut never pads
    assert tf_same_padding(25, 3, 1) == (1, 1)
    assert tf_same_padding(8, 3, 2) == (0, 1)  # even input: the extra pixel goes after


def test_conv2d_same_pads_bottom_right() -> None:
    torch.manual_seed(0)
    conv = Conv2dSame(1, 2, 5, stride=2)
    x = torch.randn(1, 1, 40, 40)
    out = conv(x)
    assert out.shape == (1, 2, 20, 20)
    expected = F.conv2d(F.pad(x, (1, 2, 1, 2)), conv.weight, conv.bias, stride=2)
    torch.testing.assert_close(out, expected)


# --- ResNet-8 --------------------------------------------------------------------------------


def test_resnet8_sizes_at_200() -> None:
    net = ResNet8().eval()
    x = torch.zeros(1, 1, 200, 200)
    with torch.no_grad():
        stem = net.conv1(x)
        pooled = net.pool(stem)
        maps = net.forward_frames(x)
    assert stem.shape[-2:] == (100, 100) and pooled.shape[-2:] == (49, 49)
    assert maps.shape == (1, 128, 7, 7)
    assert net.feature_shape(6) == (6, 7, 7)
    assert net.block1.bn1.eps == 1e-3 and net.block1.bn1.momentum == 0.01
    assert (maps >= 0).all()  # DroNet's ReLU is applied to the returned maps
    assert net.input_spec.channels == 1 and net.input_spec.mean == (0.0,)
    assert net.input_spec.std == (1.0,)  # DroNet reads pixels in [0, 1]


@pytest.mark.parametrize("size", [5, 6, 31, 64, 199])
def test_resnet8_feature_shape_formula(size: int) -> None:
    with torch.device("meta"):
        net = ResNet8(image_size=size)
    assert net.feature_shape(2) == Backbone.feature_shape(net, 2)


def test_resnet8_smallest_image_runs_and_a_smaller_one_is_refused() -> None:
    net = BACKBONES.build("resnet8", image_size=5)
    assert net.feature_shape(1) == (1, 1, 1)
    assert net.forward_frames(torch.zeros(2, 1, 5, 5)).shape == (2, net.out_channels, 1, 1)
    with pytest.raises(ValueError, match="image_size must be >= 5"):
        BACKBONES.build("resnet8", image_size=4)
    with pytest.raises(ValueError, match=r"in_channels must be 1 \(gray\) or 3 \(RGB\), got 2"):
        BACKBONES.build("resnet8", in_channels=2)
    assert BACKBONES.accepted_kwargs("resnet8") == ["in_channels", "image_size", "pretrained"]


# --- DroNet ----------------------------------------------------------------------------------


def test_dronet_parameter_count() -> None:
    net = DroNet(in_channels=1)
    trainable = sum(p.numel() for p in net.parameters())
    bn_stats = sum(v.numel() for k, v in net.state_dict().items() if ".running_" in k)
    # Keras counts BN moving mean/variance as (non-trainable) parameters: 321,634 in the file.
    assert trainable + bn_stats == 321_634
    assert trainable == 320_930
    assert net.steering.in_features == 6272


def test_dronet_flattens_in_hwc_order() -> None:
    net = DroNet().eval()
    x = torch.rand(2, 1, 200, 200)
    c, i, j = 5, 2, 3
    with torch.no_grad():
        net.collision.weight.zero_()
        net.collision.bias.zero_()
        net.collision.weight[0, (i * 7 + j) * 128 + c] = 1.0  # Keras' H, W, C index
        steering, collision = net(x)
        maps = net.backbone.forward_frames(x)
    assert steering.shape == collision.shape == (2, 1)
    torch.testing.assert_close(collision[:, 0], torch.sigmoid(maps[:, c, i, j]))


def test_keras_names_match_published_weight_shapes() -> None:
    path = require_dronet_h5()
    keras = read_weights(path)
    net = DroNet()
    modules = dict(net.named_modules())
    for torch_name, keras_name in KERAS_NAMES.items():
        module = modules[torch_name if torch_name in modules else f"backbone.{torch_name}"]
        expected = tuple(module.weight.shape)
        if f"{keras_name}/kernel" in keras:
            kernel = tuple(keras[f"{keras_name}/kernel"].shape)
            if module.weight.ndim == 4:  # Keras (kh, kw, in, out) vs PyTorch (out, in, kh, kw)
                expected = (expected[2], expected[3], expected[1], expected[0])
            else:
                expected = expected[::-1]
            assert kernel == expected, torch_name
        else:
            assert tuple(keras[f"{keras_name}/gamma"].shape) == expected, torch_name
    assert sum(v.numel() for v in keras.values()) == 321_634


# --- the Keras layout ------------------------------------------------------------------------


def test_dronet_state_from_keras_inverts_the_keras_layout(dronet_state) -> None:
    state = dronet_state_from_keras(keras_state(dronet_state))
    assert set(state) == set(dronet_state)
    for key, value in dronet_state.items():
        assert torch.equal(state[key], value.float() if value.is_floating_point() else value), key
        assert state[key].is_contiguous()


def test_dronet_state_from_keras_errors(dronet_state) -> None:
    keras = keras_state(dronet_state)
    missing_layer = {k: v for k, v in keras.items() if not k.startswith("conv2d_5/")}
    with pytest.raises(
        KeyError, match=r"no weights for Keras layer 'conv2d_5' \(PyTorch 'backbone.block2.conv1'\)"
    ):
        dronet_state_from_keras(missing_layer)
    # Through the loader the file is named first (the layout's convert does not know it).
    with pytest.raises(KeyError, match=r"^.?f.h5: no weights for Keras layer 'conv2d_5'"):
        load_weights(DroNet(), missing_layer, DroNet().weight_layout(), source="f.h5")
    missing_weight = {
        k: v for k, v in keras.items() if k != "batch_normalization_2/moving_variance"
    }
    message = (
        r"Keras layer 'batch_normalization_2' has no 'moving_variance' "
        r"\(needed for 'backbone.block1.bn2.running_var'\); it holds beta, gamma, moving_mean"
    )
    with pytest.raises(KeyError, match=message):
        dronet_state_from_keras(missing_weight)
    wrong = {**keras, "conv2d_2/kernel": torch.zeros(3, 3, 32, 33)}
    message = (
        r"Keras layer 'conv2d_2' weight 'kernel': "
        r"expected shape \(3, 3, 32, 32\), found \(3, 3, 32, 33\)"
    )
    with pytest.raises(ValueError, match=message):
        dronet_state_from_keras(wrong)
    with pytest.raises(
        ValueError, match=r"Keras layers with weights that DroNet lacks: \['dense_9'\]"
    ):
        dronet_state_from_keras({**keras, "dense_9/kernel": torch.zeros(1)})


def test_dronet_loads_keras_weights_and_its_own(dronet_state) -> None:
    net = DroNet()
    load_weights(net, keras_state(dronet_state), net.weight_layout())
    assert_states_equal(net.state_dict(), dronet_state)
    other = DroNet()
    load_weights(other, dronet_state, other.weight_layout())
    assert_states_equal(other.state_dict(), dronet_state)


# --- ResNet8(pretrained=...) -----------------------------------------------------------------


@pytest.mark.parametrize(
    "name", ["model_weights.h5", "model.save.hdf5", "dronet.pt", "resnet8.safetensors"]
)
def test_resnet8_pretrained_from_keras_files_and_state_dicts(
    dronet_state, tmp_path: Path, name: str
) -> None:
    expected = backbone_part(dronet_state)
    path = tmp_path / name
    if name.endswith((".h5", ".hdf5")):  # DroNet's published format, either Keras layout
        write_keras_h5(path, keras_weights(dronet_state), model_save=name.startswith("model."))
    elif name == "dronet.pt":  # a DroNet state dict, as `convert dronet` writes it
        torch.save(dronet_state, path)
    else:
        from safetensors.torch import save_file

        save_file(expected, str(path))
    net = ResNet8(pretrained=path)
    assert net.pretrained == str(path)
    assert_states_equal(net.state_dict(), expected)


def test_resnet8_pretrained_from_the_zoo() -> None:
    from safetensors.torch import load_file

    net = BACKBONES.build("resnet8", image_size=32, pretrained="zoo:dronet")
    assert_states_equal(net.state_dict(), backbone_part(load_file(SHIPPED_DRONET)))


def test_resnet8_rgb_from_gray_weights() -> None:
    """The stem is spread over RGB with luma weights: an RGB frame == its gray version."""
    rgb_net = ResNet8(in_channels=3, image_size=48, pretrained="zoo:dronet").eval()
    gray_net = ResNet8(in_channels=1, image_size=48, pretrained="zoo:dronet").eval()
    torch.testing.assert_close(rgb_net.conv1.weight, gray_net.conv1.weight * LUMA.view(1, 3, 1, 1))
    torch.manual_seed(0)
    rgb = torch.rand(2, 1, 3, 48, 48)
    gray = (rgb * LUMA.view(1, 1, 3, 1, 1)).sum(2, keepdim=True)
    with torch.no_grad():
        out_rgb, out_gray = rgb_net(rgb), gray_net(gray)
    assert out_gray.abs().mean() > 1e-3  # not a comparison of zeros
    torch.testing.assert_close(out_rgb, out_gray, atol=1e-5, rtol=1e-5)


def test_resnet8_pretrained_errors(dronet_state, tmp_path: Path) -> None:
    torch.save({"conv1.weight": torch.zeros(32, 3, 5, 5)}, tmp_path / "rgb.pt")
    message = (
        r"conv1.weight has 3 input channel\(s\); this ResNet8 takes 1 "
        r"\(only gray -> RGB is converted\)"
    )
    with pytest.raises(ValueError, match=message):
        ResNet8(in_channels=1, pretrained=tmp_path / "rgb.pt")
    torch.save({"features.0.weight": torch.zeros(1)}, tmp_path / "vgg.pt")
    message = (
        r"vgg.pt: no key such as 'conv1.weight', so these are not ResNet-8 weights "
        r"\(first keys: features.0.weight\)"
    )
    with pytest.raises(ValueError, match=message):
        ResNet8(pretrained=tmp_path / "vgg.pt")
    partial = {k: v for k, v in backbone_part(dronet_state).items() if not k.startswith("block3.")}
    torch.save(partial, tmp_path / "partial.pt")
    with pytest.raises(
        ValueError,
        match=r"partial.pt does not fit ResNet-8: missing in the file: block3.bn1.weight",
    ):
        ResNet8(pretrained=tmp_path / "partial.pt")
    with pytest.raises(FileNotFoundError, match="absent.h5"):
        ResNet8(pretrained=tmp_path / "absent.h5")
