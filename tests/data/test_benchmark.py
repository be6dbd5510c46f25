"""Named data benchmarks: ttc-synth's definition and the data module's benchmark source."""

from __future__ import annotations

import dataclasses

import pytest

from ttczoo.data import benchmark as bench_mod
from ttczoo.data.benchmark import BENCHMARKS, TTC_SYNTH, DataBenchmark, get_benchmark
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.world import WORLD_VERSION, SyntheticWorld


def test_ttc_synth_is_fixed_and_defined_on_this_world_version():
    assert get_benchmark("ttc-synth") is TTC_SYNTH and get_benchmark("ttc-synth@1") is TTC_SYNTH
    assert TTC_SYNTH.label == "ttc-synth@1"
    # Changing the world's rendering or labels must come with a new benchmark version.
    assert TTC_SYNTH.world_version == WORLD_VERSION
    w = TTC_SYNTH.world
    assert (w.seed, w.num_recordings, w.duration_s, w.image_size, w.stereo) == (
        2019,
        600,
        20.0,
        64,
        True,
    )
    params = TTC_SYNTH.params()
    assert params["world"]["num_recordings"] == 600 and params["test_window_step"] == 1


def test_unknown_benchmark_and_version_are_named():
    with pytest.raises(KeyError, match="did you mean ttc-synth"):
        get_benchmark("ttc-synht")
    with pytest.raises(KeyError, match="not version 7"):
        get_benchmark("ttc-synth@7")


def test_a_changed_world_version_is_refused():
    stale = dataclasses.replace(TTC_SYNTH, world_version=WORLD_VERSION - 1)
    with pytest.raises(RuntimeError, match="not be comparable"):
        stale.check_world_version()


@pytest.fixture
def tiny_benchmark(monkeypatch):
    tiny = DataBenchmark(
        name="tiny-synth",
        version=3,
        world=SyntheticWorld(seed=5, num_recordings=10, duration_s=8.0, image_size=16),
        world_version=WORLD_VERSION,
        val_fraction=0.2,
        test_fraction=0.3,
        split_seed=4,
        test_window_step=1,
    )
    monkeypatch.setitem(BENCHMARKS, tiny.name, tiny)
    assert bench_mod.get_benchmark("tiny-synth") is tiny
    return tiny


def test_datamodule_takes_the_benchmark_world_and_split(tiny_benchmark):
    dm = ClipDataModule(
        benchmark="tiny-synth", num_frames=2, image_size=16, window_step=3, eval_window_step=3
    )
    ref = ClipDataModule(
        world=tiny_benchmark.world,
        num_frames=2,
        image_size=16,
        val_fraction=0.2,
        test_fraction=0.3,
        split_seed=4,
    )
    dm.prepare_data()
    assert dm.split_names() == ref.split_names()
    assert {k: len(v) for k, v in dm.split_names().items()} == {"train": 5, "val": 2, "test": 3}
    # Training and validation follow the given steps; the test split scores every window.
    assert len(dm.windows("test")) == len(ref.windows("test"))
    assert len(dm.windows("val")) < len(ref.windows("val"))
    assert dm.hparams.benchmark == "tiny-synth" and dm.hparams.world is None


def test_datamodule_refuses_a_second_source_or_another_split(tiny_benchmark):
    with pytest.raises(ValueError, match="one data source"):
        ClipDataModule(benchmark="tiny-synth", world=tiny_benchmark.world)
    with pytest.raises(ValueError, match="fixes the split; do not set test_fraction"):
        ClipDataModule(benchmark="tiny-synth", test_fraction=0.5)
