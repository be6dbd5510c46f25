"""``zoo import``: the paper's two published layouts -> the cache -> loaded by name.

The authors' files are torch pickles of plain state dicts; the tests write random tensors in
both layouts at full size (the dense layer fixes 224 px inputs), once per module.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
import torch

import ttczoo.zoo
from tests.zoo.helpers import REPO_ZOO
from ttczoo.convert.nearcollision import convert_nearcollision
from ttczoo.registry import BACKBONES
from ttczoo.zoo import ZooError
from ttczoo.zoo.cli import main
from ttczoo.zoo.core import IMPORTED, cached_file
from ttczoo.zoo.publish import import_nearcollision, write_paper_manifests
from ttczoo.zoo.store import sha256_file

MS = "msvgg16_concat6.nearcollision"
VOC = "vgg16_voc.nearcollision"
MEAN = 2.98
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
    """The paper's multi-stream VGG-16 layout over 6 frames (ttczoo/convert/nearcollision.py)."""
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


@pytest.fixture(scope="module")
def sources(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("authors")
    files = {
        "ms": folder / "NearCollision_6frames.pth",
        "voc": folder / "vgg16_voc.pth",
        "imagenet": folder / "vgg16_imagenet.pth",
    }
    torch.save(multistream_state(), files["ms"])
    torch.save(torchvision_vgg16_state(20), files["voc"])
    torch.save(torchvision_vgg16_state(1000), files["imagenet"])
    return files


@pytest.fixture(autouse=True)
def _repo_zoo(monkeypatch) -> None:
    monkeypatch.delenv("TTCZOO_ZOO_DIR", raising=False)
    monkeypatch.delenv("TTCZOO_OFFLINE", raising=False)


def _flip_byte(path: Path, offset: int = -100) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


def test_before_import_the_error_says_how(capsys) -> None:
    target = cached_file(ttczoo.zoo.info(MS))
    with pytest.raises(ZooError) as err:
        ttczoo.zoo.load(MS)
    message = str(err.value)
    assert "is not redistributable" in message and "github.com/aashi7/NearCollision" in message
    assert f"python -m ttczoo zoo import nearcollision FILE --mean 2.98 --name {MS}" in message
    assert str(target) in message
    with pytest.raises(ZooError, match=rf"zoo import nearcollision FILE --name {VOC}`"):
        BACKBONES.build("vgg16", image_size=32, pretrained=f"zoo:{VOC}")
    with pytest.raises(SystemExit, match="zoo import nearcollision"):
        main(["get", VOC])


def test_import_multistream_loads_by_name(sources) -> None:
    manifest, path = import_nearcollision(sources["ms"], mean=MEAN)
    assert manifest.name == MS and path == cached_file(manifest) and path.is_file()
    record = json.loads((path.parent / IMPORTED).read_text())
    assert record["sha256"] == sha256_file(path) and record["size"] == path.stat().st_size
    assert record["source"] == str(sources["ms"]) and record["mean"] == MEAN
    net = ttczoo.zoo.load(MS)
    assert not net.training and net.zoo_manifest.name == MS and net.num_frames == 6
    assert float(net.target_mean) == pytest.approx(MEAN)
    reference = convert_nearcollision(multistream_state(), mean=MEAN)
    own = reference.state_dict()
    assert net.state_dict().keys() == own.keys()
    assert all(torch.equal(v, own[k]) for k, v in net.state_dict().items())
    x = torch.randn(1, 6, 3, 224, 224, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        got, expected = net.seconds(net(x)), reference.seconds(reference(x))
    torch.testing.assert_close(got, expected, rtol=0, atol=0)
    assert {row[0]: row[2] for row in ttczoo.zoo.verify()}[MS] == "ok"


def test_import_voc_vgg_is_a_backbone_initialisation(sources) -> None:
    manifest, path = import_nearcollision(sources["voc"])
    assert manifest.name == VOC and path == cached_file(manifest)
    features = {k: v for k, v in torchvision_vgg16_state(20).items() if k.startswith("features.")}
    backbone = BACKBONES.build("vgg16", image_size=32, pretrained=f"zoo:{VOC}")
    assert backbone.state_dict().keys() == features.keys()
    assert all(torch.equal(v, features[k]) for k, v in backbone.state_dict().items())
    loaded = ttczoo.zoo.load(VOC)
    assert not loaded.training
    assert torch.equal(loaded.features[28].weight, features["features.28.weight"])
    from ttczoo.models import create_model

    net = create_model(
        "vgg16", num_frames=2, image_size=64, backbone_args={"pretrained": f"zoo:{VOC}"}
    )
    assert torch.equal(net.backbone.features[0].weight, features["features.0.weight"])


def test_cli_import(sources, capsys) -> None:
    main(["import", "nearcollision", str(sources["ms"]), "--mean", "2.98"])
    out = capsys.readouterr().out
    assert f"imported {sources['ms']} as {MS}" in out and f"ttczoo.zoo.load('{MS}')" in out
    net = ttczoo.zoo.load(MS)
    assert float(net.target_mean) == pytest.approx(2.98)
    assert torch.equal(net.head.layers[4].weight, multistream_state()["final_layer.4.weight"])
    main(["show", MS])
    out = capsys.readouterr().out
    assert f"imported from {sources['ms']}" in out and "--mean" not in out.split("imported")[1]
    # Another mean goes into the weights; show says the manifest's 2.98 is not the one used.
    main(["import", "nearcollision", str(sources["ms"]), "--mean", "3.1"])
    assert float(ttczoo.zoo.load(MS).target_mean) == pytest.approx(3.1)
    capsys.readouterr()
    main(["show", MS])
    assert "with --mean 3.1: the weights' target mean is 3.1 s, not the manifest's 2.98 s" in (
        capsys.readouterr().out
    )


def test_tampered_import_is_rejected_and_deleted(sources) -> None:
    _, path = import_nearcollision(sources["voc"])
    _flip_byte(path)
    with pytest.raises(ZooError, match=r"is not the published file .*it was deleted"):
        BACKBONES.build("vgg16", image_size=32, pretrained=f"zoo:{VOC}")
    assert not path.exists()
    with pytest.raises(ZooError, match="zoo import nearcollision"):
        ttczoo.zoo.load(VOC)


def test_verify_tampered_and_unrecorded_imports(sources) -> None:
    _, path = import_nearcollision(sources["voc"])
    _flip_byte(path)
    status = {row[0]: row[2] for row in ttczoo.zoo.verify()}[VOC]
    assert status.startswith("deleted: ") and "expected sha256" in status and not path.exists()
    _, path = import_nearcollision(sources["voc"])
    (path.parent / IMPORTED).unlink()
    status = {row[0]: row[2] for row in ttczoo.zoo.verify()}[VOC]
    assert status.startswith("deleted: ") and "no import record" in status
    assert not path.exists()


def test_unreadable_import_record(sources) -> None:
    _, path = import_nearcollision(sources["voc"])
    (path.parent / IMPORTED).write_text("{not json")
    with pytest.raises(ZooError, match=r"import record .* is unreadable"):
        ttczoo.zoo.load(VOC)


def test_neither_layout_is_refused_naming_keys(sources, tmp_path) -> None:
    with pytest.raises(ZooError, match=r"neither of the paper's layouts.*features.0.weight"):
        import_nearcollision(sources["imagenet"])  # a 1000-class ImageNet VGG-16
    other = tmp_path / "other.pth"
    torch.save({"encoder.weight": torch.zeros(2, 2), "decoder.bias": torch.zeros(2)}, other)
    with pytest.raises(ZooError, match=r"first keys: encoder.weight, decoder.bias"):
        import_nearcollision(other)
    with pytest.raises(SystemExit, match=r"^error: .*neither of the paper's layouts"):
        main(["import", "nearcollision", str(other)])
    assert not cached_file(ttczoo.zoo.info(MS)).parent.exists()
    assert not cached_file(ttczoo.zoo.info(VOC)).parent.exists()


def test_files_that_are_no_state_dict(tmp_path) -> None:
    with pytest.raises(ZooError, match="file to import not found"):
        import_nearcollision(tmp_path / "nope.pth")
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"this is not a torch file")
    with pytest.raises(ZooError, match=f"{garbage}: cannot be read as a torch state dict"):
        import_nearcollision(garbage)
    scalars = tmp_path / "scalars.pth"
    torch.save({"epoch": 3, "lr": 0.1}, scalars)
    with pytest.raises(ZooError, match=f"{scalars}: .*state dict"):
        import_nearcollision(scalars)
    with pytest.raises(SystemExit, match="cannot be read as a torch state dict"):
        main(["import", "nearcollision", str(garbage)])


def test_layout_must_fit_the_named_entry(sources) -> None:
    with pytest.raises(ZooError, match=rf"is the VOC VGG-16, not the multi-stream net of {MS}"):
        import_nearcollision(sources["voc"], name=MS)
    with pytest.raises(ZooError, match=f"is not the VOC VGG-16 that {VOC} holds"):
        import_nearcollision(sources["ms"], name=VOC)
    with pytest.raises(ZooError, match="is not imported with the nearcollision converter"):
        import_nearcollision(sources["voc"], name="dronet")
    assert not cached_file(ttczoo.zoo.info(MS)).exists()


def test_broken_multistream_file_is_a_zoo_error(tmp_path) -> None:
    state = multistream_state()
    del state["conv_layer.bias"]
    broken = tmp_path / "broken.pth"
    torch.save(state, broken)
    with pytest.raises(ZooError, match=r"target keys with no source: \['fuser.conv.bias'\]"):
        import_nearcollision(broken, mean=MEAN)
    assert not cached_file(ttczoo.zoo.info(MS)).exists()


def test_paper_manifests_are_the_repo_files(tmp_path) -> None:
    written = write_paper_manifests(tmp_path)
    assert sorted(p.name for p in written) == [f"{MS}.yaml", f"{VOC}.yaml"]
    for path in written:
        assert path.read_text() == (REPO_ZOO / path.name).read_text(), path.name


# --- DroNet's published weights -> the shipped entry -----------------------------------------


def _dronet_h5() -> Path:
    import os

    shared = os.environ.get("TTCZOO_SHARED")
    root = Path(shared) if shared else Path(__file__).resolve().parents[2].parent / "shared"
    return root / "dronet" / "model_weights.h5"


@pytest.mark.skipif(not _dronet_h5().is_file(), reason="DroNet's Keras weights not in shared/")
def test_publish_dronet_reproduces_the_shipped_entry(tmp_path, monkeypatch, capsys) -> None:
    from ttczoo.zoo.publish import publish_dronet

    h5 = _dronet_h5()
    licence = h5.parent / "LICENSE"
    folder = tmp_path / "zoo"
    manifest = publish_dronet(h5, folder, licence)
    shipped = ttczoo.zoo.info("dronet")
    assert manifest.file == shipped.file  # same bytes: same sha256 and size
    assert manifest.source == folder / "dronet.yaml"
    for data in (manifest.data, shipped.data):
        data["trained_on"].pop("ttczoo_version")
    assert manifest.data == shipped.data
    assert (folder / "LICENSE.dronet").read_text() == licence.read_text()
    # Again, into a zoo folder that already holds the entry and its licence (the CLI's way).
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(folder))
    main(["import", "dronet", str(h5), "--licence", str(folder / "LICENSE.dronet")])
    assert "dronet.safetensors (1291512 bytes)" in capsys.readouterr().out
    assert ttczoo.zoo.info("dronet").file == shipped.file
    assert (folder / "LICENSE.dronet").read_text() == licence.read_text()
    ttczoo.zoo.load("dronet")
    shutil.rmtree(folder)
    with pytest.raises(SystemExit, match="needs --licence"):
        main(["import", "dronet", str(h5)])


def test_publish_dronet_needs_its_files(tmp_path) -> None:
    from ttczoo.zoo.publish import publish_dronet

    licence = tmp_path / "LICENSE"
    licence.write_text("MIT")
    with pytest.raises(ZooError, match="DroNet weights not found: .*model_weights.h5"):
        publish_dronet(tmp_path / "model_weights.h5", tmp_path / "zoo", licence)
    h5 = tmp_path / "model_weights.h5"
    h5.write_bytes(b"")
    with pytest.raises(ZooError, match="DroNet licence not found: .*NOTICE"):
        publish_dronet(h5, tmp_path / "zoo", tmp_path / "NOTICE")
    assert not (tmp_path / "zoo").exists()
