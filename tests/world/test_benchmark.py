"""Named data benchmarks: ttc-synth's definition, and the Benchmark source that fixes world and
split (its test split scores every window, whatever the data module's eval_window_step)."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

from tests.world.helpers import TINY_WORLD
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.sources import WindowRule
from ttczoo.publish import source_from_config
from ttczoo.world import WORLD_VERSION, Benchmark
from ttczoo.world.benchmark import (
    BENCHMARKS,
    TTC_SYNTH,
    TTC_SYNTH_V2,
    DataBenchmark,
    benchmark_names,
    get_benchmark,
)

RULE = WindowRule(num_frames=2, frame_stride=1, horizon_s=6.0, fps=10.0)


def test_ttc_synth_1_stays_defined_on_world_version_2():
    assert get_benchmark("ttc-synth@1") is TTC_SYNTH
    assert TTC_SYNTH.label == "ttc-synth@1" and "ttc-synth" in benchmark_names()
    # The v1 zoo entries' figures reproduce only on the very same world: same cache key.
    assert TTC_SYNTH.world_version == 2 and TTC_SYNTH.world.version == 2
    assert TTC_SYNTH.world.cache_key() == "f7260f83ca41"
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


def test_ttc_synth_2_is_the_default_with_a_held_out_style():
    assert (
        get_benchmark("ttc-synth") is TTC_SYNTH_V2 and get_benchmark("ttc-synth@2") is TTC_SYNTH_V2
    )
    assert TTC_SYNTH_V2.world_version == WORLD_VERSION == TTC_SYNTH_V2.world.version
    held_out = TTC_SYNTH_V2.held_out
    assert held_out is not None and held_out.version == WORLD_VERSION
    # The held-out style is a place never seen in training.
    assert not set(held_out.environments) & set(TTC_SYNTH_V2.world.environments)
    assert held_out.seed != TTC_SYNTH_V2.world.seed
    assert TTC_SYNTH_V2.params()["held_out"] == held_out.params()


def test_unknown_benchmark_and_version_are_named():
    with pytest.raises(KeyError, match="did you mean ttc-synth"):
        get_benchmark("ttc-synht")
    with pytest.raises(KeyError, match="defines ttc-synth@1, ttc-synth@2, not version 7"):
        get_benchmark("ttc-synth@7")
    with pytest.raises(KeyError, match=r"unknown benchmark 'nope'.*known: ttc-synth"):
        Benchmark("nope")  # refused at construction, not when the data is first read


def test_a_changed_world_version_is_refused(monkeypatch):
    # defined on version 3, but its world renders version 2
    stale = dataclasses.replace(TTC_SYNTH, name="stale", world_version=WORLD_VERSION)
    with pytest.raises(RuntimeError, match="not be comparable"):
        stale.check_world_version()
    monkeypatch.setitem(BENCHMARKS, stale.label, stale)
    with pytest.raises(RuntimeError, match=r"benchmark stale@1 was defined on .* version"):
        Benchmark("stale")


def test_the_benchmark_source_is_a_name_and_fixes_its_split():
    source = Benchmark()
    assert source.name == "ttc-synth" and source.definition is TTC_SYNTH_V2
    assert source.world is TTC_SYNTH_V2.world
    assert Benchmark("ttc-synth", held_out=True).world is TTC_SYNTH_V2.held_out
    with pytest.raises(ValueError, match="ttc-synth@1 has no held-out style"):
        Benchmark("ttc-synth@1", held_out=True)
    assert source.config() == {
        "class_path": "ttczoo.world.benchmark.Benchmark",
        "init_args": {"name": "ttc-synth", "held_out": False, "render_size": None},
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
        # the same recordings, every one of them test (the split is not part of the cache key)
        held_out=dataclasses.replace(TINY_WORLD, val_fraction=0.0, test_fraction=0.0),
    )
    monkeypatch.setitem(BENCHMARKS, tiny.label, tiny)
    return tiny


def test_the_held_out_style_is_all_test_and_keeps_the_training_statistics(tiny_benchmark):
    source = Benchmark("tiny-synth", held_out=True)
    source.prepare()
    names = tiny_benchmark.held_out.recording_names()
    assert source.split_names() == {"train": [], "val": [], "test": names}
    assert len(source.windows("train", RULE, with_targets_only=True)) == 0
    assert len(source.windows("val", RULE, with_targets_only=True)) == 0
    everything = tiny_benchmark.held_out.windows("all", RULE, with_targets_only=True)
    test = source.windows("test", RULE, with_targets_only=True)
    assert test.end_frame.tolist() == everything.end_frame.tolist() and len(test) > 0
    # the constant baseline is the benchmark's training mean, not the held-out data's
    assert source.target_stats(RULE) == tiny_benchmark.world.target_stats(RULE)
    assert "held-out style" in source.describe()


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
        "init_args": {
            "name": "tiny-synth",
            "held_out": False,
            "render_size": None,
        },
    }


def test_a_benchmark_rendered_at_another_size_has_the_same_windows(tiny_benchmark):
    own = Benchmark("tiny-synth")
    larger = Benchmark("tiny-synth", render_size=24)
    assert own.at_size(24) == larger and larger.at_size(16) == own
    assert Benchmark("tiny-synth", render_size=16).world is tiny_benchmark.world
    assert larger.world.image_size == 24 and not larger.world.stereo  # the left camera only
    assert own.world.stereo and own.world is tiny_benchmark.world
    assert larger.world.cache_key() != own.world.cache_key()
    # The held-out style is rendered alike.
    assert Benchmark("tiny-synth", held_out=True, render_size=24).world.image_size == 24
    larger.prepare()
    for split in ("train", "val", "test"):
        a = own.windows(split, RULE, with_targets_only=False)
        b = larger.windows(split, RULE, with_targets_only=False)
        assert a.end_frame.tolist() == b.end_frame.tolist()
        assert a.recording.tolist() == b.recording.tolist()
        np.testing.assert_array_equal(a.ttc_s, b.ttc_s)  # NaN: no target, in both
        np.testing.assert_array_equal(a.observed_s, b.observed_s)
    assert larger.split_names() == own.split_names()
    assert larger.target_stats(RULE) == own.target_stats(RULE)
    frames = larger.frames()
    item = ClipDataModule(larger, num_frames=2).dataset("test")[0]
    assert tuple(item["clip"].shape[-2:]) == (24, 24)
    assert "rendered at 24 px" in larger.describe()
    assert frames is not None
    with pytest.raises(ValueError, match="at least 16 px"):
        Benchmark("tiny-synth", render_size=8)
    with pytest.raises(TypeError, match="whole number of pixels"):
        Benchmark("tiny-synth", render_size=24.5)
    assert source_from_config(larger.config()) == larger


def test_a_benchmark_can_fix_a_test_step(monkeypatch, tiny_benchmark):
    every_2nd = dataclasses.replace(tiny_benchmark, name="tiny-2", test_window_step=2)
    monkeypatch.setitem(BENCHMARKS, every_2nd.label, every_2nd)
    test = Benchmark("tiny-2").windows("test", RULE, with_targets_only=False)
    stepped = every_2nd.world.windows(
        "test", dataclasses.replace(RULE, window_step=2), with_targets_only=False
    )
    assert test.end_frame.tolist() == stepped.end_frame.tolist()
