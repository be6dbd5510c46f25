"""ttczoo.zoo by name: the repo's entries, loading, verification, refusals, downloads, the CLI."""

from __future__ import annotations

import functools
import pickle
import shutil
from pathlib import Path

import pytest
import torch
import yaml

import ttczoo.zoo
from tests.zoo.helpers import (
    REPO_ZOO,
    TINY_ARCH,
    tiny_clip,
    tiny_net,
    write_tiny_entry,
)
from ttczoo.models.spec import _GRAY_WEIGHTS
from ttczoo.registry import BACKBONES
from ttczoo.zoo import ZooError
from ttczoo.zoo.cli import main
from ttczoo.zoo.core import (
    _fit,
    build_model,
    cached_file,
    entry_file,
    load_state,
    zoo_architecture,
)
from ttczoo.zoo.manifest import read_manifest, validate, write_manifest
from ttczoo.zoo.publish import save_safetensors
from ttczoo.zoo.store import sha256_file

REPO_MANIFESTS = {p.stem: read_manifest(p) for p in sorted(REPO_ZOO.glob("*.yaml"))}
SHIPPED = [
    name
    for name, m in REPO_MANIFESTS.items()
    if m.file.get("path") and (REPO_ZOO / m.file["path"]).is_file()
]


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
def built(name: str):
    return build_model(REPO_MANIFESTS[name])


def _spec(model):
    """A TTCNet's or backbone's input spec; DroNet's is its backbone's."""
    return model.input_spec if hasattr(model, "input_spec") else model.backbone.input_spec


# --- the repo's entries ---------------------------------------------------------------------


def test_repo_zoo_is_listed() -> None:
    assert ttczoo.zoo.zoo_dirs() == [REPO_ZOO]
    assert ttczoo.zoo.list() == sorted(REPO_MANIFESTS)
    assert {"dronet", "msvgg16_concat6.nearcollision", "vgg16_voc.nearcollision"} <= set(
        REPO_MANIFESTS
    )
    assert "dronet" in SHIPPED


@pytest.mark.parametrize("name", ttczoo.zoo.list())
def test_repo_manifest_is_valid_and_current(name) -> None:
    manifest = ttczoo.zoo.info(name)
    assert manifest.source == REPO_ZOO / f"{name}.yaml"
    assert manifest.migrated_from is None
    validate(manifest.data, manifest.source)
    assert (manifest.file.get("path") is not None) or manifest.needs_import or manifest.file["url"]


@pytest.mark.parametrize("name", ttczoo.zoo.list())
def test_repo_manifest_matches_its_architecture(name) -> None:
    manifest, model = REPO_MANIFESTS[name], built(name)
    assert manifest.model["parameters"] == sum(p.numel() for p in model.parameters())
    spec = _spec(model)
    inp = manifest.input
    assert tuple(inp["image_size"]) == spec.image_size
    assert inp["channels"] == spec.channels
    assert inp["channel_order"] == ("rgb" if spec.channels == 3 else "gray")
    assert tuple(inp["mean"]) == pytest.approx(spec.mean, abs=1e-6)
    assert tuple(inp["std"]) == pytest.approx(spec.std, abs=1e-6)
    if manifest.kind == "ttcnet":
        assert model.num_frames == manifest.num_frames
        assert float(model.target_mean) == pytest.approx(manifest.model["target_mean"])


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_entry_loads_and_runs(name) -> None:
    manifest = REPO_MANIFESTS[name]
    model = ttczoo.zoo.load(name)
    assert model.zoo_manifest.name == name
    assert not model.training and not any(m.training for m in model.modules())
    h, w = manifest.image_size
    with torch.no_grad():
        if manifest.kind == "ttcnet":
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
    from ttczoo.models import create_model

    net = create_model(
        "resnet8",
        num_frames=2,
        image_size=64,
        backbone_args={"in_channels": 1, "pretrained": "zoo:dronet"},
    )
    assert torch.equal(net.backbone.block3.conv2.weight, dronet["block3.conv2.weight"])


def test_unknown_name_lists_close_matches(capsys) -> None:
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
    with pytest.raises(
        SystemExit, match=r"error: unknown zoo entry 'dronett'; did you mean dronet"
    ):
        main(["show", "dronett"])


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
    monkeypatch.setenv("TTCZOO_ZOO_DIR", f"{a}{__import__('os').pathsep}{b}")
    assert ttczoo.zoo.list() == ["x.tiny", "y.tiny"]
    assert ttczoo.zoo.info("x.tiny").source == a / "x.tiny.yaml"
    assert ttczoo.zoo.manifests()["x.tiny"].source == a / "x.tiny.yaml"


def test_a_broken_manifest_is_skipped_by_name_not_fatal(tmp_path, monkeypatch, capsys) -> None:
    write_tiny_entry(tmp_path, "x.tiny", seed=1)
    (tmp_path / "y.broken.yaml").write_text("name: y.broken\n")
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(tmp_path))
    with pytest.warns(UserWarning, match=r"y\.broken\.yaml.*missing field"):
        assert ttczoo.zoo.list() == ["x.tiny"]
    with pytest.raises(ZooError, match=r"y\.broken\.yaml.*missing field"):
        ttczoo.zoo.manifests(strict=True)
    main(["list"])  # lists the rest, one line on stderr
    out, err = capsys.readouterr()
    assert "x.tiny" in out and "y.broken" not in out
    assert err.strip().startswith("warning: skipped manifest") and "y.broken.yaml" in err
    skipped = []
    assert list(ttczoo.zoo.manifests(skipped=skipped)) == ["x.tiny"] and len(skipped) == 1
    with pytest.raises(SystemExit, match=r"y\.broken\.yaml"):  # verify and table are strict
        main(["verify"])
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
    root = Path(__file__).resolve().parents[2]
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
    monkeypatch.setenv("TTCZOO_ZOO_DIR", f"{a}{__import__('os').pathsep}{b}")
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


def test_show_and_add_print_a_null_metric_as_a_dash(zoo, capsys) -> None:
    metrics = {"benchmark": "b@1", "split": "test", "samples": 4, "mae_s": None, "std_s": None}
    metrics["buckets"] = {"0-1": {"mae_s": None, "samples": 4}}
    write_tiny_entry(zoo, "x.tiny", metrics=metrics)
    main(["show", "x.tiny"])
    assert capsys.readouterr().out.rstrip().splitlines()[-1].split() == ["all", "4", "-"]


def test_a_broken_import_record_is_reported_not_said_deleted(zoo, capsys) -> None:
    shutil.copy2(REPO_ZOO / "vgg16_voc.nearcollision.yaml", zoo)
    manifest = ttczoo.zoo.info("vgg16_voc.nearcollision")
    target = cached_file(manifest)
    target.parent.mkdir(parents=True)
    target.write_bytes(b"x" * 16)
    record = target.parent / "imported.json"
    for content, message in (
        ('{"sha256": "abc"}', "unreadable"),
        ('{"sha256": "abc", "size": 16}', r"imported.json is unreadable .*'abc'"),
    ):
        record.write_text(content)
        (row,) = [r for r in ttczoo.zoo.verify() if r[0] == "vgg16_voc.nearcollision"]
        assert row[2].startswith("BAD: ") and target.exists(), row
        with pytest.raises(ZooError, match=message):
            ttczoo.zoo.entry_file("vgg16_voc.nearcollision")


def test_list_into_a_closed_pipe_is_quiet(tmp_path) -> None:
    import subprocess
    import sys

    code = "from ttczoo.zoo.cli import main; main(['list'])"
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    proc.stdout.close()  # the reader is gone before the table is written (`zoo list | head -0`)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0, err
    assert "BrokenPipe" not in err and "Traceback" not in err, err


# --- hashes ---------------------------------------------------------------------------------


def _flip_byte(path: Path, offset: int = -100) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


def test_shipped_file_hash_mismatch_is_reported_not_deleted(repo_copy) -> None:
    shipped = repo_copy / "dronet.safetensors"
    expected = REPO_MANIFESTS["dronet"].file["sha256"]
    _flip_byte(shipped)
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
    _flip_byte(cached)
    bad = sha256_file(cached)
    # Without downloads the bad copy is an error, and deleted.
    with pytest.raises(ZooError) as err:
        ttczoo.zoo.entry_file("x.tiny", download=False)
    assert f"expected sha256 {data['file']['sha256']}, found {bad}" in str(err.value)
    assert not cached.exists()
    shutil.copy2(source, cached)
    _flip_byte(cached)
    net = ttczoo.zoo.load("x.tiny")  # the bad copy is replaced from the entry's URL at once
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
    with pytest.raises(ZooError, match=r"is a pickled file \(torch.save\), not safetensors"):
        ttczoo.zoo.load("x.tiny")


def test_garbage_file_is_not_safetensors(zoo, monkeypatch) -> None:
    data, _ = write_tiny_entry(zoo, "x.tiny")
    weights = zoo / "x.tiny.safetensors"
    weights.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00not json at all!")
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
    loaded, metadata = load_state(path, "x.tiny")
    assert torch.equal(loaded["w"], state["w"]) and metadata["pad"].startswith("x")


def _entry_with_state(zoo: Path, state: dict) -> None:
    data, _ = write_tiny_entry(zoo, "x.tiny")
    sha, size = save_safetensors(state, zoo / "x.tiny.safetensors")
    data["file"].update(sha256=sha, size=size)
    write_manifest(data, zoo / "x.tiny.yaml")


def test_tensors_of_the_wrong_shape_are_named(zoo) -> None:
    state = tiny_net().state_dict()
    state["head.layers.1.weight"] = torch.zeros(9, state["head.layers.1.weight"].shape[1])
    _entry_with_state(zoo, state)
    with pytest.raises(ZooError) as err:
        ttczoo.zoo.load("x.tiny")
    message = str(err.value)
    assert "does not fit the manifest's architecture" in message
    assert "resnet8 + concat + regression, 2 frames" in message
    width = state["head.layers.1.weight"].shape[1]
    assert f"head.layers.1.weight: architecture (8, {width}), file (9, {width})" in message


def test_missing_and_extra_keys_are_named(zoo) -> None:
    state = tiny_net().state_dict()
    del state["backbone.conv1.weight"]
    state["extra.weight"] = torch.zeros(2)
    _entry_with_state(zoo, state)
    with pytest.raises(ZooError) as err:
        ttczoo.zoo.load("x.tiny")
    message = str(err.value)
    assert "missing in the file: backbone.conv1.weight" in message
    assert "not in the architecture: extra.weight" in message
    assert "(and more)" not in message


def test_long_key_lists_are_cut_and_say_so(tmp_path) -> None:
    manifest = read_manifest(REPO_ZOO / "dronet.yaml")
    model = build_model(manifest)
    state = model.state_dict()
    keys = sorted(state)
    for key in keys[:9]:  # nine missing, one unexpected: the missing list is cut at eight
        del state[key]
    state["extra.weight"] = torch.zeros(1)
    with pytest.raises(ZooError) as err:
        _fit(model, state, manifest, tmp_path / "w.safetensors")
    message = str(err.value)
    assert keys[7] in message and keys[8] not in message
    assert message.endswith("(and more)")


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
    with pytest.raises(SystemExit, match="TTCZOO_OFFLINE"):
        main(["get", "x.tiny", "--no-progress"])


# --- verify ---------------------------------------------------------------------------------


def test_verify_statuses(repo_copy, tmp_path) -> None:
    write_tiny_entry(repo_copy, "a.ok", url_source=tmp_path / "src" / "a.safetensors")
    write_tiny_entry(repo_copy, "b.bad", url_source=tmp_path / "src" / "b.safetensors")
    write_tiny_entry(repo_copy, "c.missing", url_source=tmp_path / "src" / "c.safetensors")
    ttczoo.zoo.get("a.ok", progress=False)
    bad = ttczoo.zoo.get("b.bad", progress=False)
    _flip_byte(bad)
    _flip_byte(repo_copy / "dronet.safetensors")
    rows = {name: (path, status) for name, path, status in ttczoo.zoo.verify()}
    assert sorted(rows) == ttczoo.zoo.list()
    assert rows["a.ok"] == (cached_file(ttczoo.zoo.info("a.ok")), "ok")
    assert rows["b.bad"][1].startswith("deleted: ") and "expected sha256" in rows["b.bad"][1]
    assert not bad.exists()
    assert rows["c.missing"] == (None, "missing")
    assert rows["dronet"][0] == repo_copy / "dronet.safetensors"
    assert rows["dronet"][1].startswith("BAD: ") and (repo_copy / "dronet.safetensors").is_file()
    assert rows["msvgg16_concat6.nearcollision"] == (None, "missing")
    with pytest.raises(SystemExit, match="^1 file"):
        main(["verify"])  # b.bad is gone now (missing); the shipped dronet is still bad


def test_verify_all_ok_prints_every_entry(capsys) -> None:
    main(["verify"])
    out = capsys.readouterr().out.splitlines()
    assert len(out) == len(ttczoo.zoo.list())
    dronet = next(line for line in out if line.startswith("dronet "))
    assert " ok " in dronet and str(REPO_ZOO / "dronet.safetensors") in dronet
    assert any(line.startswith("vgg16_voc.nearcollision ") and "missing" in line for line in out)


# --- a whole TTCNet from the zoo in a TTCModule ---------------------------------------------


def _given(**overrides):
    from ttczoo.module import _DEFAULTS

    keys = ("backbone", "backbone_args", "fuser", "fuser_args", "head", "head_args")
    given = {k: _DEFAULTS.get(k) for k in (*keys, "num_frames", "image_size", "horizon_s")}
    given.update(overrides)
    return given, _DEFAULTS


def test_zoo_architecture_takes_the_entrys(zoo) -> None:
    write_tiny_entry(zoo, "x.tiny")
    given, defaults = _given()
    manifest, arch = zoo_architecture("x.tiny", given, defaults)
    assert manifest.name == "x.tiny"
    assert {k: arch[k] for k in TINY_ARCH} == TINY_ARCH
    assert arch["num_frames"] == 2 and arch["image_size"] == 32 and arch["target_mean"] == 2.5
    # Giving the entry's own values is no conflict.
    given, defaults = _given(num_frames=2, backbone_args={"in_channels": 3}, image_size=32)
    assert zoo_architecture("x.tiny", given, defaults)[1] == arch


@pytest.mark.parametrize(
    ("key", "value", "entry"),
    [
        ("backbone", "vgg16", "'resnet8'"),
        ("num_frames", 5, "2"),
        ("image_size", 64, "32"),
        ("fuser_args", {"reduced_channels": 8}, "{'reduced_channels': 4}"),
        ("horizon_s", 4.0, "6.0"),
    ],
)
def test_zoo_architecture_conflicts_are_named(zoo, key, value, entry) -> None:
    write_tiny_entry(zoo, "x.tiny")
    given, defaults = _given(**{key: value})
    with pytest.raises(ValueError, match="conflicts with zoo entry") as err:
        zoo_architecture("x.tiny", given, defaults)
    assert f"model.{key}={value!r}" in str(err.value)
    assert f"({key}={entry})" in str(err.value)


@pytest.mark.parametrize("name", ["dronet", "vgg16_voc.nearcollision"])
def test_zoo_architecture_needs_a_ttcnet(name) -> None:
    given, defaults = _given()
    with pytest.raises(ZooError, match=rf"not a whole TTCNet.*pretrained: zoo:{name}"):
        zoo_architecture(name, given, defaults)


def test_ttcmodule_from_zoo(zoo) -> None:
    from ttczoo.module import TTCModule

    _, state = write_tiny_entry(zoo, "x.tiny")
    module = TTCModule.from_zoo("x.tiny")
    assert module.zoo_origin == "x.tiny" and module.hparams["zoo"] is None
    assert module.hparams["num_frames"] == 2 and module.target_mean == 2.5
    for key, value in state.items():
        assert torch.equal(module.net.state_dict()[key], value), key
    with pytest.raises(ValueError, match="model.num_frames=3 conflicts"):
        TTCModule(zoo="x.tiny", num_frames=3)


# --- CLI ------------------------------------------------------------------------------------


def test_cli_list(capsys) -> None:
    main(["list"])
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:3] == ["entry", "kind", "frames"]
    rows = {line.split()[0]: line for line in out[2:]}
    assert sorted(rows) == ttczoo.zoo.list()
    assert "shipped" in rows["dronet"] and "320,930" in rows["dronet"]
    assert "import" in rows["msvgg16_concat6.nearcollision"]
    assert " 6 " in rows["msvgg16_concat6.nearcollision"]


def test_cli_show(capsys) -> None:
    main(["show", "dronet"])
    out = capsys.readouterr().out
    assert out.startswith(f"# {REPO_ZOO / 'dronet.yaml'}\n")
    assert yaml.safe_load(out.split("\nfile: ")[0]) == REPO_MANIFESTS["dronet"].data
    assert f"file: {REPO_ZOO / 'dronet.safetensors'} (sha256 verified)" in out


def test_cli_show_metrics_buckets(zoo, capsys) -> None:
    metrics = {
        "benchmark": "ttc-synth",
        "split": "test",
        "samples": 40,
        "mae_s": 0.75,
        "buckets": {"0-1": {"mae_s": 0.5, "samples": 30}, "1-2": {"mae_s": None, "samples": 0}},
    }
    write_tiny_entry(zoo, "x.tiny", metrics=metrics)
    main(["show", "x.tiny"])
    out = capsys.readouterr().out
    assert "test MAE by horizon bucket (ttc-synth, 40 windows)" in out
    lines = out.splitlines()
    assert lines[-3].split() == ["0-1", "30", "0.500"]
    assert lines[-2].split() == ["1-2", "0", "-"]
    assert lines[-1].split() == ["all", "40", "0.750"]


def test_cli_show_import_entry_says_how(capsys) -> None:
    main(["show", "vgg16_voc.nearcollision"])
    out = capsys.readouterr().out
    assert "file: not available locally" in out and "zoo import nearcollision" in out


def test_cli_get(capsys) -> None:
    main(["get", "dronet", "--no-progress"])
    out = capsys.readouterr().out
    assert out.strip() == f"dronet: {REPO_ZOO / 'dronet.safetensors'} (sha256 verified)"


def test_cli_unknown_name() -> None:
    for argv in (["get", "dronet2"], ["show", "dronet2"]):
        with pytest.raises(SystemExit, match=r"^error: unknown zoo entry 'dronet2'; did you mean"):
            main(argv)


def test_python_m_ttczoo_zoo(capsys) -> None:
    from ttczoo.cli import main as ttczoo_main

    ttczoo_main(["zoo", "get", "dronet", "--no-progress"])
    assert "dronet.safetensors (sha256 verified)" in capsys.readouterr().out
