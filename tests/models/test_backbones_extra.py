"""AlexNet and ResNet-18/34/50 against torchvision's own builders, and the shared weight loader."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn
from torchvision import models as tv

from ttczoo.models.backbones import AlexNet, Backbone, ResNet
from ttczoo.models.backbones.weights import LoadReport, load_state_dict_into, read_state_dict
from ttczoo.registry import BACKBONES

RESNETS = {
    "resnet18": (tv.resnet18, 512),
    "resnet34": (tv.resnet34, 512),
    "resnet50": (tv.resnet50, 2048),
}
# Feature-part parameters: torchvision's totals (11,689,512 / 21,797,672 / 25,557,032) less fc.
RESNET_PARAMS = {"resnet18": 11_176_512, "resnet34": 21_284_672, "resnet50": 23_508_032}


def on_meta(builder) -> nn.Module:
    """A torchvision model without allocating its values (for layouts and counts)."""
    with torch.device("meta"):
        return builder()


def num_params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def shapes(state: dict[str, torch.Tensor]) -> dict[str, tuple[int, ...]]:
    return {k: tuple(v.shape) for k, v in state.items()}


def random_like(state: dict[str, torch.Tensor], seed: int = 0) -> dict[str, torch.Tensor]:
    """Random values of the same shapes; BN variances positive, counters zero."""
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


# --- AlexNet ---------------------------------------------------------------------------------


def test_alexnet_matches_torchvision_layout_and_count() -> None:
    reference = on_meta(tv.alexnet).features
    backbone = AlexNet()
    assert shapes(backbone.features.state_dict()) == shapes(reference.state_dict())
    assert [type(m) for m in backbone.features] == [type(m) for m in reference]
    assert [repr(m) for m in backbone.features] == [repr(m) for m in reference]
    assert num_params(backbone) == num_params(reference) == 2_469_696
    assert backbone.out_channels == 256 and backbone.frame_wise
    assert BACKBONES.accepted_kwargs("alexnet") == ["image_size", "pretrained"]


def test_alexnet_at_224_gives_256x6x6() -> None:
    backbone = AlexNet().eval()
    assert backbone.feature_shape(6) == (6, 6, 6)
    with torch.no_grad():
        assert backbone.forward_frames(torch.zeros(1, 3, 224, 224)).shape == (1, 256, 6, 6)


@pytest.mark.parametrize("size", [63, 64, 100, 127])
def test_alexnet_feature_shape_formula(size: int) -> None:
    backbone = AlexNet(image_size=size)
    assert backbone.feature_shape(2) == Backbone.feature_shape(backbone, 2)


def test_alexnet_refuses_too_small_images() -> None:
    with pytest.raises(ValueError, match="image_size must be >= 63"):
        AlexNet(image_size=62)


@pytest.mark.parametrize("num_frames", range(1, 10))
def test_alexnet_is_frame_wise_for_1_to_9_frames(num_frames: int) -> None:
    torch.manual_seed(num_frames)
    backbone = AlexNet(image_size=64).eval()
    x = torch.randn(2, num_frames, 3, 64, 64, requires_grad=True)
    out = backbone(x)
    assert out.shape == (2, num_frames, 256, 1, 1)
    torch.testing.assert_close(out[:, -1], backbone.forward_frames(x[:, -1]))
    out.sum().backward()
    assert x.grad is not None and x.grad[:, 0].abs().sum() > 0


def test_alexnet_loads_torchvision_state_dict(tmp_path: Path) -> None:
    layout = on_meta(tv.alexnet)
    # A real file also holds classifier.1/4 (4096 x 9216, ...); the last layer is enough here.
    state = random_like(
        {
            k: v
            for k, v in layout.state_dict().items()
            if "classifier.1" not in k and "classifier.4" not in k
        }
    )
    path = tmp_path / "alexnet.pth"
    torch.save(state, path)
    backbone = BACKBONES.build("alexnet", image_size=64, pretrained=str(path)).eval()
    reference = layout.features.to_empty(device="cpu")
    reference.load_state_dict(
        {k.removeprefix("features."): v for k, v in state.items() if k.startswith("features.")}
    )
    x = torch.randn(3, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(backbone.forward_frames(x), reference(x))
    report = backbone.load_pretrained(path)  # classifier.* is ignored without a word
    assert report == LoadReport([], [], [])


def test_alexnet_reports_missing_and_unexpected_keys(tmp_path: Path) -> None:
    state = {f"features.{k}": v for k, v in AlexNet(image_size=64).features.state_dict().items()}
    del state["features.10.bias"]
    state["extra.weight"] = torch.zeros(1)
    torch.save(state, tmp_path / "partial.pth")
    backbone = AlexNet(image_size=64)
    with pytest.warns(UserWarning, match=r"missing keys \['features.10.bias'\]") as record:
        report = backbone.load_pretrained(tmp_path / "partial.pth")
    assert "unexpected keys ['extra.weight']" in str(record[0].message)
    assert (report.missing, report.unexpected) == (["features.10.bias"], ["extra.weight"])


def test_alexnet_refuses_shape_mismatch(tmp_path: Path) -> None:
    state = {f"features.{k}": v for k, v in AlexNet(image_size=64).features.state_dict().items()}
    state["features.3.weight"] = torch.zeros(192, 64, 3, 3)
    torch.save(state, tmp_path / "bad.pth")
    message = (
        r"bad.pth: 'features.3.weight' has shape \(192, 64, 3, 3\), AlexNet expects "
        r"\(192, 64, 5, 5\)"
    )
    with pytest.raises(ValueError, match=message):
        AlexNet(image_size=64, pretrained=str(tmp_path / "bad.pth"))


# --- ResNet ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(RESNETS))
def test_resnet_matches_torchvision_layout_and_count(name: str) -> None:
    builder, channels = RESNETS[name]
    reference = on_meta(builder)
    expected = {k: s for k, s in shapes(reference.state_dict()).items() if not k.startswith("fc.")}
    backbone = BACKBONES.build(name)
    assert isinstance(backbone, ResNet)
    assert shapes(backbone.state_dict()) == expected
    assert list(backbone.state_dict()) == list(expected)  # same order, so same names
    assert not hasattr(backbone, "fc") and not hasattr(backbone, "avgpool")
    assert num_params(backbone) == num_params(reference) - num_params(reference.fc)
    assert num_params(backbone) == RESNET_PARAMS[name]
    assert backbone.out_channels == channels and backbone.frame_wise
    assert backbone.feature_shape(6) == (6, 7, 7)
    assert BACKBONES.accepted_kwargs(name) == ["image_size", "pretrained"]


def test_resnet18_at_224_gives_512x7x7() -> None:
    backbone = BACKBONES.build("resnet18").eval()
    with torch.no_grad():
        assert backbone.forward_frames(torch.zeros(1, 3, 224, 224)).shape == (1, 512, 7, 7)


@pytest.mark.parametrize("size", [1, 31, 33, 50, 64])
def test_resnet_feature_shape_formula(size: int) -> None:
    backbone = BACKBONES.build("resnet18", image_size=size)
    assert backbone.feature_shape(2) == Backbone.feature_shape(backbone, 2)


@pytest.mark.parametrize("num_frames", [1, 2, 5, 9])
def test_resnet18_is_frame_wise(num_frames: int) -> None:
    torch.manual_seed(num_frames)
    backbone = BACKBONES.build("resnet18", image_size=32).eval()
    x = torch.randn(1, num_frames, 3, 32, 32, requires_grad=True)
    out = backbone(x)
    assert out.shape == (1, num_frames, 512, 1, 1)
    torch.testing.assert_close(out[:, 0], backbone.forward_frames(x[:, 0]))
    out.sum().backward()
    assert x.grad is not None


@pytest.mark.parametrize("name", ["resnet18", "resnet50"])
def test_resnet_loads_torchvision_state_dict(name: str, tmp_path: Path) -> None:
    builder, _ = RESNETS[name]
    torch.manual_seed(0)
    reference = builder().eval()
    state = random_like(reference.state_dict())
    reference.load_state_dict(state)
    path = tmp_path / f"{name}.pth"
    torch.save(state, path)  # with fc.*, like a torchvision file
    backbone = BACKBONES.build(name, image_size=64, pretrained=str(path)).eval()
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        trunk = nn.Sequential(*list(reference.children())[:-2])  # torchvision's own modules
        torch.testing.assert_close(backbone.forward_frames(x), trunk(x))


def test_resnet_reports_keys_and_refuses_another_depth(tmp_path: Path) -> None:
    state = BACKBONES.build("resnet18").state_dict()
    del state["layer4.1.bn2.running_var"]
    state["layer5.0.conv1.weight"] = torch.zeros(1)
    torch.save(state, tmp_path / "partial.pth")
    backbone = BACKBONES.build("resnet18")
    with pytest.warns(UserWarning, match=r"missing keys \['layer4.1.bn2.running_var'\]"):
        report = backbone.load_pretrained(tmp_path / "partial.pth")
    assert report.unexpected == ["layer5.0.conv1.weight"]

    torch.save(on_meta(tv.resnet50).to_empty(device="cpu").state_dict(), tmp_path / "r50.pth")
    message = r"r50.pth: 'layer1.0.conv1.weight' has shape \(64, 64, 1, 1\), ResNet-18 expects"
    with pytest.raises(ValueError, match=message):
        backbone.load_pretrained(tmp_path / "r50.pth")
    torch.save({"backbone.conv1.weight": torch.zeros(1)}, tmp_path / "foreign.pth")
    with pytest.raises(ValueError, match="no key of ResNet-18.*backbone.conv1.weight"):
        backbone.load_pretrained(tmp_path / "foreign.pth")


# --- the shared loader -----------------------------------------------------------------------


def test_read_state_dict_formats(tmp_path: Path) -> None:
    safetensors = pytest.importorskip("safetensors.torch")
    state = {"a.weight": torch.arange(3.0), "b.bias": torch.ones(2)}
    safetensors.save_file(state, str(tmp_path / "w.safetensors"))
    torch.save({"epoch": 3, "state_dict": state}, tmp_path / "ckpt.pth")
    torch.save({f"module.{k}": v for k, v in state.items()}, tmp_path / "dp.bin")
    for name in ("w.safetensors", "ckpt.pth", "dp.bin"):
        loaded = read_state_dict(tmp_path / name, what="Net")
        assert list(loaded) == list(state), name
        torch.testing.assert_close(loaded["a.weight"], state["a.weight"])
    with pytest.raises(FileNotFoundError, match="pretrained Net weights not found: .*none.pt"):
        read_state_dict(tmp_path / "none.pt", what="Net")
    torch.save([torch.zeros(1)], tmp_path / "list.pt")
    with pytest.raises(ValueError, match="list.pt: expected a state dict, got list"):
        read_state_dict(tmp_path / "list.pt", what="Net")
    torch.save({"a.weight": torch.zeros(1), "note": "hello"}, tmp_path / "mixed.pt")
    with pytest.raises(ValueError, match="'note' holds a str"):
        read_state_dict(tmp_path / "mixed.pt", what="Net")


def test_loader_drop_and_strict() -> None:
    module = nn.Sequential(nn.Linear(2, 3), nn.BatchNorm1d(3))
    state = {f"net.{k}": v.clone() for k, v in module.state_dict().items()}
    del state["net.1.num_batches_tracked"]  # optional: files older than PyTorch 0.4.1 lack it
    state["head.weight"] = torch.zeros(1)
    with pytest.warns(UserWarning, match=r"dropped \['head.weight'\] \(the head\)"):
        report = load_state_dict_into(
            module, state, source="f.pt", what="Net", prefix="net.",
            drop={"head.": "the head"}, strict=True,
        )  # fmt: skip
    assert report == LoadReport([], [], ["head.weight"])
    del state["net.0.bias"]
    state["net.2.weight"] = torch.zeros(1)
    message = (
        r"f.pt: does not match Net: missing keys \['net.0.bias'\], unexpected keys "
        r"\['net.2.weight'\]"
    )
    with pytest.raises(ValueError, match=message):
        load_state_dict_into(
            module, state, source="f.pt", what="Net", prefix="net.", ignore=("head.",), strict=True
        )


def test_resnet8_smallest_image_runs_and_a_smaller_one_is_refused():
    import torch

    from ttczoo.registry import BACKBONES

    net = BACKBONES.build("resnet8", image_size=5)
    assert net.feature_shape(1) == (1, 1, 1)
    out = net.forward_frames(torch.zeros(2, 1, 5, 5))
    assert out.shape == (2, net.out_channels, 1, 1)
    with pytest.raises(ValueError, match="image_size must be >= 5"):
        BACKBONES.build("resnet8", image_size=4)
