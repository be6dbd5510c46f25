"""The paper's multi-stream VGG-16 checkpoint -> TTCNet, checked against a functional reference.

The original layout's state dict and the reference forward pass are in
:mod:`tests.convert.helpers`. The net's input is fixed at 224 px (its dense layer reads 7 x 7
maps), so the default run converts a 2-frame checkpoint and runs one clip; the paper's 6 frames
on a batch of two run with ``-m slow``.
"""

from __future__ import annotations

import warnings

import pytest
import torch

from tests.convert.helpers import MEAN, original_state_dict, reference_seconds
from tests.models.helpers import assert_states_equal
from ttczoo.convert.nearcollision import (
    IMAGE_SIZE,
    convert_nearcollision,
    load_nearcollision_file,
    nearcollision_config,
    paper_layout,
)
from ttczoo.models import TTCNet, load_weights
from ttczoo.models.backbones import VGG16

FRAMES = 2  # the default run's checkpoint; the paper's is 6


@pytest.fixture(scope="module")
def original() -> dict[str, torch.Tensor]:
    return original_state_dict(num_frames=FRAMES)


@pytest.fixture(scope="module")
def converted(original) -> TTCNet:
    return convert_nearcollision(original, mean=MEAN)


def check_against_reference(net: TTCNet, original, clip: torch.Tensor) -> None:
    with torch.no_grad():
        seconds = net.seconds(net(clip))
        expected = reference_seconds(original, clip, MEAN)
    diff = (seconds - expected).abs().max().item()
    print(f"max abs diff vs functional reference: {diff:.2e} s (outputs {expected.tolist()})")
    torch.testing.assert_close(seconds, expected, atol=1e-4, rtol=1e-5)
    assert (expected - MEAN).abs().min() > 1e-3  # not just the mean


def test_matches_functional_reference(original, converted) -> None:
    assert not converted.training and converted.num_frames == FRAMES
    assert converted.input_spec.image_size == (IMAGE_SIZE, IMAGE_SIZE) == (224, 224)
    clip = torch.randn(1, FRAMES, 3, 224, 224, generator=torch.Generator().manual_seed(1))
    check_against_reference(converted, original, clip)  # the reference concatenates in order


@pytest.mark.slow
def test_the_papers_six_frames_match_the_functional_reference() -> None:
    original = original_state_dict(num_frames=6)
    net = convert_nearcollision(original, mean=MEAN)
    assert net.num_frames == 6
    clip = torch.randn(2, 6, 3, 224, 224, generator=torch.Generator().manual_seed(1))
    check_against_reference(net, original, clip)
    with torch.no_grad():
        seconds = net.seconds(net(clip))
    assert (seconds[0] - seconds[1]).abs() > 1e-3  # and input-dependent


def test_every_weight_is_mapped(original, converted) -> None:
    own = converted.state_dict()
    assert float(own.pop("target_mean")) == pytest.approx(MEAN)
    pairs = {
        "backbone.features.": "rgb_net.0.",
        "fuser.conv.": "conv_layer.",
        "head.layers.": "final_layer.",
    }
    assert len(own) == len(original)
    for key, value in own.items():
        prefix = next(p for p in pairs if key.startswith(p))
        assert torch.equal(value, original[pairs[prefix] + key[len(prefix) :]]), key


def test_paper_layout_sets_the_mean(original, converted) -> None:
    layout = paper_layout(1.5)
    assert layout.strict
    net = convert_nearcollision(original, mean=0.0)
    load_weights(net, original, layout)
    assert net.target_mean.item() == 1.5
    assert_states_equal(
        {k: v for k, v in net.state_dict().items() if k != "target_mean"},
        {k: v for k, v in converted.state_dict().items() if k != "target_mean"},
    )


@pytest.mark.parametrize("wrap", ["module", "state_dict", "model", "state_dict+module"])
def test_wrappers_and_dataparallel_prefix(original, converted, wrap) -> None:
    state = dict(original)
    if "module" in wrap:
        state = {f"module.{k}": v for k, v in state.items()}
    if wrap.startswith("state_dict"):
        state = {"state_dict": state, "epoch": 3}
    elif wrap == "model":
        state = {"model": state, "optimizer": {"lr": 0.001}}
    net = convert_nearcollision(state, mean=MEAN)
    assert_states_equal(net.state_dict(), converted.state_dict())


def test_key_coverage_errors_list_keys(original) -> None:
    state = dict(original)
    del state["rgb_net.0.12.bias"]
    state["extra_layer.weight"] = torch.zeros(3)
    message = (
        r"^paper.pth does not fit the multi-stream VGG-16 layout: missing in the file: "
        r"backbone\.features\.12\.bias \| "
        r"not in the multi-stream VGG-16 layout: extra_layer\.weight$"
    )
    with pytest.raises(ValueError, match=message):
        convert_nearcollision(state, mean=MEAN, source="paper.pth")
    message = (
        r"checkpoint: no 'conv_layer.weight', so this is not the paper's multi-stream VGG-16 "
        r"state dict \(first keys: foo\)"
    )
    with pytest.raises(KeyError, match=message):
        convert_nearcollision({"foo": torch.zeros(1)}, mean=MEAN)


def test_shape_errors(original) -> None:
    state = dict(original, **{"conv_layer.weight": torch.zeros(16, 512, 1, 1)})
    # The key is named as the net's (the layout renames conv_layer to fuser.conv).
    message = (
        r"shape mismatch: 'conv_layer\.weight' \(-> 'fuser\.conv\.weight'\): "
        r"file \(16, 512, 1, 1\), .* \(16, 512, 3, 3\)"
    )
    with pytest.raises(ValueError, match=message):
        convert_nearcollision(state, mean=MEAN)
    state = dict(original, **{"final_layer.1.weight": torch.zeros(2048, 4705)})
    message = (
        r"final_layer.1.weight has shape \(2048, 4705\); expected \(hidden, 16\*7\*7\*num_frames\)"
    )
    with pytest.raises(ValueError, match=message):
        convert_nearcollision(state, mean=MEAN)


def test_num_frames_and_widths_are_inferred_and_checked(original) -> None:
    four = dict(original, **{"final_layer.1.weight": torch.zeros(2048, 16 * 49 * 4)})
    assert nearcollision_config(four)["num_frames"] == 4
    assert nearcollision_config(original) == {
        "num_frames": FRAMES,
        "fuser_args": None,
        "head_args": None,
    }
    with pytest.raises(ValueError, match=f"num_frames=6 given.*means {FRAMES} frames"):
        convert_nearcollision(original, mean=0.0, num_frames=6)
    # Other widths of the same layout build the matching net.
    variant = original_state_dict(num_frames=1, reduced=4, hidden=32)
    assert nearcollision_config(variant) == {
        "num_frames": 1,
        "fuser_args": {"reduced_channels": 4},
        "head_args": {"hidden_features": 32},
    }
    net = convert_nearcollision(variant, mean=1.0, num_frames=1)
    assert net.num_frames == 1 and net.fuser.conv.out_channels == 4
    assert net.head.layers[1].weight.shape == (32, 4 * 7 * 7)
    torch.testing.assert_close(net.head.layers[4].weight, variant["final_layer.4.weight"])


def test_load_file(tmp_path, original, converted) -> None:
    path = tmp_path / "multistream_vgg.pth"
    torch.save({f"module.{k}": v for k, v in original.items()}, path)
    net = load_nearcollision_file(path, mean=MEAN)
    assert_states_equal(net.state_dict(), converted.state_dict())
    with pytest.raises(FileNotFoundError, match="absent.pth"):
        load_nearcollision_file(tmp_path / "absent.pth", mean=MEAN)
    torch.save({"rgb_net.0.0.weight": torch.zeros(1)}, tmp_path / "other.pth")
    with pytest.raises(KeyError, match=r"other.pth: no 'conv_layer.weight'"):
        load_nearcollision_file(tmp_path / "other.pth", mean=MEAN)


def test_voc_finetuned_vgg16_file_loads(tmp_path, original, converted) -> None:
    """A torchvision VGG-16 state dict with a 20-way (PASCAL VOC) classifier loads as ``vgg16``.

    The classifier tensors have their real shapes but stride-0 storage, to keep the file small.
    """
    state = {
        f"features.{k[len('rgb_net.0.') :]}": v
        for k, v in original.items()
        if k.startswith("rgb_net.0.")
    }
    for name, shape in {"0": (4096, 25088), "3": (4096, 4096), "6": (20, 4096)}.items():
        state[f"classifier.{name}.weight"] = torch.zeros(1).expand(*shape)
        state[f"classifier.{name}.bias"] = torch.zeros(shape[0])
    path = tmp_path / "vgg16_voc.pth"
    torch.save(state, path)
    assert path.stat().st_size < 70e6
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a complete features.* set loads without a warning
        backbone = VGG16(pretrained=str(path))
    assert_states_equal(backbone.features.state_dict(), converted.backbone.features.state_dict())
