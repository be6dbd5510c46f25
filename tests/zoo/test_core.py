"""ttczoo.zoo by name (``ttczoo/zoo/core.py``): the shipped entries, loading, verification,
refusals, downloads, ``zoo:NAME`` weights and entries as configs. The ``zoo`` command is tested
in tests/cli/test_zoo.py."""

from __future__ import annotations

import functools
import os
import pickle
import shutil
from pathlib import Path

import pytest
import torch
import yaml

import ttczoo.zoo
from tests.models.helpers import assert_payload_runs, malicious_file
from tests.zoo.helpers import (
    REPO_ZOO,
    TINY_ARCH,
    TINY_MEAN,
    dronet_h5,
    flip_byte,
    needs_dronet_h5,
    tiny_clip,
    tiny_net,
    write_tiny_entry,
)
from ttczoo.models import create_model
from ttczoo.models.parts import BACKBONES
from ttczoo.models.spec import _GRAY_WEIGHTS
from ttczoo.models.weights import resolve_weights
from ttczoo.publish import save_safetensors
from ttczoo.zoo import ZooError
from ttczoo.zoo.core import (
    ARCHITECTURE_KEYS,
    FITTED_KEYS,
    build_model,
    cached_file,
    entry_config,
    entry_config_yaml,
    entry_file,
    load_into,
    load_state,
)
from ttczoo.zoo.manifest import read_manifest, validate, write_manifest
from ttczoo.zoo.store import sha256_file

REPO_MANIFESTS = {p.stem: read_manifest(p) for p in sorted(REPO_ZOO.glob("*.yaml"))}
SHIPPED = [
    name
    for name, m in REPO_MANIFESTS.items()
    if m.file.get("path") and (REPO_ZOO / m.file["path"]).is_file()
]
TTCNETS = [name for name, m in REPO_MANIFESTS.items() if m.kind == "ttcnet"]


@pytest.fixture(autouse=True)
def _repo_zoo(monkeypatch) -> None:
    """The repo's zoo folder, online, whatever the caller's environment says."""
    monkeypatch.delenv("TTCZOO_ZOO_DIR", raising=False)
    monkeypatch.delenv("TTCZOO_OFFLINE", raising=False)


@pytest.fixture
def zoo(tmp_path, monkeypatch) -> Path:
    """An empty zoo folder of the test's own."""
    folder = tmp_path / "zoo"
    folder.mkdir()
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(folder))
    return folder


@pytest.fixture
def repo_copy(zoo) -> Path:
    """A copy of the repo's zoo folder (manifests and shipped files)."""
    for path in REPO_ZOO.iterdir():
        shutil.copy2(path, zoo / path.name)
    return zoo


@functools.cache
def built_on_meta(name: str):
    """The entry's architecture on the meta device: shapes, no memory, no file read."""
    with torch.device("meta"):
        return build_model(REPO_MANIFESTS[name])


def _spec(model):
    """A TTCNet's or backbone's input spec; DroNet's is its backbone's."""
    return model.input_spec if hasattr(model, "input_spec") else model.backbone.input_spec


# --- the shipped entries: zoo/*.yaml is the only copy of each manifest ------------------------


def test_repo_zoo_is_listed() -> None:
    assert ttczoo.zoo.zoo_dirs() == [REPO_ZOO]
    assert ttczoo.zoo.list() == sorted(REPO_MANIFESTS)
    assert {"dronet", "msvgg16_concat6.nearcollision", "vgg16_voc.nearcollision"} <= set(
        REPO_MANIFESTS
    )
    assert {"dronet", "resnet8_concat6.synth", "resnet8_concat6_gaussian.synth"} <= set(SHIPPED)


@pytest.mark.parametrize("name", sorted(REPO_MANIFESTS))
def test_shipped_manifest_is_valid_and_current(name) -> None:
    manifest = ttczoo.zoo.info(name)
    assert manifest.source == REPO_ZOO / f"{name}.yaml"
    assert manifest.migrated_from is None
    raw = yaml.safe_load(manifest.source.read_text())
    assert raw["format_version"] == ttczoo.zoo.FORMAT_VERSION
    assert validate(raw, manifest.source) == manifest.data  # as written, no migration
    assert (manifest.file.get("path") is not None) or manifest.needs_import or manifest.file["url"]


@pytest.mark.parametrize("name", sorted(REPO_MANIFESTS))
def test_shipped_manifest_builds_on_meta_with_its_parameter_count(name) -> None:
    manifest, model = REPO_MANIFESTS[name], built_on_meta(name)
    assert all(p.is_meta for p in model.parameters())
    assert manifest.model["parameters"] == sum(p.numel() for p in model.parameters())
    spec = _spec(model)
    inp = manifest.input
    assert tuple(inp["image_size"]) == spec.image_size
    assert manifest.model["backbone_args"]["image_size"] == spec.image_size[0]
    assert inp["channels"] == spec.channels
    assert inp["channel_order"] == ("rgb" if spec.channels == 3 else "gray")
    assert tuple(inp["mean"]) == pytest.approx(spec.mean, abs=1e-6)
    assert tuple(inp["std"]) == pytest.approx(spec.std, abs=1e-6)
    if manifest.kind == "ttcnet":
        assert model.num_frames == manifest.num_frames


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_entry_loads_and_runs(name) -> None:
    manifest = REPO_MANIFESTS[name]
    model = ttczoo.zoo.load(name)
    assert model.zoo_manifest.name == name
    assert not model.training and not any(m.training for m in model.modules())
    h, w = manifest.image_size
    with torch.no_grad():
        if manifest.kind == "ttcnet":
            assert float(model.target_mean) == pytest.approx(manifest.model["target_mean"])
            gen = torch.Generator().manual_seed(0)
            clip = torch.randint(0, 256, (1, manifest.num_frames, 3, h, w), generator=gen)
            seconds = model.seconds(model(clip.to(torch.uint8)))
            assert seconds.shape == (1,) and torch.isfinite(seconds).all()
        elif manifest.kind == "dronet":
            frames = torch.rand(1, manifest.input["channels"], h, w, generator=torch.Generator())
            steering, collision = model(frames)
            assert steering.shape == collision.shape == (1, 1)
            assert torch.isfinite(steering).all()
            assert 0.0 <= float(collision) <= 1.0
            # The same frame twice gives the same answer: no dropout in eval mode.
            assert torch.equal(model(frames)[0], steering)
        else:
            maps = model(torch.rand(1, 1, manifest.input["channels"], h, w))
            assert torch.isfinite(maps).all()


def test_dronet_file_holds_the_published_values() -> None:
    """Not a random init: the shipped file differs from a freshly built DroNet."""
    model = ttczoo.zoo.load("dronet")
    fresh = build_model(REPO_MANIFESTS["dronet"])
    assert not torch.equal(model.steering.weight, fresh.steering.weight)
    assert entry_file("dronet") == REPO_ZOO / "dronet.safetensors"


@needs_dronet_h5
def test_shipped_dronet_is_dronets_h5_converted() -> None:
    """zoo/dronet.safetensors holds exactly the tensors converted from the authors' .h5."""
    from ttczoo.convert.dronet import load_dronet_h5

    converted = load_dronet_h5(dronet_h5())
    shipped = load_state(REPO_ZOO / "dronet.safetensors", "dronet")
    assert converted.keys() == shipped.keys()
    for key, value in shipped.items():
        assert converted[key].dtype == value.dtype, key
        assert torch.equal(converted[key], value), key


@pytest.mark.parametrize("in_channels", [1, 3])
def test_pretrained_zoo_dronet_gives_dronets_backbone(in_channels) -> None:
    dronet = ttczoo.zoo.load("dronet").backbone.state_dict()
    backbone = BACKBONES.build(
        "resnet8", in_channels=in_channels, image_size=64, pretrained="zoo:dronet"
    )
    state = backbone.state_dict()
    assert state.keys() == dronet.keys()
    for key, value in dronet.items():
        if key == "conv1.weight" and in_channels == 3:
            value = value * torch.tensor(_GRAY_WEIGHTS).view(1, 3, 1, 1)
        assert torch.equal(state[key], value), key
    # And through create_model's backbone_args, as a config says it.
    net = create_model(
        "resnet8",
        num_frames=2,
        backbone_args={"in_channels": 1, "image_size": 64, "pretrained": "zoo:dronet"},
    )
    assert torch.equal(net.backbone.block3.conv2.weight, dronet["block3.conv2.weight"])


def test_zoo_names_weights_wherever_weights_are_named() -> None:
    """``zoo:NAME`` is a weights source: the verified local file of the entry."""
    assert resolve_weights("zoo:dronet") == REPO_ZOO / "dronet.safetensors"
    assert ttczoo.zoo.resolve_weights("dronet") == str(REPO_ZOO / "dronet.safetensors")
    with pytest.raises(ZooError, match=r"unknown zoo entry 'dronett'; did you mean dronet\?"):
        resolve_weights("zoo:dronett")
    with pytest.raises(FileNotFoundError, match=r"weights not found: nofile.pt .*zoo:NAME"):
        resolve_weights("nofile.pt")


def test_unknown_name_lists_close_matches() -> None:
    with pytest.raises(ZooError, match=r"unknown zoo entry 'dronett'; did you mean dronet\?"):
        ttczoo.zoo.info("dronett")
    with pytest.raises(ZooError, match=r"did you mean msvgg16_concat6.nearcollision"):
        ttczoo.zoo.load("msvgg16_concat5.nearcollision")
    with pytest.raises(
        ZooError,
        match=r"unknown zoo entry 'zzz' \(entries: .*dronet, .*; python -m ttczoo zoo list\)$",
    ):
        ttczoo.zoo.info("zzz")
    with pytest.raises(ZooError, match="unknown zoo entry"):
        BACKBONES.build("resnet8", pretrained="zoo:dronett")


@pytest.mark.parametrize("bad", ["../zoo/dronet", "sub/dronet", ""])
def test_names_are_not_paths(repo_copy, bad) -> None:
    (repo_copy / "sub").mkdir()
    shutil.copy2(repo_copy / "dronet.yaml", repo_copy / "sub" / "dronet.yaml")
    with pytest.raises(ZooError, match="unknown zoo entry"):
        ttczoo.zoo.info(bad)


def test_first_zoo_folder_wins(tmp_path, monkeypatch) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    write_tiny_entry(a, "x.tiny", seed=1)
    write_tiny_entry(b, "x.tiny", seed=2)
    write_tiny_entry(b, "y.tiny", seed=3)
    monkeypatch.setenv("TTCZOO_ZOO_DIR", f"{a}{os.pathsep}{b}")
    assert ttczoo.zoo.list() == ["x.tiny", "y.tiny"]
    assert ttczoo.zoo.info("x.tiny").source == a / "x.tiny.yaml"
    assert ttczoo.zoo.manifests()["x.tiny"].source == a / "x.tiny.yaml"


def test_a_broken_manifest_is_skipped_by_name_not_fatal(tmp_path, monkeypatch) -> None:
    write_tiny_entry(tmp_path, "x.tiny", seed=1)
    (tmp_path / "y.broken.yaml").write_text("name: y.broken\n")
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(tmp_path))
    with pytest.warns(UserWarning, match=r"y\.broken\.yaml.*missing field"):
        assert ttczoo.zoo.list() == ["x.tiny"]
    with pytest.raises(ZooError, match=r"y\.broken\.yaml.*missing field"):
        ttczoo.zoo.manifests(strict=True)
    skipped = []
    assert list(ttczoo.zoo.manifests(skipped=skipped)) == ["x.tiny"] and len(skipped) == 1
    with pytest.raises(ZooError, match=r"y\.broken\.yaml.*missing field"):  # verify is strict
        ttczoo.zoo.verify()
    with pytest.raises(ZooError, match="unknown zoo entry|missing field"):
        ttczoo.zoo.info("y.broken")


def test_an_installed_wheel_finds_its_shipped_zoo(tmp_path, monkeypatch) -> None:
    from ttczoo.zoo import core

    prefix_zoo = tmp_path / "prefix" / core.INSTALLED_ZOO
    write_tiny_entry(prefix_zoo, "x.tiny", seed=1)
    monkeypatch.delenv("TTCZOO_ZOO_DIR", raising=False)
    monkeypatch.setattr(core, "SOURCE_ZOO", tmp_path / "site-packages" / "zoo")  # no checkout
    monkeypatch.setattr(core, "_installed_zoos", lambda: [tmp_path / "none", prefix_zoo])
    assert core.zoo_dirs() == [prefix_zoo] and ttczoo.zoo.list() == ["x.tiny"]
    monkeypatch.setattr(core, "_installed_zoos", lambda: [tmp_path / "none"])
    assert core.zoo_dirs() == [core.SOURCE_ZOO]  # nothing anywhere: messages name the source


def test_the_wheel_carries_every_shipped_zoo_file() -> None:
    tomllib = pytest.importorskip("tomllib")
    root = REPO_ZOO.parent
    data_files = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"][
        "data-files"
    ]
    from ttczoo.zoo.core import INSTALLED_ZOO

    patterns = data_files[INSTALLED_ZOO.as_posix()]
    shipped = {p.relative_to(root).as_posix() for p in (root / "zoo").iterdir() if p.is_file()}
    covered = {f for f in shipped if any(Path(f).match(pattern) for pattern in patterns)}
    assert covered == shipped and not any((root / "zoo").glob("*/")), "zoo/ has sub-folders"


def test_a_broken_first_copy_keeps_its_name_everywhere(tmp_path, monkeypatch) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    write_tiny_entry(b, "x.tiny", seed=2)
    (a / "x.tiny.yaml").write_text("name: x.tiny\n")  # first folder, broken
    monkeypatch.setenv("TTCZOO_ZOO_DIR", f"{a}{os.pathsep}{b}")
    skipped = []
    assert ttczoo.zoo.manifests(skipped=skipped) == {} and "a/x.tiny.yaml" in skipped[0]
    with pytest.raises(ZooError, match="a/x.tiny.yaml"):  # the same file info() reads
        ttczoo.zoo.info("x.tiny")


def test_a_shipped_file_must_sit_beside_its_manifest(zoo, tmp_path) -> None:
    data, _ = write_tiny_entry(zoo, "x.tiny")
    outside = tmp_path / "outside"
    outside.mkdir()
    shutil.move(zoo / "x.tiny.safetensors", outside / "x.tiny.safetensors")
    data["file"]["path"] = "../outside/x.tiny.safetensors"
    write_manifest(data, zoo / "x.tiny.yaml")
    with pytest.raises(ZooError, match="'file.path' '../outside/x.tiny.safetensors' leaves"):
        ttczoo.zoo.load("x.tiny")


def test_a_broken_import_record_is_reported_not_said_deleted(zoo) -> None:
    shutil.copy2(REPO_ZOO / "vgg16_voc.nearcollision.yaml", zoo)
    manifest = ttczoo.zoo.info("vgg16_voc.nearcollision")
    target = cached_file(manifest)
    target.parent.mkdir(parents=True)
    target.write_bytes(b"x" * 16)
    record = target.parent / "imported.json"
    for content, message in (
        ('{"sha256": "abc"}', "unreadable"),
        ('{"sha256": "abc", "size": 16}', r"imported.json is unreadable .*'abc'"),
        ("[1, 2]", r"imported.json is unreadable \(holds a list, not an object\)"),
    ):
        record.write_text(content)
        (row,) = [r for r in ttczoo.zoo.verify() if r[0] == "vgg16_voc.nearcollision"]
        assert row[2].startswith("BAD: ") and target.exists(), row
        with pytest.raises(ZooError, match=message):
            ttczoo.zoo.entry_file("vgg16_voc.nearcollision")


# --- hashes ---------------------------------------------------------------------------------


def test_shipped_file_hash_mismatch_is_reported_not_deleted(repo_copy) -> None:
    shipped = repo_copy / "dronet.safetensors"
    expected = REPO_MANIFESTS["dronet"].file["sha256"]
    flip_byte(shipped)
    found = sha256_file(shipped)
    with pytest.raises(ZooError) as err:
        ttczoo.zoo.load("dronet")
    message = str(err.value)
    assert f"expected sha256 {expected}, found {found}" in message
    assert "zoo entry dronet" in message and str(shipped) in message
    assert shipped.is_file() and sha256_file(shipped) == found  # never delete a shipped file
    with pytest.raises(ZooError, match="expected sha256"):
        BACKBONES.build("resnet8", pretrained="zoo:dronet")
    assert shipped.is_file()


def test_shipped_file_of_wrong_size(repo_copy) -> None:
    shipped = repo_copy / "dronet.safetensors"
    shipped.write_bytes(shipped.read_bytes()[:-10])
    with pytest.raises(ZooError, match="expected 1291512 bytes, found 1291502 bytes"):
        ttczoo.zoo.get("dronet")
    assert shipped.is_file()


def test_bad_cached_copy_is_deleted_then_fetched_again(zoo, tmp_path) -> None:
    source = tmp_path / "published" / "w.safetensors"
    data, state = write_tiny_entry(zoo, "x.tiny", url_source=source)
    manifest = ttczoo.zoo.info("x.tiny")
    cached = cached_file(manifest)
    cached.parent.mkdir(parents=True)
    shutil.copy2(source, cached)
    flip_byte(cached)
    bad = sha256_file(cached)
    # Without downloads the bad copy is an error, and deleted.
    with pytest.raises(ZooError) as err:
        ttczoo.zoo.entry_file("x.tiny", download=False)
    assert f"expected sha256 {data['file']['sha256']}, found {bad}" in str(err.value)
    assert not cached.exists()
    shutil.copy2(source, cached)
    flip_byte(cached)
    net = ttczoo.zoo.load("x.tiny", progress=False)  # the bad copy is replaced from the URL
    assert sha256_file(cached) == data["file"]["sha256"]
    assert torch.equal(net.head.layers[1].weight, state["head.layers.1.weight"])


def test_missing_shipped_file_says_where_to_put_it(repo_copy) -> None:
    (repo_copy / "dronet.safetensors").unlink()
    with pytest.raises(ZooError, match=rf"its file is missing; put it at .*{repo_copy}/dronet"):
        ttczoo.zoo.load("dronet")


# --- what is never read ---------------------------------------------------------------------


def _no_unpickling(monkeypatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("the zoo unpickled a file")

    monkeypatch.setattr(torch, "load", refuse)
    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)


@pytest.mark.parametrize("zipfile", [True, False], ids=["zip", "legacy"])
def test_pickled_file_is_refused_unopened(zoo, monkeypatch, zipfile) -> None:
    data, state = write_tiny_entry(zoo, "x.tiny")
    weights = zoo / "x.tiny.safetensors"
    torch.save(state, weights, _use_new_zipfile_serialization=zipfile)
    data["file"].update(sha256=sha256_file(weights), size=weights.stat().st_size)
    write_manifest(data, zoo / "x.tiny.yaml")
    _no_unpickling(monkeypatch)
    with pytest.raises(ZooError) as err:
        ttczoo.zoo.load("x.tiny")
    message = str(err.value)
    assert message.startswith("zoo entry 'x.tiny': ")
    assert f"{weights} is not a safetensors file" in message
    assert "zoo files are never unpickled" in message and "zoo add" in message


def test_a_zoo_file_that_would_run_code_is_refused_and_nothing_runs(zoo, tmp_path) -> None:
    """A pickle whose hash the manifest states (a malicious publisher): refused by its bytes,
    with nothing of it unpickled, by load and by ``zoo:NAME`` weights references alike."""
    assert_payload_runs(tmp_path)
    marker = tmp_path / "ran.marker"
    data, _ = write_tiny_entry(zoo, "x.tiny")
    weights = malicious_file(zoo / "x.tiny.safetensors", marker)
    data["file"].update(sha256=sha256_file(weights), size=weights.stat().st_size)
    write_manifest(data, zoo / "x.tiny.yaml")
    for use in (lambda: ttczoo.zoo.load("x.tiny"), lambda: tiny_net().load_weights("zoo:x.tiny")):
        with pytest.raises(ZooError, match=f"{weights} is not a safetensors file; zoo files are "):
            use()
    assert not marker.exists()


def test_load_state_reads_safetensors_only(tmp_path, monkeypatch) -> None:
    state = {"w": torch.arange(4.0), "n": torch.tensor(3)}
    path = tmp_path / "w.safetensors"
    save_safetensors(state, path)
    loaded = load_state(path, "x.tiny")
    assert isinstance(loaded, dict) and loaded.keys() == state.keys()
    assert all(torch.equal(loaded[k], v) and loaded[k].dtype == v.dtype for k, v in state.items())
    other = tmp_path / "w.pt"
    torch.save(state, other)
    _no_unpickling(monkeypatch)
    with pytest.raises(ZooError, match=rf"zoo entry 'x.tiny': {other} is not a safetensors file"):
        load_state(other, "x.tiny")
    # By its content, not its name: a download's URL may have no .safetensors suffix.
    nameless = tmp_path / "content"
    save_safetensors(state, nameless)
    assert load_state(nameless, "x.tiny").keys() == state.keys()


def test_a_zoo_weights_reference_is_safetensors_or_refused(zoo, monkeypatch) -> None:
    """``zoo:NAME`` in init_weights / pretrained reads the file by content: never a pickle."""
    data, state = write_tiny_entry(zoo, "x.tiny")
    assert resolve_weights("zoo:x.tiny") == zoo / "x.tiny.safetensors"
    weights = zoo / "x.tiny.safetensors"
    torch.save(state, weights)
    data["file"].update(sha256=sha256_file(weights), size=weights.stat().st_size)
    write_manifest(data, zoo / "x.tiny.yaml")
    _no_unpickling(monkeypatch)
    with pytest.raises(ZooError, match="is not a safetensors file; zoo files are never unpickled"):
        resolve_weights("zoo:x.tiny")


def test_garbage_file_is_not_safetensors(zoo, monkeypatch) -> None:
    data, _ = write_tiny_entry(zoo, "x.tiny")
    weights = zoo / "x.tiny.safetensors"
    weights.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json at all!")
    data["file"].update(sha256=sha256_file(weights), size=weights.stat().st_size)
    write_manifest(data, zoo / "x.tiny.yaml")
    _no_unpickling(monkeypatch)
    with pytest.raises(ZooError, match="is not a valid safetensors file"):
        ttczoo.zoo.load("x.tiny")


def test_safetensors_whose_header_length_looks_like_pickle(tmp_path) -> None:
    """A header length of 0x..80 starts the file with the pickle opcode byte 0x80."""
    from safetensors.torch import save_file

    state = {"w": torch.arange(4.0)}
    path = tmp_path / "w.safetensors"
    for pad in range(300):
        save_file(state, str(path), {"pad": "x" * pad})
        if path.read_bytes()[:1] == b"\x80":
            break
    else:
        pytest.fail("no padding gave a header length ending in 0x80")
    loaded = load_state(path, "x.tiny")
    assert loaded.keys() == {"w"} and torch.equal(loaded["w"], state["w"])


def _entry_with_state(zoo: Path, state: dict) -> Path:
    data, _ = write_tiny_entry(zoo, "x.tiny")
    weights = zoo / "x.tiny.safetensors"
    sha, size = save_safetensors(state, weights)
    data["file"].update(sha256=sha, size=size)
    write_manifest(data, zoo / "x.tiny.yaml")
    return weights


def test_tensors_of_the_wrong_shape_are_named(zoo) -> None:
    state = tiny_net().state_dict()
    width = state["head.layers.1.weight"].shape[1]
    state["head.layers.1.weight"] = torch.zeros(9, width)
    weights = _entry_with_state(zoo, state)
    with pytest.raises(ZooError) as err:
        ttczoo.zoo.load("x.tiny")
    what = "ttcnet resnet8 + concat + regression, 2 frames"
    assert str(err.value) == (
        f"zoo entry 'x.tiny': {weights} does not fit {what}: shape mismatch: "
        f"'head.layers.1.weight': file (9, {width}), {what} (8, {width})"
    )


def test_missing_and_extra_keys_are_named(zoo) -> None:
    state = tiny_net().state_dict()
    del state["backbone.conv1.weight"]
    state["extra.weight"] = torch.zeros(2)
    _entry_with_state(zoo, state)
    with pytest.raises(ZooError) as err:
        ttczoo.zoo.load("x.tiny")
    message = str(err.value)
    assert "missing in the file: backbone.conv1.weight |" in message
    assert message.endswith("not in ttcnet resnet8 + concat + regression, 2 frames: extra.weight")
    assert "more)" not in message


def test_long_key_lists_are_cut_and_say_so(tmp_path) -> None:
    manifest = REPO_MANIFESTS["dronet"]
    model = build_model(manifest)
    state = model.state_dict()
    keys = [k for k in state if not k.endswith("num_batches_tracked")]  # counters may be absent
    for key in keys[:9]:  # nine missing, one unexpected: the missing list is cut at eight
        del state[key]
    state["extra.weight"] = torch.zeros(1)
    with pytest.raises(ZooError) as err:
        load_into(model, state, manifest, tmp_path / "w.safetensors")
    message = str(err.value)
    assert message.startswith(f"zoo entry 'dronet': {tmp_path / 'w.safetensors'} does not fit")
    assert f"{keys[7]} (and 1 more) | not in dronet resnet8: extra.weight" in message
    assert keys[8] not in message


def test_load_into_fills_every_tensor(tmp_path) -> None:
    manifest = read_manifest(REPO_ZOO / "dronet.yaml")
    model = build_model(manifest)
    state = ttczoo.zoo.load("dronet").state_dict()
    load_into(model, state, manifest, tmp_path / "w.safetensors")
    assert all(torch.equal(v, state[k]) for k, v in model.state_dict().items())


# --- downloads ------------------------------------------------------------------------------


def test_url_entry_downloads_into_the_cache_then_loads(zoo, tmp_path, monkeypatch) -> None:
    source = tmp_path / "published" / "w.safetensors"
    data, state = write_tiny_entry(zoo, "x.tiny", url_source=source)
    manifest = ttczoo.zoo.info("x.tiny")
    cached = cached_file(manifest)
    assert not cached.exists()
    with pytest.raises(ZooError, match=r"is not in the cache .* run `python -m ttczoo zoo get x"):
        entry_file("x.tiny", download=False)
    net = ttczoo.zoo.load("x.tiny", progress=False)
    assert cached.is_file() and cached.parent.parent.name == "zoo"
    assert sha256_file(cached) == data["file"]["sha256"]
    reference = tiny_net(seed=7)
    reference.load_state_dict(state)
    clip = tiny_clip()
    with torch.no_grad():
        torch.testing.assert_close(net(clip), reference(clip), rtol=0, atol=0)
    # From now on the cache is enough: offline, with the source gone.
    source.unlink()
    monkeypatch.setenv("TTCZOO_OFFLINE", "1")
    assert ttczoo.zoo.get("x.tiny") == cached
    ttczoo.zoo.load("x.tiny")


def test_offline_url_entry_not_cached(zoo, monkeypatch) -> None:
    data, _ = write_tiny_entry(zoo, "x.tiny")
    (zoo / "x.tiny.safetensors").unlink()
    url = "https://example.invalid/models/x.tiny.safetensors"
    del data["file"]["path"]
    data["file"]["url"] = url
    write_manifest(data, zoo / "x.tiny.yaml")
    monkeypatch.setenv("TTCZOO_OFFLINE", "1")
    target = cached_file(ttczoo.zoo.info("x.tiny"))
    with pytest.raises(ZooError) as err:
        ttczoo.zoo.load("x.tiny")
    message = str(err.value)
    assert "TTCZOO_OFFLINE" in message
    assert f"download {url} and put it at {target}" in message
    assert "python -m ttczoo zoo get x.tiny" in message
    assert not target.exists()


# --- verify ---------------------------------------------------------------------------------


def test_verify_statuses(repo_copy, tmp_path) -> None:
    write_tiny_entry(repo_copy, "a.ok", url_source=tmp_path / "src" / "a.safetensors")
    write_tiny_entry(repo_copy, "b.bad", url_source=tmp_path / "src" / "b.safetensors")
    write_tiny_entry(repo_copy, "c.missing", url_source=tmp_path / "src" / "c.safetensors")
    ttczoo.zoo.get("a.ok", progress=False)
    bad = ttczoo.zoo.get("b.bad", progress=False)
    flip_byte(bad)
    flip_byte(repo_copy / "dronet.safetensors")
    rows = {name: (path, status) for name, path, status in ttczoo.zoo.verify()}
    assert sorted(rows) == ttczoo.zoo.list()
    assert rows["a.ok"] == (cached_file(ttczoo.zoo.info("a.ok")), "ok")
    assert rows["b.bad"][1].startswith("deleted: ") and "expected sha256" in rows["b.bad"][1]
    assert not bad.exists()
    assert rows["c.missing"] == (None, "missing")
    assert rows["dronet"][0] == repo_copy / "dronet.safetensors"
    assert rows["dronet"][1].startswith("BAD: ") and (repo_copy / "dronet.safetensors").is_file()
    assert rows["msvgg16_concat6.nearcollision"] == (None, "missing")
    # Again: b.bad is missing now; the shipped dronet is still bad.
    rows = {name: status for name, _, status in ttczoo.zoo.verify()}
    assert rows["b.bad"] == "missing" and rows["dronet"].startswith("BAD: ")


def test_verify_of_the_shipped_zoo_is_all_ok_or_missing() -> None:
    rows = {name: (path, status) for name, path, status in ttczoo.zoo.verify()}
    assert sorted(rows) == ttczoo.zoo.list()
    for name in SHIPPED:
        assert rows[name] == (REPO_ZOO / f"{name}.safetensors", "ok")
    assert rows["vgg16_voc.nearcollision"] == (None, "missing")  # nothing imported yet


# --- a zoo entry is a config ----------------------------------------------------------------


def test_entry_config_is_the_architecture_and_its_weights(zoo) -> None:
    write_tiny_entry(zoo, "x.tiny")
    config = entry_config("x.tiny")
    assert config == {"model": {**TINY_ARCH, "init_weights": "zoo:x.tiny"}}
    assert list(config["model"])[:-1] == [k for k in ARCHITECTURE_KEYS]
    assert entry_config(ttczoo.zoo.info("x.tiny")) == config  # by name or by manifest
    text = entry_config_yaml("x.tiny")
    assert text.startswith("# zoo entry x.tiny: tiny test entry x.tiny\n")
    assert yaml.safe_load(text) == config


@pytest.mark.parametrize("name", TTCNETS)
def test_every_shipped_ttcnet_is_a_config(name) -> None:
    model = entry_config(name)["model"]
    m = REPO_MANIFESTS[name].model
    fitted = {k: m[k] for k in FITTED_KEYS if m.get(k) is not None}  # validation's, applied
    assert model == {
        **{k: m[k] for k in ARCHITECTURE_KEYS},
        **fitted,
        "init_weights": f"zoo:{name}",
    }
    assert "target_mean" not in model and "parameters" not in model  # the weights say those


@pytest.mark.parametrize("name", ["dronet", "vgg16_voc.nearcollision"])
def test_entry_config_needs_a_ttcnet(name) -> None:
    for call in (entry_config, entry_config_yaml):
        with pytest.raises(ZooError, match=rf"not a whole TTCNet.*pretrained: zoo:{name}"):
            call(name)


def test_ttcmodule_of_an_entry_config_is_the_entry(zoo) -> None:
    from ttczoo.module import TTCModule

    _, state = write_tiny_entry(zoo, "x.tiny")
    module = TTCModule(**entry_config("x.tiny")["model"])
    assert module.hparams["init_weights"] == "zoo:x.tiny" and module.hparams["num_frames"] == 2
    assert module.target_mean == TINY_MEAN  # from the weights: no target_mean in the config
    for key, value in module.net.state_dict().items():
        assert torch.equal(value, state[key]), key
    module.eval()
    net = ttczoo.zoo.load("x.tiny")
    clip = tiny_clip()
    with torch.no_grad():
        torch.testing.assert_close(module.net(clip), net(clip), rtol=0, atol=0)
    # An explicit target mean wins over the weights'.
    assert TTCModule(**entry_config("x.tiny")["model"], target_mean=1.5).target_mean == 1.5


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ({"num_frames": 3}, "head.layers.1.weight"),  # concat over frames: a wider head
        ({"head_args": {"hidden_features": 16}}, "head.layers.1.weight"),
        ({"fuser_args": {"reduced_channels": 8}}, "fuser.conv.weight"),
    ],
)
def test_an_override_the_weights_do_not_fit_is_named(zoo, override, key) -> None:
    from ttczoo.module import TTCModule

    write_tiny_entry(zoo, "x.tiny")
    config = {**entry_config("x.tiny")["model"], **override}
    with pytest.raises(
        ValueError, match=r"^zoo:x.tiny does not fit this TTCNet: shape mismatch: "
    ) as err:
        TTCModule(**config)
    assert f"'{key}': file " in str(err.value)


def test_an_override_without_weights_is_fine(zoo) -> None:
    from ttczoo.module import TTCModule

    _, state = write_tiny_entry(zoo, "x.tiny")
    config = entry_config("x.tiny")["model"]
    config["head_args"] = {**config["head_args"], "dropout": 0.25}  # dropout has no tensors
    module = TTCModule(**config)
    assert module.hparams["head_args"]["dropout"] == 0.25
    assert torch.equal(
        module.net.state_dict()["head.layers.1.weight"], state["head.layers.1.weight"]
    )
