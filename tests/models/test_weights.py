"""The shared weights loader: references, file formats, layouts, and what its messages say."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from tests.models.helpers import assert_payload_runs, full_disk, malicious_file, write_keras_h5
from ttczoo.models.weights import (
    WEIGHT_SOURCES,
    LoadReport,
    UnsafeFileError,
    WeightLayout,
    check_state,
    load_weights,
    read_weights,
    resolve_weights,
    unwrap_state_dict,
    write_weights,
)

STATE = {"a.weight": torch.arange(3.0), "b.bias": torch.ones(2)}


def small_module() -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(nn.Linear(2, 3), nn.BatchNorm1d(3))


def saved(tmp_path: Path, name: str, obj: object) -> Path:
    path = tmp_path / name
    if name.endswith(".safetensors"):
        from safetensors.torch import save_file

        save_file(obj, str(path))
    else:
        torch.save(obj, path)
    return path


# --- resolve_weights -------------------------------------------------------------------------


def test_resolve_weights_of_a_path_and_of_a_zoo_name(tmp_path: Path) -> None:
    import ttczoo.zoo  # registers the zoo: scheme

    path = saved(tmp_path, "w.pt", STATE)
    assert resolve_weights(path) == path and resolve_weights(str(path)) == path
    assert "zoo" in WEIGHT_SOURCES
    assert resolve_weights("zoo:dronet") == ttczoo.zoo.entry_file("dronet")


def test_resolve_weights_dispatches_on_the_scheme(monkeypatch, tmp_path: Path) -> None:
    path = saved(tmp_path, "w.pt", STATE)
    calls = []

    def source(rest: str) -> str:
        calls.append(rest)
        return str(path)

    monkeypatch.setitem(WEIGHT_SOURCES._entries, "mem", source)
    monkeypatch.setitem(WEIGHT_SOURCES._entries, "c", source)
    assert resolve_weights("mem:some/name") == path and calls == ["some/name"]
    # One letter before the colon is a Windows drive, not a scheme.
    with pytest.raises(FileNotFoundError, match="weights not found: c:/nowhere.pt"):
        resolve_weights("c:/nowhere.pt")
    assert calls == ["some/name"]


def test_resolve_weights_of_an_unknown_scheme_lists_the_known_ones(tmp_path: Path) -> None:
    import ttczoo.zoo  # noqa: F401 - registers the zoo: scheme

    with pytest.raises(
        FileNotFoundError, match=r"^weights not found: nope:x \(a local file, or zoo:NAME\)$"
    ):
        resolve_weights("nope:x")
    with pytest.raises(FileNotFoundError, match="weights not found: .*absent.pt"):
        resolve_weights(tmp_path / "absent.pt")


# --- read_weights ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "content"),
    [
        ("w.safetensors", STATE),
        ("w.pt", STATE),
        ("ckpt.pth", {"epoch": 3, "state_dict": STATE}),  # Lightning, timm's train.py
        ("model.bin", {"model": STATE, "optimizer": {"lr": 0.1}}),
        ("nested.pt", {"state_dict": {"model": STATE}}),
        ("dp.bin", {f"module.{k}": v for k, v in STATE.items()}),  # nn.DataParallel
    ],
)
def test_read_weights_formats(tmp_path: Path, name: str, content: dict) -> None:
    loaded = read_weights(saved(tmp_path, name, content), what="Net")
    assert list(loaded) == list(STATE)
    for key, value in STATE.items():
        torch.testing.assert_close(loaded[key], value)


def test_read_weights_refuses_a_pickle_named_safetensors(tmp_path: Path) -> None:
    path = tmp_path / "w.safetensors"
    torch.save(STATE, path)  # a zip-format pickle
    message = r"w.safetensors is named .safetensors but is not a safetensors file .*not unpickled"
    with pytest.raises(ValueError, match=message):
        read_weights(path)
    torch.save(STATE, path, _use_new_zipfile_serialization=False)  # the legacy pickle format
    with pytest.raises(ValueError, match="it is not unpickled"):
        read_weights(path)
    path.write_bytes(b"not a weights file at all")
    with pytest.raises(ValueError, match="w.safetensors is named .safetensors but is not"):
        read_weights(path)


@pytest.mark.parametrize("zipfile", [True, False], ids=["zip", "legacy"])
def test_a_pickle_that_would_run_code_is_refused_and_nothing_runs(tmp_path, zipfile) -> None:
    assert_payload_runs(tmp_path)
    marker = tmp_path / "ran.marker"
    evil = malicious_file(tmp_path / "evil.pt", marker, zipfile=zipfile)
    message = r"evil.pt: refused: it holds a Python object \(exec\) that would run code if it"
    with pytest.raises(UnsafeFileError, match=message):
        read_weights(evil)
    with pytest.raises(UnsafeFileError, match=message):
        load_weights(small_module(), evil)  # as pretrained= and init_weights read files
    assert not marker.exists()


def test_write_weights_leaves_no_half_file_on_a_full_disk(tmp_path, monkeypatch) -> None:
    import errno

    import safetensors.torch

    path = write_weights(STATE, tmp_path / "w.safetensors")
    good = path.read_bytes()

    monkeypatch.setattr(safetensors.torch, "save_file", full_disk)
    with pytest.raises(OSError, match=r"writing weights .*w.safetensors failed: No space left on "
                       r"device; the previous file is unchanged") as err:  # fmt: skip
        write_weights({"a.weight": torch.zeros(3)}, path)
    assert err.value.errno == errno.ENOSPC
    assert path.read_bytes() == good and sorted(tmp_path.iterdir()) == [path]  # no temp file
    with pytest.raises(OSError, match="new.safetensors failed: .*; nothing was written"):
        write_weights(STATE, tmp_path / "new.safetensors")
    assert sorted(tmp_path.iterdir()) == [path]
    pt = write_weights(STATE, tmp_path / "w.pt")  # any other suffix: a torch state dict
    assert read_weights(pt).keys() == STATE.keys() and pt.read_bytes()[:2] == b"PK"


def test_read_weights_goes_by_the_content_not_the_name(tmp_path: Path) -> None:
    """A download's URL may have no suffix: safetensors and HDF5 are told by their first bytes."""
    from safetensors.torch import save_file

    from ttczoo.models.weights import weights_format

    save_file(STATE, str(tmp_path / "content"))
    write_keras_h5(tmp_path / "keras", {"dense_1": {"bias": np.zeros(2)}})
    torch.save(STATE, tmp_path / "pickle")
    formats = {name: weights_format(tmp_path / name) for name in ("content", "keras", "pickle")}
    assert formats == {"content": "safetensors", "keras": "hdf5", "pickle": "torch"}
    assert list(read_weights(tmp_path / "content")) == list(STATE)
    assert list(read_weights(tmp_path / "keras")) == ["dense_1/bias"]


def test_read_weights_of_training_checkpoints(tmp_path: Path) -> None:
    """pytorch/examples keeps a tensor beside its state_dict; timm's train.py its argparse
    namespace; a config may hold paths. All are read with weights_only, unwrapped."""
    import argparse

    checkpoint = {
        "epoch": 3,
        "best_acc1": torch.tensor(71.2),
        "state_dict": {f"module.{k}": v for k, v in STATE.items()},
        "args": argparse.Namespace(lr=0.1, data=Path("/data")),
    }
    loaded = read_weights(saved(tmp_path, "checkpoint.pth.tar", checkpoint))
    assert list(loaded) == list(STATE)


def test_read_weights_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="Net weights not found: .*none.pt"):
        read_weights(tmp_path / "none.pt", what="Net")
    with pytest.raises(ValueError, match="list.pt: expected a state dict, got list"):
        read_weights(saved(tmp_path, "list.pt", [torch.zeros(1)]), what="Net")
    mixed = saved(tmp_path, "mixed.pt", {"a.weight": torch.zeros(1), "note": "hello"})
    with pytest.raises(
        ValueError, match="mixed.pt: expected a state dict of tensors, but 'note' holds a str"
    ):
        read_weights(mixed, what="Net")
    (tmp_path / "junk.pt").write_bytes(b"hello")
    with pytest.raises(ValueError, match="junk.pt: cannot be read as Net weights"):
        read_weights(tmp_path / "junk.pt", what="Net")
    (tmp_path / "junk.h5").write_bytes(b"\x89HDF\r\n\x1a\nbroken")  # an HDF5 header, then junk
    with pytest.raises(ValueError, match="junk.h5: not a readable HDF5 file"):
        read_weights(tmp_path / "junk.h5", what="Net")


@pytest.mark.parametrize("model_save", [False, True], ids=["save_weights", "model.save"])
def test_read_weights_of_a_keras_h5(tmp_path: Path, model_save: bool) -> None:
    kernel = np.arange(2 * 3 * 1 * 4, dtype=np.float64).reshape(2, 3, 1, 4)
    layers = {"conv2d_1": {"kernel": kernel, "bias": np.ones(4)}, "dense_1": {"bias": np.zeros(2)}}
    path = write_keras_h5(tmp_path / "w.hdf5", layers, model_save=model_save, dtype=np.float64)
    state = read_weights(path)
    # "conv2d_1/conv2d_1/kernel:0" -> "conv2d_1/kernel"; empty layers (input_1, ...) give nothing.
    assert sorted(state) == ["conv2d_1/bias", "conv2d_1/kernel", "dense_1/bias"]
    assert all(v.dtype == torch.float32 for v in state.values())
    assert state["conv2d_1/kernel"].shape == (2, 3, 1, 4)  # Keras' own layout, not PyTorch's
    np.testing.assert_array_equal(state["conv2d_1/kernel"].numpy(), kernel)


def test_read_weights_refuses_a_keras_layer_with_two_weights_of_one_name(tmp_path: Path) -> None:
    import h5py

    path = tmp_path / "w.h5"
    with h5py.File(path, "w") as f:
        f["conv2d_1/conv2d_1/kernel:0"] = np.zeros(2, np.float32)
        f["conv2d_1/other/kernel:0"] = np.zeros(2, np.float32)
    with pytest.raises(
        ValueError, match="layer 'conv2d_1' holds two weights named 'conv2d_1/kernel'"
    ):
        read_weights(path)


def test_unwrap_state_dict() -> None:
    inner = {"x": torch.zeros(1)}
    assert unwrap_state_dict({"state_dict": {"model": inner}, "epoch": 1}) == inner
    # The prefix goes only when every key has it.
    assert list(unwrap_state_dict({"module.x": torch.zeros(1), "y": torch.zeros(1)})) == [
        "module.x",
        "y",
    ]
    assert list(unwrap_state_dict({"module.x": torch.zeros(1)})) == ["x"]
    assert unwrap_state_dict({}) == {}
    with pytest.raises(ValueError, match="f.pt: expected a state dict, got Tensor"):
        unwrap_state_dict(torch.zeros(1), source="f.pt")
    with pytest.raises(ValueError, match="'epoch' holds a int"):
        unwrap_state_dict({"epoch": 1, "optimizer": {}})  # nothing to unwrap into


# --- check_state -----------------------------------------------------------------------------


def test_check_state_messages() -> None:
    own = small_module().state_dict()
    state = {k: v for k, v in own.items() if k != "1.bias"}
    state["0.weight"] = torch.zeros(3, 3)
    state["2.weight"] = torch.zeros(1)
    names = {"0.weight": "net.0.weight", "2.weight": "net.2.weight"}  # the file's names
    message = (
        r"^f.pt does not fit Net: shape mismatch: 'net.0.weight' \(-> '0.weight'\): file "
        r"\(3, 3\), Net \(3, 2\) \| missing in the file: 1.bias \| not in Net: net.2.weight$"
    )
    with pytest.raises(ValueError, match=message):
        check_state(own, state, source="f.pt", what="Net", names=names)
    # Not strict: missing keys are returned; a key of another net is still an error.
    del state["0.weight"]
    with pytest.raises(ValueError, match=r"^f does not fit Net: not in Net: 2.weight$"):
        check_state(own, state, source="f", what="Net", strict=False)
    del state["2.weight"]
    assert check_state(own, state, source="f", what="Net", strict=False) == ["0.weight", "1.bias"]
    with pytest.raises(ValueError, match=r"shape mismatch: '0.bias': file \(4,\), Net \(3,\)$"):
        check_state(own, {"0.bias": torch.zeros(4)}, source="f", what="Net", strict=False)


def test_check_state_leaves_out_counters_and_shortens_long_lists() -> None:
    own = small_module().state_dict()
    state = {k: v for k, v in own.items() if not k.endswith("num_batches_tracked")}
    assert check_state(own, state, source="f", what="Net") == []
    many = {f"extra{i}": torch.zeros(1) for i in range(10)}
    with pytest.raises(ValueError, match=r"not in Net: extra0, .*, extra7 \(and 2 more\)$"):
        check_state(own, {**state, **many}, source="f", what="Net")


def test_check_state_reads_only_shapes_of_meta_tensors() -> None:
    with torch.device("meta"):
        own = small_module().state_dict()
    state = {k: torch.zeros(v.shape, dtype=v.dtype) for k, v in own.items()}
    assert check_state(own, state, source="f", what="Net") == []


# --- load_weights ----------------------------------------------------------------------------


def test_load_weights_copies_into_the_module_in_its_dtype(tmp_path: Path) -> None:
    source = small_module()
    state = {k: v.double() if v.is_floating_point() else v for k, v in source.state_dict().items()}
    path = saved(
        tmp_path, "w.pt", {k: v + 1 if v.is_floating_point() else v for k, v in state.items()}
    )
    target = small_module()
    assert load_weights(target, path) == LoadReport([], [])
    assert target[0].weight.dtype == torch.float32
    torch.testing.assert_close(target[0].weight, source[0].weight + 1)
    torch.testing.assert_close(target[1].running_var, source[1].running_var + 1)


def test_load_weights_default_layout_is_strict_and_named_after_the_class() -> None:
    module = small_module()
    state = {k: v for k, v in module.state_dict().items() if k != "0.bias"}
    message = r"^state dict does not fit Sequential: missing in the file: 0.bias$"
    with pytest.raises(ValueError, match=message):
        load_weights(module, state)
    with pytest.raises(
        ValueError, match="^f.pt does not fit Sequential: missing in the file: 0.bias"
    ):
        load_weights(module, state, source="f.pt")


def test_load_weights_ignore_and_drop() -> None:
    module = small_module()
    state = {k: v.clone() + 1 for k, v in module.state_dict().items()}
    del state["1.num_batches_tracked"]  # optional: files older than PyTorch 0.4.1 lack it
    state["head.weight"] = torch.zeros(1)
    state["aux.weight"] = torch.zeros(1)
    layout = WeightLayout(what="Net", ignore=("aux.",), drop=(("head.", "the head"),), strict=True)
    with pytest.warns(
        UserWarning, match=r"^f.pt: dropped \['head.weight'\] \(the head\)$"
    ) as record:
        report = load_weights(module, state, layout, source="f.pt")
    assert len(record) == 1  # ignored keys go without a word
    assert report == LoadReport([], ["head.weight"])
    torch.testing.assert_close(module[0].bias, state["0.bias"])

    del state["0.bias"]
    state["2.weight"] = torch.zeros(1)
    message = r"^f.pt does not fit Net: missing in the file: 0.bias \| not in Net: 2.weight$"
    with pytest.raises(ValueError, match=message):
        load_weights(module, state, layout, source="f.pt")


def test_load_weights_not_strict_allows_missing_keys_with_a_warning() -> None:
    module = small_module()
    before = module[0].bias.clone()
    state = {k: v for k, v in module.state_dict().items() if k != "0.bias"}
    message = r"^f.pt: loaded Net with missing keys \['0.bias'\] \(left at their initial values\)$"
    with pytest.warns(UserWarning, match=message):
        report = load_weights(module, state, WeightLayout(what="Net"), source="f.pt")
    assert report == LoadReport(["0.bias"], [])
    assert torch.equal(module[0].bias, before)
    # A key the net has no place for means another architecture, strict or not.
    state["extra.weight"] = torch.zeros(1)
    with pytest.raises(ValueError, match=r"^f.pt does not fit Net: not in Net: extra.weight$"):
        load_weights(module, state, WeightLayout(what="Net"), source="f.pt")


def test_load_weights_drop_unmatched() -> None:
    module = small_module()
    state = {**module.state_dict(), "fc.weight": torch.zeros(1), "fc.bias": torch.zeros(1)}
    layout = WeightLayout(what="Net", strict=True, drop_unmatched="not part of the trunk")
    with pytest.warns(
        UserWarning, match=r"dropped \['fc.weight', 'fc.bias'\] \(not part of the trunk\)"
    ):
        report = load_weights(module, state, layout)
    assert report == LoadReport([], ["fc.weight", "fc.bias"])


def test_load_weights_converts_first() -> None:
    module = small_module()
    seen = []

    def convert(state: dict, target: nn.Module) -> dict:
        seen.append(target)
        return {k.replace("layer", ""): v for k, v in state.items()}

    state = {f"layer{k}": v + 1 for k, v in module.state_dict().items()}
    layout = WeightLayout(what="Net", strict=True, convert=convert)
    assert load_weights(module, state, layout) == LoadReport([], [])
    assert seen == [module]
    torch.testing.assert_close(module[0].weight, state["layer0.weight"])


def test_load_weights_refuses_weights_of_something_else() -> None:
    module = small_module()
    state = {"rgb_net.0.weight": torch.zeros(1)}
    message = (
        r"^f.pt: no key such as '0.weight', so these are not Net weights "
        r"\(first keys: rgb_net.0.weight\)$"
    )
    with pytest.raises(ValueError, match=message):
        load_weights(module, state, WeightLayout(what="Net"), source="f.pt")
    message = (
        r"^state dict: no key such as '0.weight', so these are not Net weights "
        r"\(first keys: \(empty\)\)$"
    )
    with pytest.raises(ValueError, match=message):
        load_weights(module, {}, WeightLayout(what="Net"))


def test_load_weights_on_the_meta_device_copies_nothing_but_checks_shapes() -> None:
    state = small_module().state_dict()
    with torch.device("meta"):
        module = small_module()
    assert load_weights(module, state) == LoadReport([], [])
    assert all(v.is_meta for v in module.state_dict().values())
    bad = {**state, "0.weight": torch.zeros(3, 3)}
    with pytest.raises(
        ValueError, match=r"shape mismatch: '0.weight': file \(3, 3\), Sequential \(3, 2\)"
    ):
        load_weights(module, bad)
    with pytest.raises(ValueError, match="missing in the file: 0.bias"):
        load_weights(module, {k: v for k, v in state.items() if k != "0.bias"})


def test_load_weights_names_the_files_keys_when_a_layout_renames_them() -> None:
    module = small_module()
    state = {f"layer{k}": v for k, v in module.state_dict().items()}
    state["layer0.weight"] = torch.zeros(3, 3)

    def convert(state: dict, target: nn.Module) -> dict:
        return {k.removeprefix("layer"): v for k, v in state.items()}

    layout = WeightLayout(what="Net", strict=True, convert=convert)
    with pytest.raises(ValueError, match=r"'layer0.weight' \(-> '0.weight'\): file \(3, 3\)"):
        load_weights(module, state, layout, source="f.pt")
