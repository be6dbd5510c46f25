"""Zoo manifests: validation messages, round trip, format versions, the format-1 and format-2
migrations."""

from __future__ import annotations

import copy
import shutil
from pathlib import Path

import pytest
import torch
import yaml

import ttczoo.zoo
from tests.zoo.helpers import (
    FORMAT1_DIR,
    FORMAT1_NAME,
    FORMAT2_DIR,
    REPO_ZOO,
    TINY_ARCH,
    TINY_FRAMES,
    TINY_SIZE,
    current_manifest,
    format1_state,
    tiny_clip,
    tiny_net,
    write_safetensors_bytes,
)
from ttczoo.zoo import ZooError
from ttczoo.zoo.core import cached_file
from ttczoo.zoo.manifest import FORMAT_VERSION, migrate, read_manifest, validate, write_manifest
from ttczoo.zoo.store import sha256_file

FORMAT1_FILE = FORMAT1_DIR / f"{FORMAT1_NAME}.yaml"
FORMAT2_NAMES = sorted(p.stem for p in FORMAT2_DIR.glob("*.yaml"))
SOURCE = "zoo/x.tiny.yaml"
current = current_manifest


REQUIRED = [
    *(
        (k, "ttcnet")
        for k in ("name", "description", "kind", "model", "input", "file", "licence", "citation")
    ),
    *(
        (f"model.{k}", "ttcnet")
        for k in ("backbone", "fuser", "head", "num_frames", "target_mean", "parameters")
    ),
    ("model.backbone", "backbone"),
    ("model.parameters", "backbone"),
    ("model.parameters", "dronet"),
    *((f"input.{k}", "ttcnet") for k in ("image_size", "channels", "mean", "std")),
    ("file.sha256", "ttcnet"),
    ("file.format", "ttcnet"),
    *((f"metrics.{k}", "ttcnet") for k in ("benchmark", "split", "samples", "mae_s")),
]


def _drop(data: dict, dotted: str) -> None:
    *parents, leaf = dotted.split(".")
    for p in parents:
        data = data[p]
    del data[leaf]


@pytest.mark.parametrize(("field", "kind"), REQUIRED)
def test_missing_field_is_named_with_the_file(tmp_path, field, kind) -> None:
    data = current()
    data["kind"] = kind
    _drop(data, field)
    with pytest.raises(ZooError, match=rf"^manifest {SOURCE}: missing field '{field}'$"):
        validate(data, SOURCE)
    path = tmp_path / "x.tiny.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ZooError, match=rf"manifest {path}: missing field '{field}'"):
        read_manifest(path)


def test_a_null_field_counts_as_missing() -> None:
    data = current()
    data["licence"] = None
    with pytest.raises(ZooError, match="missing field 'licence'"):
        validate(data, SOURCE)


def test_file_needs_a_path_url_or_import() -> None:
    data = current()
    del data["file"]["path"]
    with pytest.raises(ZooError, match=r"missing field 'file.path' \(or 'file.url', or 'file.imp"):
        validate(data, SOURCE)
    for alternative in (
        {"url": "https://example.org/x.safetensors"},
        {"import": {"converter": "c"}},
    ):
        ok = copy.deepcopy(data)
        ok["file"].update(alternative)
        validate(ok, SOURCE)


def test_only_imported_entries_may_omit_the_hash() -> None:
    data = current()
    data["file"]["sha256"] = None
    with pytest.raises(ZooError, match="'file.sha256' is empty"):
        validate(data, SOURCE)
    del data["file"]["path"]
    data["file"]["import"] = {"converter": "nearcollision"}
    validate(data, SOURCE)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("sha256", "abc123", r"'file.sha256' must be a sha256 \(64 hex digits\), got 'abc123'"),
        ("sha256", "g" * 64, "'file.sha256' must be a sha256"),
        ("sha256", 12345, "'file.sha256' must be a sha256"),
        ("size", -1, "'file.size' must be a number of bytes, got -1"),
        ("size", "1 MB", "'file.size' must be a number of bytes, got '1 MB'"),
    ],
)
def test_malformed_file_fields(field, value, message) -> None:
    data = current()
    data["file"][field] = value
    with pytest.raises(ZooError, match=rf"^manifest {SOURCE}: {message}"):
        validate(data, SOURCE)
    data["file"].update(sha256="AB" * 32, size=0)  # upper-case hex and an empty file are fine
    validate(data, SOURCE)


@pytest.mark.parametrize(
    ("where", "value", "message"),
    [
        (("name",), "..", "'name' must be letters, digits"),
        (("name",), "a/b", "'name' must be letters, digits"),
        (("name",), ".hidden", "'name' must be letters, digits"),
        (("model", "parameters"), None, "'model.parameters' must be a count, got None"),
        (("model", "parameters"), "1e6", "'model.parameters' must be a count"),
        (("metrics", "mae_s"), "0.80", "'metrics.mae_s' must be a number, got '0.80'"),
        (("metrics", "samples"), 1.5, "'metrics.samples' must be a count"),
        (("metrics", "buckets"), {"0-1": {"mae_s": "x", "samples": 3}}, "'metrics.buckets.0-1'"),
    ],
)
def test_values_of_the_wrong_type_are_named(where, value, message) -> None:
    """Values that would crash the listing later are refused when the manifest is read."""
    data = current()
    data["metrics"] = {"benchmark": "b@1", "split": "test", "samples": 10, "mae_s": 0.5}
    section = data
    for key in where[:-1]:
        section = section[key]
    section[where[-1]] = value
    with pytest.raises(ZooError, match=rf"^manifest {SOURCE}: {message}"):
        validate(data, SOURCE)
    data = current()
    data["metrics"] = {"benchmark": "b@1", "split": "test", "samples": None, "mae_s": None}
    validate(data, SOURCE)  # unknown samples (format 1), a diverged run's null MAE: fine


def test_unknown_field() -> None:
    data = current()
    data["weights"] = "x.pt"
    data["zebra"] = 1
    with pytest.raises(
        ZooError, match=rf"^manifest {SOURCE}: unknown field\(s\) 'weights', 'zebra'"
    ):
        validate(data, SOURCE)


def test_bad_kind() -> None:
    data = current()
    data["kind"] = "gan"
    with pytest.raises(
        ZooError, match=r"'kind' must be one of ttcnet, backbone, dronet, got 'gan'"
    ):
        validate(data, SOURCE)


def test_the_image_size_is_a_backbone_argument_and_agrees_with_the_input() -> None:
    data = current()
    assert data["model"]["backbone_args"]["image_size"] == data["input"]["image_size"][0]
    data["model"]["backbone_args"]["image_size"] = 64
    with pytest.raises(
        ZooError,
        match=rf"^manifest {SOURCE}: 'model.backbone_args.image_size' is 64 but "
        r"'input.image_size' says 32$",
    ):
        validate(data, SOURCE)
    data["input"]["image_size"] = 64  # a square side said once is as good as [H, W]
    validate(data, SOURCE)
    del data["model"]["backbone_args"]["image_size"]  # a backbone of one fixed size need not
    validate(data, SOURCE)


def test_backbone_args_must_be_a_mapping() -> None:
    data = current()
    data["model"]["backbone_args"] = ["in_channels", 3]
    with pytest.raises(ZooError, match=r"'model.backbone_args' must be a mapping, got \["):
        validate(data, SOURCE)


@pytest.mark.parametrize("fmt", ["pt", "pickle", "ckpt"])
def test_non_safetensors_format_refused(fmt) -> None:
    data = current()
    data["file"]["format"] = fmt
    with pytest.raises(ZooError, match=rf"'file.format' must be safetensors, got '{fmt}'"):
        validate(data, SOURCE)


@pytest.mark.parametrize("section", ["model", "input", "file", "metrics"])
def test_sections_must_be_mappings(section) -> None:
    data = current()
    data[section] = ["not", "a", "mapping"]
    with pytest.raises(ZooError, match=rf"field '{section}' must be a mapping"):
        validate(data, SOURCE)


def test_not_a_mapping(tmp_path) -> None:
    with pytest.raises(ZooError, match="expected a mapping of fields, got list"):
        validate([1, 2], SOURCE)
    path = tmp_path / "x.tiny.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(ZooError, match=f"manifest {path}: expected a mapping"):
        read_manifest(path)
    path.write_text("name: [unclosed\n")
    with pytest.raises(ZooError, match=f"manifest {path}: not valid YAML"):
        read_manifest(path)


def test_round_trip(tmp_path) -> None:
    data = current()
    path = write_manifest(data, tmp_path / "sub" / "x.tiny.yaml")
    manifest = read_manifest(path)
    assert manifest.data == data
    assert manifest.source == path and manifest.migrated_from is None
    assert (
        manifest.name == "x.tiny" and manifest.image_size == (32, 32) and manifest.num_frames == 2
    )
    assert list(yaml.safe_load(path.read_text()))[0] == "format_version"
    assert not list(path.parent.glob("*.tmp"))
    # Writing again from the Manifest gives the same file.
    before = path.read_text()
    write_manifest(manifest, path)
    assert path.read_text() == before


def test_write_refuses_an_invalid_manifest(tmp_path) -> None:
    data = current()
    del data["citation"]
    with pytest.raises(ZooError, match="missing field 'citation'"):
        write_manifest(data, tmp_path / "x.tiny.yaml")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("version", [FORMAT_VERSION + 1, 99])
def test_newer_format_refused(tmp_path, version) -> None:
    data = current()
    data["format_version"] = version
    path = tmp_path / "x.tiny.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ZooError, match=rf"format_version {version} is newer .* upgrade ttczoo"):
        read_manifest(path)


@pytest.mark.parametrize("version", [0, -1, "two", 1.5, True])
def test_bad_format_version(version) -> None:
    data = current()
    data["format_version"] = version
    with pytest.raises(ZooError, match="'format_version' must be a positive integer"):
        migrate(data, SOURCE)


def test_a_name_with_a_yml_ending_round_trips(tmp_path) -> None:
    data = current()
    data["name"] = "resnet8.yml"
    path = write_manifest(data, tmp_path / "resnet8.yml.yaml")
    assert read_manifest(path).name == "resnet8.yml"


@pytest.mark.parametrize("damage", ["folder", "latin-1", "format1-type", "format1-arch"])
def test_unreadable_manifests_are_zoo_errors(tmp_path, damage) -> None:
    path = tmp_path / f"{FORMAT1_NAME}.yaml"
    text = (FORMAT1_DIR / f"{FORMAT1_NAME}.yaml").read_text()
    if damage == "folder":
        path.mkdir()
    elif damage == "latin-1":
        path.write_bytes(text.replace("Format-1", "Format-1 caf\xe9").encode("latin-1"))
    elif damage == "format1-type":
        path.write_text(text.replace("image_size: 32", "image_size: [32, 32]"))
    else:
        path.write_text(text.replace("reduced_channels: 4", "reduced_channels: -4"))
    with pytest.raises(ZooError, match=rf"manifest {path}"):
        read_manifest(path)


def test_name_must_match_file_name(tmp_path) -> None:
    path = tmp_path / "other.tiny.yaml"
    path.write_text(yaml.safe_dump(current()))
    with pytest.raises(ZooError, match=r"name 'x.tiny' differs from its file name"):
        read_manifest(path)


# --- format 1 ------------------------------------------------------------------------------


def test_format1_fixture_is_format1() -> None:
    raw = yaml.safe_load(FORMAT1_FILE.read_text())
    assert raw.get("format_version", 1) == 1
    for flat in ("backbone", "num_frames", "image_size", "sha256", "mae_s"):
        assert flat in raw
    assert isinstance(raw["file"], str)
    with pytest.raises(ZooError):  # not readable as the current format
        validate(raw, FORMAT1_FILE)


@pytest.fixture
def format1_zoo(monkeypatch) -> Path:
    """The fixture folder as the zoo, with the fixture's weights in the cache."""
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(FORMAT1_DIR))
    manifest = ttczoo.zoo.info(FORMAT1_NAME)
    return write_safetensors_bytes(format1_state(), cached_file(manifest))


def test_format1_weights_match_the_fixture_hash(tmp_path) -> None:
    path = write_safetensors_bytes(format1_state(), tmp_path / "w.safetensors")
    assert sha256_file(path) == yaml.safe_load(FORMAT1_FILE.read_text())["sha256"]


def test_format1_migrates_to_the_current_format() -> None:
    manifest = read_manifest(FORMAT1_FILE)
    assert manifest.migrated_from == 1
    data = manifest.data
    assert data["format_version"] == FORMAT_VERSION and list(data)[0] == "format_version"
    validate(data, FORMAT1_FILE)
    assert manifest.kind == "ttcnet" and manifest.name == FORMAT1_NAME
    assert {k: data["model"][k] for k in TINY_ARCH} == TINY_ARCH
    assert manifest.num_frames == TINY_FRAMES and manifest.image_size == (TINY_SIZE, TINY_SIZE)
    assert data["model"]["target_mean"] == 2.5
    assert data["file"] == {
        "path": f"{FORMAT1_NAME}.safetensors",
        "sha256": yaml.safe_load(FORMAT1_FILE.read_text())["sha256"],
        "size": None,
        "format": "safetensors",
    }
    assert data["metrics"]["mae_s"] == 1.234 and data["metrics"]["split"] == "test"
    assert data["licence"] == "MIT" and data["citation"] == "ttczoo tests"
    # What format 1 did not record comes from the architecture itself.
    net = tiny_net()
    assert data["model"]["parameters"] == sum(p.numel() for p in net.parameters())
    spec = net.input_spec
    assert tuple(data["input"]["image_size"]) == spec.image_size
    assert data["input"]["channels"] == spec.channels
    assert tuple(data["input"]["mean"]) == spec.mean and tuple(data["input"]["std"]) == spec.std


def test_format1_with_explicit_version_reads_the_same(tmp_path) -> None:
    path = tmp_path / FORMAT1_FILE.name
    path.write_text("format_version: 1\n" + FORMAT1_FILE.read_text())
    assert read_manifest(path).data == read_manifest(FORMAT1_FILE).data


def test_format1_missing_field_named(tmp_path) -> None:
    raw = yaml.safe_load(FORMAT1_FILE.read_text())
    del raw["sha256"]
    with pytest.raises(ZooError, match=r"\(format 1\): missing field 'sha256'"):
        migrate(raw, FORMAT1_FILE)


def test_current_manifest_without_version_says_so(tmp_path) -> None:
    data = current()
    del data["format_version"]
    path = tmp_path / "x.tiny.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(
        ZooError, match=rf"no format_version, so it was read as format 1.*version: {FORMAT_VERSION}"
    ):
        read_manifest(path)


def test_format1_url_file() -> None:
    raw = yaml.safe_load(FORMAT1_FILE.read_text())
    raw["file"] = "https://example.org/models/w.safetensors"
    data, version = migrate(raw, FORMAT1_FILE)
    assert version == 1 and data["file"]["url"] == raw["file"] and "path" not in data["file"]


def test_format1_entry_loads(format1_zoo) -> None:
    assert FORMAT1_NAME in ttczoo.zoo.list()
    net = ttczoo.zoo.load(FORMAT1_NAME)
    assert not net.training and net.zoo_manifest.migrated_from == 1
    assert float(net.target_mean) == 2.5
    reference = tiny_net(seed=123)
    reference.load_state_dict(format1_state())
    clip = tiny_clip()
    with torch.no_grad():
        expected = reference.seconds(reference(clip))
        got = net.seconds(net(clip))
        fresh = tiny_net(seed=123)
        assert not torch.allclose(fresh.seconds(fresh(clip)), expected)  # weights matter
    torch.testing.assert_close(got, expected, rtol=0, atol=0)
    for key, value in format1_state().items():
        assert torch.equal(net.state_dict()[key], value), key


def test_format1_wrong_weights_are_refused(tmp_path, monkeypatch) -> None:
    """The fixture's hash is checked: other weights in the cache are rejected and deleted."""
    zoo = tmp_path / "zoo"
    shutil.copytree(FORMAT1_DIR, zoo)
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(zoo))
    state = format1_state()
    state["target_mean"] = torch.tensor(3.0)
    target = write_safetensors_bytes(state, cached_file(ttczoo.zoo.info(FORMAT1_NAME)))
    with pytest.raises(ZooError, match="expected sha256 157a5b01"):
        ttczoo.zoo.load(FORMAT1_NAME)
    assert not target.exists()


# --- format 2 ------------------------------------------------------------------------------
#
# tests/zoo/fixtures/format2 holds the shipped manifests as they were in format 2, when the image
# size was said in `input` only; format 3 also gives it to the backbone (`backbone_args`).


@pytest.mark.parametrize("name", FORMAT2_NAMES)
def test_format2_migrates_to_the_shipped_format3_manifest(name) -> None:
    raw = yaml.safe_load((FORMAT2_DIR / f"{name}.yaml").read_text())
    assert raw["format_version"] == 2
    assert "image_size" not in (raw["model"].get("backbone_args") or {})
    old = read_manifest(FORMAT2_DIR / f"{name}.yaml")
    assert old.migrated_from == 2
    shipped = read_manifest(REPO_ZOO / f"{name}.yaml")
    assert shipped.migrated_from is None
    # What `zoo calibrate` added since (format 3 still): the fitted values and their figures.
    later = copy.deepcopy(shipped.data)
    for key in ("calibrated_level", "event_threshold"):
        later["model"].pop(key, None)
    for key in ("coverage90_calibrated", "concordance", "detection"):
        later.get("metrics", {}).pop(key, None)
    assert old.data == later
    assert list(old.data)[0] == "format_version"
    assert old.model["backbone_args"]["image_size"] == old.input["image_size"][0]


def test_format2_migration_keeps_the_other_backbone_args_and_an_int_size() -> None:
    data = current()
    data["format_version"] = 2
    data["input"]["image_size"] = 48  # a square side, not [H, W]
    data["model"]["backbone_args"] = {"in_channels": 3}
    migrated, version = migrate(data, SOURCE)
    assert version == 2 and migrated["format_version"] == FORMAT_VERSION
    assert migrated["model"]["backbone_args"] == {"in_channels": 3, "image_size": 48}
    assert data["model"]["backbone_args"] == {"in_channels": 3}  # the input is not changed
    for missing in (None, "absent"):
        if missing is None:
            data["model"]["backbone_args"] = None
        else:
            del data["model"]["backbone_args"]
        assert migrate(data, SOURCE)[0]["model"]["backbone_args"] == {"image_size": 48}


def test_format2_entry_loads_as_the_shipped_one(tmp_path, monkeypatch) -> None:
    """A format-2 manifest beside its file loads the same net as the shipped format-3 entry."""
    name = "resnet8_concat6.synth"
    zoo = tmp_path / "zoo"
    zoo.mkdir()
    shutil.copy2(FORMAT2_DIR / f"{name}.yaml", zoo)
    shutil.copy2(REPO_ZOO / f"{name}.safetensors", zoo)
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(zoo))
    net = ttczoo.zoo.load(name)
    assert net.zoo_manifest.migrated_from == 2 and net.input_spec.image_size == (64, 64)
    monkeypatch.delenv("TTCZOO_ZOO_DIR")
    shipped = ttczoo.zoo.load(name).state_dict()
    assert net.state_dict().keys() == shipped.keys()
    assert all(torch.equal(v, shipped[k]) for k, v in net.state_dict().items())
