"""Publishing into the zoo (``ttczoo/publish.py``): a run's checkpoint -> an entry whose metrics
come from a test run of the written file, and the paper's weights -> the cache.

fit (one tiny run, shared) -> add_checkpoint -> manifest with computed metrics -> ``test
--config zoo:NAME`` reproduces them -> ``fit --config zoo:NAME`` fine-tunes the entry.
"""

from __future__ import annotations

import csv
import errno
import json
import os
import shutil
from pathlib import Path

import lightning as L
import pytest
import torch
import yaml

import ttczoo
import ttczoo.zoo
from tests.models.helpers import full_disk
from tests.zoo.helpers import (
    QUIET,
    TINY_ARCH,
    TINY_MEAN,
    TINY_PARAMETERS,
    TINY_WORLD,
    cli_error,
    flip_byte,
    multistream_state,
    tiny_net,
    tiny_run,
    torchvision_vgg16_state,
)
from ttczoo.cli import main as ttczoo_main
from ttczoo.cli.train import run_training
from ttczoo.convert.nearcollision import convert_nearcollision
from ttczoo.models import create_model
from ttczoo.models.parts import BACKBONES
from ttczoo.module import TTCModule
from ttczoo.publish import (
    add_checkpoint,
    import_nearcollision,
    publish_entry,
    save_safetensors,
    source_from_config,
    ttcnet_manifest,
)
from ttczoo.zoo import ZooError
from ttczoo.zoo.core import ARCHITECTURE_KEYS, IMPORTED, architecture_of, cached_file, load_state
from ttczoo.zoo.manifest import FORMAT_VERSION, read_manifest, validate
from ttczoo.zoo.store import sha256_file

NAME = "resnet8_concat3.tiny"
MS = "msvgg16_concat6.nearcollision"
VOC = "vgg16_voc.nearcollision"
MEAN = 2.98


@pytest.fixture(autouse=True)
def _repo_zoo(tmp_path, monkeypatch) -> None:
    """The repo's zoo, online; the test's own working directory (Lightning makes ``runs/``)."""
    monkeypatch.delenv("TTCZOO_ZOO_DIR", raising=False)
    monkeypatch.delenv("TTCZOO_OFFLINE", raising=False)
    monkeypatch.chdir(tmp_path)


# --- a run's checkpoint -> a zoo entry ------------------------------------------------------


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The tiny run on six tiny recordings (trained once per session)."""
    return tiny_run(tmp_path_factory, "recordings")


@pytest.fixture(scope="module")
def published(run, tmp_path_factory):
    """The run published as ``resnet8_concat3.tiny`` into a zoo folder of this module's."""
    folder = tmp_path_factory.mktemp("published")
    with pytest.MonkeyPatch.context() as mp:  # module scope: before the per-test fixtures
        mp.setenv("TTCZOO_HOME", str(folder / "home"))
        mp.chdir(folder)
        return add_checkpoint(
            run.ckpt,
            name=NAME,
            description="tiny test entry",
            licence="MIT",
            citation="the test",
            zoo_dir=folder / "zoo",
            progress=False,
        )


@pytest.fixture
def entry_zoo(published, monkeypatch) -> Path:
    """The published entry's folder as the zoo."""
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(published.source.parent))
    return published.source.parent


def derived_checkpoint(ckpt: Path, out: Path, *, hp=None, dm_hp=None, state=None, drop=()) -> Path:
    """A copy of a real run's checkpoint with some of its contents replaced or removed."""
    data = torch.load(ckpt, map_location="cpu", weights_only=True)
    data["hyper_parameters"].update(hp or {})
    data["datamodule_hyper_parameters"].update(dm_hp or {})
    if state is not None:
        data["state_dict"] = state
    for key in drop:
        del data[key]
    torch.save(data, out)
    return out


def test_add_writes_safetensors_and_a_computed_manifest(published, run, entry_zoo) -> None:
    manifest = published
    assert manifest.source == entry_zoo / f"{NAME}.yaml" and manifest.migrated_from is None
    assert yaml.safe_load(manifest.source.read_text())["format_version"] == FORMAT_VERSION
    weights = entry_zoo / f"{NAME}.safetensors"
    assert manifest.file == {
        "path": weights.name,
        "sha256": sha256_file(weights),
        "size": weights.stat().st_size,
        "format": "safetensors",
    }
    assert weights.read_bytes()[:1] != b"\x80" and weights.read_bytes()[:2] != b"PK"
    from safetensors import safe_open

    with safe_open(str(weights), framework="pt") as f:
        assert f.metadata() == {"ttczoo_entry": NAME}  # one key: the same weights, the same hash
    m = manifest.model
    assert {k: m[k] for k in ARCHITECTURE_KEYS} == {
        "backbone": "resnet8",
        "backbone_args": {"in_channels": 3, "image_size": 16},
        "fuser": "concat",
        "fuser_args": {},
        "head": "regression",
        "head_args": {"hidden_features": 8},
        "num_frames": 3,
        "horizon_s": 6.0,
    }
    hp = torch.load(run.ckpt, map_location="cpu", weights_only=True)["hyper_parameters"]
    assert m["target_mean"] == pytest.approx(hp["target_mean"], abs=1e-6)
    net = ttczoo.zoo.load(NAME)
    assert m["parameters"] == sum(p.numel() for p in net.parameters())
    assert manifest.input["image_size"] == [16, 16] and manifest.input["fps"] == 10.0
    assert manifest.input["frame_stride"] == 1 and manifest.input["channels"] == 3
    metrics = manifest.metrics
    assert metrics["split"] == "test" and metrics["samples"] > 0
    assert sum(b["samples"] for b in metrics["buckets"].values()) == metrics["samples"]
    assert list(metrics["buckets"]) == ["0-1", "1-2", "2-3", "3-4", "4-5", "5-6"]
    assert 0.0 < metrics["mae_s"] < 6.0 and metrics["baseline_mae_s"] > 0
    assert "coverage90" not in metrics  # a regression head says nothing of its uncertainty
    trained = manifest.data["trained_on"]
    label = (
        f"Recordings(val_fraction=0.15, test_fraction=0.15, split_seed=0, path={run.recordings})"
    )
    assert trained["data"] == metrics["benchmark"] == label
    assert trained["checkpoint"] == "last.ckpt" and trained["epochs"] == 1
    assert trained["config"] == str(run.ckpt.parent.parent / "config.yaml")
    assert trained["ttczoo_version"] == ttczoo.__version__
    # The published weights are the run's: the checkpoint's net.* tensors.
    state = torch.load(run.ckpt, map_location="cpu", weights_only=True)["state_dict"]
    assert {f"net.{k}" for k in net.state_dict()} == {k for k in state if k.startswith("net.")}
    for key, value in net.state_dict().items():
        torch.testing.assert_close(value, state["net." + key], rtol=0, atol=0)


def test_add_refuses_to_replace_an_entry_unless_told(published, run, tmp_path) -> None:
    with pytest.raises(ZooError, match=rf"{NAME}.yaml exists; pass overwrite=True"):
        add_checkpoint(
            run.ckpt,
            name=NAME,
            description="x",
            licence="x",
            citation="x",
            zoo_dir=published.source.parent,
        )
    copy = tmp_path / "zoo"
    shutil.copytree(published.source.parent, copy)
    again = add_checkpoint(
        run.ckpt,
        name=NAME,
        description="again",
        licence="MIT",
        citation="the test",
        zoo_dir=copy,
        progress=False,
        overwrite=True,
    )
    assert again.description == "again" and again.metrics == published.metrics
    assert again.file["size"] == published.file["size"]
    old, new = (
        load_state(m.source.parent / f"{NAME}.safetensors", NAME) for m in (published, again)
    )
    assert old.keys() == new.keys() and all(torch.equal(v, new[k]) for k, v in old.items())


@pytest.fixture
def zoo_copy(published, tmp_path) -> tuple[Path, dict[str, bytes]]:
    """A copy of the published entry's zoo folder, and its files' bytes."""
    copy = tmp_path / "zoo"
    shutil.copytree(published.source.parent, copy)
    return copy, {p.name: p.read_bytes() for p in copy.iterdir()}


def test_a_failed_test_run_leaves_the_entry_as_it_was(run, zoo_copy, monkeypatch) -> None:
    import ttczoo.publish

    copy, before = zoo_copy

    def broken(*args, **kwargs):
        raise RuntimeError("the test data is gone")

    monkeypatch.setattr(ttczoo.publish, "evaluate_entry", broken)
    with pytest.raises(RuntimeError, match="the test data is gone"):
        add_checkpoint(
            run.ckpt, name=NAME, description="x", licence="x", citation="x", zoo_dir=copy,
            progress=False, overwrite=True,
        )  # fmt: skip
    assert {p.name: p.read_bytes() for p in copy.iterdir()} == before  # no staged file left
    with pytest.raises(RuntimeError):
        add_checkpoint(
            run.ckpt, name="other.tiny", description="x", licence="x", citation="x",
            zoo_dir=copy, progress=False,
        )  # fmt: skip
    assert sorted(p.name for p in copy.iterdir()) == sorted(before)  # no orphan weights


def test_sigterm_while_publishing_leaves_the_zoo_as_it_was(run, zoo_copy, monkeypatch) -> None:
    """A scheduler's SIGTERM in the middle of the test run cleans up as Ctrl-C does."""
    import signal

    import ttczoo.publish

    copy, before = zoo_copy

    def terminated(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("SIGTERM did not stop the test run")

    monkeypatch.setattr(ttczoo.publish, "evaluate_entry", terminated)
    with pytest.raises(SystemExit) as stopped:
        add_checkpoint(
            run.ckpt, name=NAME, description="x", licence="x", citation="x", zoo_dir=copy,
            progress=False, overwrite=True,
        )  # fmt: skip
    assert stopped.value.code == 143
    assert {p.name: p.read_bytes() for p in copy.iterdir()} == before  # no staged file left
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL


def test_entries_and_checkpoints_do_not_need_the_files_their_run_started_from(tmp_path) -> None:
    """A backbone's pretrained file (and init_weights) are not copied into what is published."""
    from ttczoo.module import TTCModule, without_weight_files

    hparams = {
        "backbone": "resnet8",
        "backbone_args": {"in_channels": 3, "pretrained": str(tmp_path / "gone.pt")},
        "init_weights": "zoo:resnet8_concat6.synth",
    }
    assert without_weight_files(hparams) == {
        "backbone": "resnet8",
        "backbone_args": {"in_channels": 3},
        "init_weights": None,
    }
    module = TTCModule(backbone_args={"in_channels": 3, "image_size": 16}, num_frames=1)
    checkpoint = {"hyper_parameters": {**dict(module.hparams), **hparams}}
    module.on_save_checkpoint(checkpoint)
    saved = checkpoint["hyper_parameters"]
    assert "pretrained" not in saved["backbone_args"] and saved["init_weights"] is None
    assert saved["target_mean"] == module.target_mean


def test_test_on_the_entry_reproduces_the_manifest_mae(published, run, entry_zoo) -> None:
    """``python -m ttczoo test --config zoo:NAME --data.source Recordings --data.source.path``."""
    cli = run_training(
        [
            "test",
            "--config",
            f"zoo:{NAME}",
            "--data.source",
            "Recordings",
            "--data.source.path",
            str(run.recordings),
            *QUIET,
        ]
    )
    results = cli.model.test_results["model"]
    assert results["mae"] == pytest.approx(published.metrics["mae_s"], abs=1e-4)
    assert int(results["count"]) == published.metrics["samples"]
    base = cli.model.test_results["constant_baseline"]["mae"]
    assert base == pytest.approx(published.metrics["baseline_mae_s"], abs=1e-4)
    # The entry's config reached the data through the model: its frames, not the default 6.
    assert cli.datamodule.num_frames == 3
    assert cli.model.target_mean == pytest.approx(published.model["target_mean"], abs=1e-6)


class KeepPredictions(L.Callback):
    """Keeps what ``predict`` forecast for each batch, at full precision (the CSV rounds)."""

    batches: list[tuple[torch.Tensor, torch.Tensor]] = []

    def on_predict_batch_end(self, trainer, module, outputs, batch, batch_idx, dataloader_idx=0):
        KeepPredictions.batches.append((batch["clip"].cpu(), outputs["ttc_s_pred"].cpu()))


def test_the_python_api_and_the_cli_give_the_same_seconds(published, run, entry_zoo, tmp_path):
    """``python -m ttczoo predict`` and the README's Python (``zoo.load`` + ``predict_seconds``,
    or ``create_model`` + the run's checkpoint) on the same clips: the same seconds, again on
    every call, whatever mode the net was in."""
    KeepPredictions.batches.clear()
    csv_path = tmp_path / "predictions.csv"
    ttczoo_main(
        [
            "predict",
            "--config",
            f"zoo:{NAME}",
            *run.data,
            *QUIET,
            "--trainer.callbacks",
            "[{class_path: tests.test_publish.KeepPredictions}]",
            "--prediction_writer.output",
            str(csv_path),
        ]
    )
    batches = KeepPredictions.batches
    assert batches and sum(len(seconds) for _, seconds in batches) > 10
    entry = ttczoo.zoo.load(NAME)  # eval mode
    fresh = create_model(**architecture_of(published.model))  # training mode
    fresh.load_weights(run.ckpt)
    assert fresh.training
    for clip, cli_seconds in batches:
        for net in (entry, fresh):
            seconds = net.predict_seconds(clip)
            torch.testing.assert_close(seconds, cli_seconds, rtol=0, atol=1e-5)
            assert torch.equal(net.predict_seconds(clip), seconds)  # again: the same
    every = torch.cat([seconds for _, seconds in batches])
    assert ((every >= 0) & (every <= published.model["horizon_s"])).all()
    written = [float(r["ttc_s_pred"]) for r in csv.DictReader(csv_path.open())]
    torch.testing.assert_close(torch.tensor(written), every, rtol=0, atol=5e-4)  # 3 decimals


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_full_disk_while_publishing_leaves_the_zoo_as_it_was(
    published, run, tmp_path, monkeypatch, capsys
) -> None:
    """Replacing an entry or adding one: exit 1, what failed said, the zoo byte for byte as it
    was (and what an add killed before had left, gone)."""
    import safetensors.torch

    copy = tmp_path / "zoo"
    shutil.copytree(published.source.parent, copy)
    before = _files(copy)
    (copy / f".{NAME}.safetensors.4242.staged").write_bytes(b"left by a killed zoo add")
    monkeypatch.setattr(safetensors.torch, "save_file", full_disk)
    for name in (NAME, "other.tiny"):
        argv = ["zoo", "add", str(run.ckpt), "--name", name, "--description", "x"]
        argv += ["--zoo_dir", str(copy), "--overwrite", "true", "--no_progress", "true"]
        err = cli_error(capsys, argv)
        assert err.startswith(f"error: zoo entry '{name}' was not published: writing weights ")
        assert err.endswith("No space left on device; nothing was written; the zoo is as it was\n")
        assert _files(copy) == before


def test_publishing_moves_weights_and_manifest_into_place_all_or_nothing(
    published, tmp_path, monkeypatch
) -> None:
    """A full disk while writing the manifest, or a rename that fails after the weights moved:
    the entry being replaced stays whole. Without a failure both files are the new ones."""
    copy = tmp_path / "zoo"
    shutil.copytree(published.source.parent, copy)
    before = _files(copy)
    staged = copy / f".{NAME}.safetensors.1.staged"
    staged.write_bytes(b"new weights")
    data = json.loads(json.dumps(published.data))
    data["description"] = "replaced"
    data["file"].update(sha256=sha256_file(staged), size=staged.stat().st_size)
    manifest_path = copy / f"{NAME}.yaml"
    real_write_text, real_replace = Path.write_text, os.replace

    def full_disk_for_yaml(path, *args, **kwargs):
        if ".yaml" in path.name:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write_text(path, *args, **kwargs)

    with monkeypatch.context() as mp:
        mp.setattr(Path, "write_text", full_disk_for_yaml)
        with pytest.raises(ZooError, match=rf"^zoo entry '{NAME}' was not published: writing "
                           r"manifest .* failed: No space left on device; nothing was written; "
                           "the zoo is as it was$"):  # fmt: skip
            publish_entry(data, staged, manifest_path)
    assert _files(copy) == {**before, staged.name: b"new weights"}
    calls = []

    def fails_on_the_manifests_rename(src, dst):
        calls.append(Path(dst).name)
        if Path(dst) == manifest_path and len(calls) == 5:  # the staged manifest -> NAME.yaml
            raise OSError(errno.EIO, "Input/output error", str(src))
        return real_replace(src, dst)

    with monkeypatch.context() as mp:
        mp.setattr(os, "replace", fails_on_the_manifests_rename)
        with pytest.raises(ZooError, match="was not published: Input/output error: "):
            publish_entry(data, staged, manifest_path)
    assert calls[:5] == [
        f".{NAME}.yaml.{os.getpid()}.staged",  # write_manifest's own temporary file
        f".{NAME}.yaml.{os.getpid()}.old",
        f".{NAME}.safetensors.{os.getpid()}.old",
        f"{NAME}.safetensors",
        f"{NAME}.yaml",
    ]
    assert _files(copy) == {**before, staged.name: b"new weights"}
    publish_entry(data, staged, manifest_path)
    after = _files(copy)
    assert sorted(after) == sorted(before) and after[f"{NAME}.safetensors"] == b"new weights"
    assert read_manifest(manifest_path).description == "replaced"


def test_fit_fine_tunes_the_entry_and_its_checkpoint_needs_no_zoo(
    published, run, entry_zoo, tmp_path, monkeypatch
) -> None:
    """``python -m ttczoo fit --config zoo:NAME ...`` starts from the entry's weights."""
    start = ttczoo.zoo.load(NAME).state_dict()
    data = ["--data.source", "Recordings", "--data.source.path", str(run.recordings)]
    ttczoo_main(
        [
            "fit",
            "--config",
            f"zoo:{NAME}",
            *data,
            "--trainer.max_steps",
            "2",
            "--trainer.limit_val_batches",
            "1",
            "--trainer.default_root_dir",
            str(tmp_path),
            "--checkpoint.dirpath",
            str(tmp_path / "tuned"),
            *QUIET,
        ]
    )
    ckpt = tmp_path / "tuned" / "last.ckpt"
    saved = torch.load(ckpt, map_location="cpu", weights_only=True)
    assert saved["global_step"] == 2
    tuned = {k.removeprefix("net."): v for k, v in saved["state_dict"].items()}
    assert tuned.keys() == start.keys()
    assert any(not torch.equal(start[k], tuned[k]) for k in start)  # trained: two SGD steps
    # ... from the entry, not from a new initialisation: every weight is still near the entry's.
    moved = max(
        float((tuned[k] - v).abs().max()) for k, v in start.items() if v.is_floating_point()
    )
    assert moved < 0.05, moved
    assert torch.equal(tuned["target_mean"], start["target_mean"])
    # The fine-tuned checkpoint holds its weights and mean: no zoo is needed to load it.
    hp = saved["hyper_parameters"]
    assert hp["init_weights"] is None
    assert hp["target_mean"] == pytest.approx(published.model["target_mean"], abs=1e-6)
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(tmp_path / "empty"))
    module = TTCModule.load_from_checkpoint(ckpt)
    assert module.hparams.num_frames == 3
    for k, v in module.net.state_dict().items():
        torch.testing.assert_close(v, tuned[k], rtol=0, atol=0)
    # test --ckpt_path and nothing else about the model: the data takes the checkpoint's frames.
    tested = run_training(["test", *data, "--ckpt_path", str(ckpt), *QUIET])
    assert tested.datamodule.num_frames == 3
    assert "test/mae" in tested.trainer.callback_metrics


def test_gaussian_entry_reports_interval_coverage(run, tmp_path) -> None:
    """A gaussian head's entry also gets NLL and the 90% interval's coverage."""
    hp = torch.load(run.ckpt, map_location="cpu", weights_only=True)["hyper_parameters"]
    torch.manual_seed(0)
    net = create_model(
        hp["backbone"],
        hp["fuser"],
        "gaussian",
        num_frames=hp["num_frames"],
        backbone_args=hp["backbone_args"],
        head_args=hp["head_args"],
        target_mean=hp["target_mean"],
    )
    ckpt = derived_checkpoint(
        run.ckpt,
        tmp_path / "gaussian.ckpt",
        hp={"head": "gaussian"},
        state={f"net.{k}": v for k, v in net.state_dict().items()},
    )
    manifest = add_checkpoint(
        ckpt,
        name="resnet8_concat3_gaussian.tiny",
        description="tiny gaussian",
        licence="MIT",
        citation="the test",
        zoo_dir=tmp_path / "zoo",
        progress=False,
    )
    metrics = manifest.metrics
    assert manifest.model["head"] == "gaussian"
    assert 0.0 <= metrics["coverage90"] <= 1.0 and metrics["nll"] == metrics["nll"]
    # validation fitted the interval level; the test figures report it applied
    assert 0.0 < manifest.model["calibrated_level"] <= 1.0
    assert 0.0 <= metrics["coverage90_calibrated"] <= 1.0
    assert "event_threshold" not in manifest.model and "detection" not in metrics
    assert ttczoo.zoo.entry_config(manifest)["model"]["calibrated_level"] == pytest.approx(
        manifest.model["calibrated_level"]
    )
    validate(manifest.data)


def _world_checkpoint(run, out: Path) -> Path:
    """The recordings run's checkpoint as if it had trained on the tiny synthetic world."""
    from ttczoo.world import SyntheticWorld

    world = SyntheticWorld(**TINY_WORLD)
    return derived_checkpoint(run.ckpt, out, dm_hp={"source": world.config()})


def test_add_rebuilds_a_synthetic_world_from_the_checkpoint(run, tmp_path, monkeypatch) -> None:
    """The data comes back from the checkpoint's ``source`` config alone: here a synthetic world
    (generated in this process beforehand; ``add`` finds it by the cache key of the rebuilt
    world, so the config must round-trip to the same world)."""
    from ttczoo.world import SyntheticWorld

    world = SyntheticWorld(**TINY_WORLD)
    world.generate(workers=1, progress=False)  # into this test's TTCZOO_HOME, in-process
    ckpt = _world_checkpoint(run, tmp_path / "world.ckpt")
    manifest = add_checkpoint(
        ckpt,
        name="resnet8_concat3.world",
        description="tiny world",
        licence="MIT",
        citation="the test",
        zoo_dir=tmp_path / "zoo",
        progress=False,
    )
    assert manifest.metrics["benchmark"].startswith("SyntheticWorld(")
    assert "seed=7" in manifest.metrics["benchmark"] and manifest.metrics["samples"] > 0
    assert manifest.data["trained_on"]["data"] == manifest.metrics["benchmark"]


@pytest.mark.slow
def test_add_a_run_trained_on_a_synthetic_world(tmp_path_factory, tmp_path, monkeypatch) -> None:
    """A real run on the tiny world, published (this crashed before the data sources)."""
    world_run = tiny_run(tmp_path_factory, "world")
    monkeypatch.setenv("TTCZOO_HOME", str(world_run.home))  # the world is generated there
    manifest = add_checkpoint(
        world_run.ckpt,
        name="resnet8_concat3.world",
        description="tiny world run",
        licence="MIT",
        citation="the test",
        zoo_dir=tmp_path / "zoo",
        progress=False,
    )
    assert manifest.metrics["benchmark"].startswith("SyntheticWorld(")
    assert manifest.metrics["samples"] > 0 and manifest.model["num_frames"] == 3
    # And the entry reproduces its MAE on that world, the data given as the run gave it.
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(tmp_path / "zoo"))
    cli = run_training(["test", "--config", "zoo:resnet8_concat3.world", *world_run.data, *QUIET])
    mae = cli.model.test_results["model"]["mae"]
    assert mae == pytest.approx(manifest.metrics["mae_s"], abs=1e-4)


def test_an_entry_on_a_benchmark_states_its_baselines_and_held_out_style(
    run, tmp_path, monkeypatch
) -> None:
    """Beside its test MAE a benchmark entry's manifest holds its train and val MAE, the
    tracking baselines on the same windows and the MAE on the held-out style."""
    _tiny_benchmark(monkeypatch)
    manifest = add_checkpoint(
        _world_checkpoint(run, tmp_path / "world.ckpt"), name="resnet8_concat3.bench",
        description="tiny", licence="MIT",
        citation="the test", zoo_dir=tmp_path / "zoo", benchmark="tiny-synth", progress=False,
    )  # fmt: skip
    m = manifest.metrics
    assert m["benchmark"] == "tiny-synth@1"
    assert set(m["baselines"]) == {"cv-oracle", "cv-lidar", "cv-box"}
    assert m["train_samples"] > 0 and m["train_mae_s"] > 0 and m["val_mae_s"] > 0
    # the held-out world is every recording of the same tiny world: more windows than test
    assert m["held_out"]["samples"] > m["samples"] and m["held_out"]["mae_s"] > 0


def _tiny_benchmark(monkeypatch, **world_args):
    """A tiny world (``TINY_WORLD`` updated by ``world_args``) registered as benchmark
    ``tiny-synth@1``, with a held-out style."""
    import dataclasses

    from ttczoo.world import SyntheticWorld
    from ttczoo.world.benchmark import BENCHMARKS, DataBenchmark

    world = SyntheticWorld(**{**TINY_WORLD, **world_args})
    world.generate(workers=1, progress=False)  # into this test's TTCZOO_HOME, in-process
    bench = DataBenchmark(
        "tiny-synth", 1, dataclasses.replace(world, val_fraction=0.2, test_fraction=0.3),
        world.version, held_out=dataclasses.replace(world, val_fraction=0.0, test_fraction=0.0),
    )  # fmt: skip
    monkeypatch.setitem(BENCHMARKS, bench.label, bench)
    return bench


def test_a_hazard_entry_is_published_as_a_detector_and_recalibrates_to_the_same(
    run, tmp_path, monkeypatch
) -> None:
    """A time-to-event entry's manifest holds its alarm threshold and calibrated level, fitted
    on validation, and its detection figures; ``zoo calibrate`` refits them to the same values
    and leaves the weights alone."""
    from ttczoo.publish import calibrate_entry

    # Recordings long enough, and encounters rare enough, for windows where nobody comes near.
    _tiny_benchmark(monkeypatch, num_recordings=10, duration_s=10.0, encounter_rate_hz=0.4)
    hp = torch.load(run.ckpt, map_location="cpu", weights_only=True)["hyper_parameters"]
    torch.manual_seed(0)
    net = create_model(
        hp["backbone"], hp["fuser"], "hazard", num_frames=hp["num_frames"],
        backbone_args=hp["backbone_args"], head_args=hp["head_args"],
        target_mean=hp["target_mean"],
    )  # fmt: skip
    ckpt = derived_checkpoint(
        _world_checkpoint(run, tmp_path / "world.ckpt"),
        tmp_path / "hazard.ckpt",
        hp={"head": "hazard"},
        dm_hp={"event_free_windows": True},
        state={f"net.{k}": v for k, v in net.state_dict().items()},
    )
    name = "resnet8_concat3_hazard.bench"
    manifest = add_checkpoint(
        ckpt, name=name, description="tiny hazard", licence="MIT", citation="the test",
        zoo_dir=tmp_path / "zoo", benchmark="tiny-synth", progress=False,
    )  # fmt: skip
    model, m = manifest.model, manifest.metrics
    assert 0.0 <= model["event_threshold"] <= 1.0 and 0.0 < model["calibrated_level"] <= 1.0
    detection = m["detection"]
    assert detection["event_windows"] == m["samples"] and detection["event_free_windows"] > 0
    assert 0.0 <= detection["auroc"] <= 1.0 and detection["false_alarms_per_min"] >= 0
    assert 0.0 <= m["concordance"] <= 1.0 and 0.0 <= m["coverage90_calibrated"] <= 1.0
    # Drop the fitted values; calibrate refits them from the same validation split.
    monkeypatch.setenv("TTCZOO_ZOO_DIR", str(tmp_path / "zoo"))
    data = yaml.safe_load(manifest.source.read_text())
    for key in ("event_threshold", "calibrated_level"):
        del data["model"][key]
    manifest.source.write_text(yaml.safe_dump(data, sort_keys=False))
    weights = manifest.source.parent / manifest.file["path"]
    sha = sha256_file(weights)
    again = calibrate_entry(name, progress=False)
    assert again.model["event_threshold"] == pytest.approx(model["event_threshold"])
    assert again.model["calibrated_level"] == pytest.approx(model["calibrated_level"])
    assert again.metrics["mae_s"] == m["mae_s"] and again.metrics["baselines"] == m["baselines"]
    assert sha256_file(weights) == sha
    monkeypatch.delenv("TTCZOO_ZOO_DIR")  # the shipped zoo: a regression head
    with pytest.raises(ZooError, match="nothing to calibrate"):
        calibrate_entry("resnet8_concat6.synth", benchmark="tiny-synth", progress=False)


@pytest.mark.parametrize("damage", ["other head", "extra key"])
def test_add_names_weights_that_do_not_fit(run, tmp_path, damage) -> None:
    state = torch.load(run.ckpt, map_location="cpu", weights_only=True)["state_dict"]
    hp = {}
    if damage == "other head":
        hp["head"] = "gaussian"
    else:
        state["net.ema_scale"] = torch.ones(1)
    ckpt = derived_checkpoint(run.ckpt, tmp_path / "run.ckpt", hp=hp, state=state)
    with pytest.raises(ZooError) as err:
        add_checkpoint(
            ckpt, name="tiny.bad", description="x", licence="x", citation="x",
            zoo_dir=tmp_path / "zoo",
        )  # fmt: skip
    message = str(err.value)
    assert message.startswith(f"{ckpt}: its net.* weights do not fit the architecture")
    assert ("ema_scale" if damage == "extra key" else "shape mismatch: 'head.") in message
    assert not (tmp_path / "zoo" / "tiny.bad.safetensors").exists()
    assert not (tmp_path / "zoo" / "tiny.bad.yaml").exists()


def test_add_refuses_what_is_no_run_checkpoint(run, tmp_path) -> None:
    args = {"description": "x", "licence": "x", "citation": "x", "zoo_dir": tmp_path / "zoo"}
    with pytest.raises(ZooError, match=r"name 'noseparator' must look like architecture.tag"):
        add_checkpoint(run.ckpt, name="noseparator", **args)
    with pytest.raises(ZooError, match="checkpoint .*nope.ckpt: no such file"):
        add_checkpoint(tmp_path / "nope.ckpt", name="a.b", **args)
    plain = tmp_path / "plain.ckpt"
    torch.save({"state_dict": {}}, plain)
    with pytest.raises(ZooError, match="not a TTCModule checkpoint"):
        add_checkpoint(plain, name="a.b", **args)
    sourceless = derived_checkpoint(
        run.ckpt, tmp_path / "sourceless.ckpt", drop=["datamodule_hyper_parameters"]
    )
    with pytest.raises(ZooError, match="holds no data source in its hyperparameters"):
        add_checkpoint(sourceless, name="a.b", **args)
    assert not (tmp_path / "zoo").exists()


def test_source_from_config_round_trips_a_checkpoints_source(tmp_path) -> None:
    from ttczoo.data.sources import Recordings
    from ttczoo.world import SyntheticWorld

    for source in (Recordings(str(tmp_path), test_fraction=0.3), SyntheticWorld(**TINY_WORLD)):
        again = source_from_config(source.config())
        assert type(again) is type(source) and again.config() == source.config()
    short = source_from_config({"class_path": "Recordings", "init_args": {"path": "x"}})
    assert isinstance(short, Recordings) and short.path == "x"


def test_ttcnet_manifest_describes_the_net() -> None:
    net, arch = tiny_net(), TINY_ARCH
    data = ttcnet_manifest(
        net,
        name="x.tiny",
        description="d",
        architecture=arch,
        fps=10.0,
        frame_stride=2,
        file_name="x.tiny.safetensors",
        sha256="ab" * 32,
        size=10,
        licence="MIT",
        citation="c",
    )
    validate(data)
    assert data["model"] == {**arch, "target_mean": TINY_MEAN, "parameters": TINY_PARAMETERS}
    assert data["input"] == {
        "image_size": [32, 32],
        "fps": 10.0,
        "frame_stride": 2,
        "channels": 3,
        "channel_order": "rgb",
        "mean": [0.0, 0.0, 0.0],
        "std": [1.0, 1.0, 1.0],
    }


def test_publishing_the_same_weights_twice_gives_the_same_file(tmp_path) -> None:
    state = {"w": torch.zeros(2)}
    metadata = {"ttczoo_entry": "x.tiny"}  # what add_checkpoint writes: one key, a fixed order
    hashes = {save_safetensors(state, tmp_path / f"{i}.safetensors", metadata) for i in range(20)}
    assert len(hashes) == 1


def test_save_safetensors_is_atomic_and_returns_the_hash(tmp_path) -> None:
    state = {"a": torch.arange(6.0).view(2, 3).t(), "b": torch.tensor([1, 2])}  # a is a view
    path = tmp_path / "sub" / "w.safetensors"
    sha, size = save_safetensors(state, path, {"k": "v"})
    assert (sha, size) == (sha256_file(path), path.stat().st_size)
    assert sorted(p.name for p in path.parent.iterdir()) == ["w.safetensors"]  # no .tmp left
    assert path.stat().st_mode & 0o777 == 0o644
    loaded = load_state(path, "x")
    assert all(torch.equal(loaded[k], v) for k, v in state.items())


# --- the paper's weights -> the cache (``zoo import nearcollision``) ------------------------
#
# The authors' files are torch pickles of plain state dicts; the tests write random tensors in
# both layouts at full size (the dense layer fixes 224 px inputs), once per module.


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


def test_before_import_the_error_says_how() -> None:
    target = cached_file(ttczoo.zoo.info(MS))
    with pytest.raises(ZooError) as err:
        ttczoo.zoo.load(MS)
    message = str(err.value)
    assert "is not redistributable" in message and "github.com/aashi7/NearCollision" in message
    assert f"python -m ttczoo zoo import nearcollision FILE --mean 2.98 --name {MS}" in message
    assert str(target) in message
    with pytest.raises(ZooError, match=rf"zoo import nearcollision FILE --name {VOC}`"):
        BACKBONES.build("vgg16", image_size=32, pretrained=f"zoo:{VOC}")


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
    assert {row[0]: row[2] for row in ttczoo.zoo.verify()}[MS] == "ok"
    # Another mean goes into the weights (the record keeps it).
    import_nearcollision(sources["ms"], mean=3.1)
    assert float(ttczoo.zoo.load(MS).target_mean) == pytest.approx(3.1)
    assert json.loads((path.parent / IMPORTED).read_text())["mean"] == 3.1


@pytest.mark.slow
def test_imported_multistream_predicts_like_the_converted_net(sources) -> None:
    import_nearcollision(sources["ms"], mean=MEAN)
    net = ttczoo.zoo.load(MS)
    reference = convert_nearcollision(multistream_state(), mean=MEAN).eval()
    x = torch.randn(1, 6, 3, 224, 224, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        got, expected = net.seconds(net(x)), reference.seconds(reference(x))
    torch.testing.assert_close(got, expected, rtol=0, atol=0)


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
    net = create_model(
        "vgg16", num_frames=2, backbone_args={"image_size": 64, "pretrained": f"zoo:{VOC}"}
    )
    assert torch.equal(net.backbone.features[0].weight, features["features.0.weight"])


def test_tampered_import_is_rejected_and_deleted(sources) -> None:
    _, path = import_nearcollision(sources["voc"])
    flip_byte(path)
    with pytest.raises(ZooError, match=r"is not the published file .*it was deleted"):
        BACKBONES.build("vgg16", image_size=32, pretrained=f"zoo:{VOC}")
    assert not path.exists()
    with pytest.raises(ZooError, match="zoo import nearcollision"):
        ttczoo.zoo.load(VOC)


def test_tampered_multistream_import_is_rejected_and_deleted(sources) -> None:
    _, path = import_nearcollision(sources["ms"], mean=MEAN)
    flip_byte(path)
    with pytest.raises(ZooError, match=r"is not the published file .*it was deleted"):
        ttczoo.zoo.load(MS)
    assert not path.exists()
    with pytest.raises(ZooError, match="zoo import nearcollision"):
        ttczoo.zoo.load(MS)


@pytest.fixture
def imported_ms(sources) -> Path:
    """The multi-stream net imported into this test's cache."""
    return import_nearcollision(sources["ms"], mean=MEAN)[1]


def test_verify_tampered_and_unrecorded_imports(sources, imported_ms) -> None:
    flip_byte(imported_ms)
    status = {row[0]: row[2] for row in ttczoo.zoo.verify()}[MS]
    assert status.startswith("deleted: ") and "expected sha256" in status
    assert not imported_ms.exists()
    _, path = import_nearcollision(sources["ms"], mean=MEAN)
    (path.parent / IMPORTED).unlink()
    status = {row[0]: row[2] for row in ttczoo.zoo.verify()}[MS]
    assert status.startswith("deleted: ") and "no import record" in status
    assert not path.exists()


def test_unreadable_import_record(imported_ms) -> None:
    (imported_ms.parent / IMPORTED).write_text("{not json")
    with pytest.raises(ZooError, match=r"import record .* is unreadable"):
        ttczoo.zoo.load(MS)


def test_neither_layout_is_refused_naming_keys(sources, tmp_path) -> None:
    with pytest.raises(ZooError, match=r"neither of the paper's layouts.*features.0.weight"):
        import_nearcollision(sources["imagenet"])  # a 1000-class ImageNet VGG-16
    other = tmp_path / "other.pth"
    torch.save({"encoder.weight": torch.zeros(2, 2), "decoder.bias": torch.zeros(2)}, other)
    with pytest.raises(ZooError, match=r"first keys: encoder.weight, decoder.bias$"):
        import_nearcollision(other)
    assert not cached_file(ttczoo.zoo.info(MS)).parent.exists()
    assert not cached_file(ttczoo.zoo.info(VOC)).parent.exists()


def test_files_that_are_no_state_dict(tmp_path) -> None:
    with pytest.raises(ZooError, match="file to import not found"):
        import_nearcollision(tmp_path / "nope.pth")
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"this is not a torch file")
    with pytest.raises(ZooError, match=rf"^{garbage}: cannot be read as .*as downloaded$"):
        import_nearcollision(garbage)
    scalars = tmp_path / "scalars.pth"
    torch.save({"epoch": 3, "lr": 0.1}, scalars)
    with pytest.raises(
        ZooError, match=rf"{scalars}: expected a state dict of tensors, but 'epoch'"
    ):
        import_nearcollision(scalars)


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
    with pytest.raises(
        ZooError, match=r"does not fit the multi-stream VGG-16 layout: missing in the file: "
        r"fuser.conv.bias$"
    ):  # fmt: skip
        import_nearcollision(broken, mean=MEAN)
    assert not cached_file(ttczoo.zoo.info(MS)).exists()


def _videos_source(folder: Path) -> dict:
    """Six labelled 30 fps videos (each with a near collision), as a ``Videos`` source config."""
    import numpy as np

    from tests.data.helpers import write_labels, write_video
    from ttczoo.data.sources import Videos

    folder.mkdir()
    for v in range(6):
        write_video(folder / f"walk_{v}.mp4", 120, fps=30.0)
        labels = np.zeros(120, dtype=np.uint8)
        labels[60 + 6 * v : 90 + 6 * v] = 1
        write_labels(folder / f"walk_{v}.csv", labels)
    return Videos(str(folder), store_size=16, val_fraction=0.2, test_fraction=0.3).config()


def _h5_source(folder: Path) -> dict:
    """The paper's window files (three frames a window, as the run takes) as ``H5Windows``."""
    from tests.data.helpers import write_h5
    from ttczoo.data.sources import H5Windows

    folder.mkdir()
    files = {s: str(write_h5(folder / f"{s}.h5", 12, frames=3)) for s in ("train", "val", "test")}
    return H5Windows(files=files).config()


@pytest.mark.parametrize("make_source", [_videos_source, _h5_source], ids=["videos", "h5"])
def test_add_works_for_every_source_a_run_trains_on(run, tmp_path, make_source) -> None:
    """Recordings, worlds and benchmarks are covered above; videos and ``.h5`` windows here:
    the entry's data comes back from the checkpoint's ``source`` config and its test runs."""
    source = make_source(tmp_path / "data")
    ckpt = derived_checkpoint(run.ckpt, tmp_path / "src.ckpt", dm_hp={"source": source})
    manifest = add_checkpoint(
        ckpt, name="resnet8_concat3.src", description="tiny", licence="MIT",
        citation="the test", zoo_dir=tmp_path / "zoo", progress=False,
    )  # fmt: skip
    assert manifest.metrics["samples"] > 0 and manifest.metrics["mae_s"] > 0
    assert manifest.metrics["benchmark"].startswith(source["class_path"].rsplit(".", 1)[-1])
    assert sorted(p.name for p in (tmp_path / "zoo").iterdir()) == [
        "resnet8_concat3.src.safetensors",
        "resnet8_concat3.src.yaml",
    ]
