"""Named data benchmarks: ttc-synth's definition, and the Benchmark source that fixes world and
split (its test split scores every window, whatever the data module's eval_window_step)."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

from tests.world.helpers import TINY_WORLD
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.sources import WindowRule
from ttczoo.publish import source_from_config
from ttczoo.world import WORLD_VERSION, Benchmark
from ttczoo.world.benchmark import (
    BENCHMARKS,
    TTC_SYNTH,
    DataBenchmark,
    benchmark_names,
    get_benchmark,
)

RULE = WindowRule(num_frames=2, frame_stride=1, horizon_s=6.0, fps=10.0)


def test_ttc_synth_is_fixed_and_defined_on_this_world_version():
    assert get_benchmark("ttc-synth") is TTC_SYNTH and get_benchmark("ttc-synth@1") is TTC_SYNTH
    assert TTC_SYNTH.label == "ttc-synth@1" and "ttc-synth" in benchmark_names()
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
    assert (w.val_fraction, w.test_fraction, w.split_seed) == (0.05, 0.6, 0)
    params = TTC_SYNTH.params()
    assert params["world"] == w.params() and params["test_window_step"] == 1
    assert (params["val_fraction"], params["test_fraction"], params["split_seed"]) == (0.05, 0.6, 0)


def test_unknown_benchmark_and_version_are_named():
    with pytest.raises(KeyError, match="did you mean ttc-synth"):
        get_benchmark("ttc-synht")
    with pytest.raises(KeyError, match="not version 7"):
        get_benchmark("ttc-synth@7")
    with pytest.raises(KeyError, match=r"unknown benchmark 'nope'.*known: ttc-synth"):
        Benchmark("nope")  # refused at construction, not when the data is first read


def test_a_changed_world_version_is_refused(monkeypatch):
    stale = dataclasses.replace(TTC_SYNTH, name="stale", world_version=WORLD_VERSION - 1)
    with pytest.raises(RuntimeError, match="not be comparable"):
        stale.check_world_version()
    monkeypatch.setitem(BENCHMARKS, stale.name, stale)
    with pytest.raises(RuntimeError, match=r"benchmark stale@1 was defined on .* version"):
        Benchmark("stale")


def test_the_benchmark_source_is_a_name_and_fixes_its_split():
    source = Benchmark()
    assert source.name == "ttc-synth" and source.definition is TTC_SYNTH
    assert source.world is TTC_SYNTH.world
    assert source.config() == {
        "class_path": "ttczoo.world.benchmark.Benchmark",
        "init_args": {"name": "ttc-synth"},
    }
    assert source_from_config(source.config()) == source
    assert source_from_config({"class_path": "Benchmark", "init_args": {}}) == source
    with pytest.raises(TypeError):
        Benchmark("ttc-synth", test_fraction=0.5)  # the split is the benchmark's
    assert pickle.loads(pickle.dumps(source)) == source


@pytest.fixture
def tiny_benchmark(monkeypatch, world_home):
    """A benchmark on the session's tiny world (already generated), with its own split."""
    tiny = DataBenchmark(
        name="tiny-synth",
        version=3,
        world=dataclasses.replace(TINY_WORLD, val_fraction=0.2, test_fraction=0.3, split_seed=4),
        world_version=WORLD_VERSION,
        test_window_step=1,
    )
    monkeypatch.setitem(BENCHMARKS, tiny.name, tiny)
    return tiny


def test_a_benchmark_takes_its_world_and_split(tiny_benchmark):
    source = Benchmark("tiny-synth@3")
    source.prepare()
    world = tiny_benchmark.world
    assert source.recording_names() == world.recording_names()
    assert source.split_names() == world.split_names()
    assert {k: len(v) for k, v in source.split_names().items()} == {"train": 3, "val": 1, "test": 2}
    assert source.target_stats(RULE) == world.target_stats(RULE)
    assert source.unlabelled() == []
    assert source.describe().startswith("benchmark tiny-synth@3: synthetic world ")


def test_the_test_split_scores_every_window_whatever_the_eval_step(tiny_benchmark):
    world = tiny_benchmark.world
    data = ClipDataModule(Benchmark("tiny-synth"), num_frames=2, window_step=3, eval_window_step=3)
    ref = ClipDataModule(world, num_frames=2)
    data.prepare_data()
    assert data.split_names() == ref.split_names()
    # Training and validation follow the given steps; the test split scores every window.
    assert len(data.windows("test")) == len(ref.windows("test"))
    assert len(data.windows("val")) < len(ref.windows("val"))
    assert len(data.windows("train")) < len(ref.windows("train"))
    assert len(data.dataset("test")) == len(ref.windows("test"))
    assert data.hparams["source"] == {
        "class_path": "ttczoo.world.benchmark.Benchmark",
        "init_args": {"name": "tiny-synth"},
    }


def test_a_benchmark_can_fix_a_test_step(monkeypatch, tiny_benchmark):
    every_2nd = dataclasses.replace(tiny_benchmark, name="tiny-2", test_window_step=2)
    monkeypatch.setitem(BENCHMARKS, every_2nd.name, every_2nd)
    test = Benchmark("tiny-2").windows("test", RULE, with_targets_only=False)
    stepped = every_2nd.world.windows(
        "test", dataclasses.replace(RULE, window_step=2), with_targets_only=False
    )
    assert test.end_frame.tolist() == stepped.end_frame.tolist()
