"""The synthetic world: deterministic recordings, generation into the cache, the world as a
data source (its split is not part of the world)."""

from __future__ import annotations

import dataclasses
import json
import pickle
import shutil

import numpy as np
import pytest

from tests.world.helpers import TINY_WORLD
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.recordings import Recording, is_complete_recording
from ttczoo.data.sources import WindowRule, split_recordings
from ttczoo.publish import source_from_config
from ttczoo.world import WORLD_VERSION, SyntheticWorld

SMALL = {"image_size": 16, "duration_s": 3.0}
RULE = WindowRule(num_frames=2, frame_stride=1, horizon_s=6.0, fps=10.0)


def _frames(world: SyntheticWorld, sim, camera: str = "left", count: int = 12) -> np.ndarray:
    out = []
    for k, frame in enumerate(world.render(sim, camera)):
        out.append(frame)
        if k + 1 == count:
            break
    return np.stack(out)


def test_same_seed_same_recording_and_independent_of_num_recordings():
    a = SyntheticWorld(seed=3, num_recordings=2, **SMALL)
    b = SyntheticWorld(seed=3, num_recordings=7, **SMALL)
    sa, sb = a.simulate(1), b.simulate(1)
    np.testing.assert_array_equal(sa.near_collision, sb.near_collision)
    np.testing.assert_array_equal(sa.positions, sb.positions)
    np.testing.assert_array_equal(sa.boxes, sb.boxes)
    np.testing.assert_array_equal(_frames(a, sa), _frames(b, sb))
    other = SyntheticWorld(seed=4, num_recordings=2, **SMALL)
    assert not np.array_equal(_frames(a, sa), _frames(other, other.simulate(1)))
    assert not np.array_equal(_frames(a, sa), _frames(a, a.simulate(0)))


def test_near_collisions_in_some_recordings_not_all():
    world = SyntheticWorld(seed=0, image_size=16, duration_s=20.0)
    counts = [int(world.simulate(i).near_collision.sum()) for i in range(8)]
    assert any(c > 0 for c in counts) and any(c == 0 for c in counts)


def test_right_camera_differs_and_labels_are_shared(tmp_path):
    world = SyntheticWorld(seed=2, num_recordings=1, image_size=16, duration_s=2.0)
    sim = world.simulate(0)
    left, right = _frames(world, sim, "left"), _frames(world, sim, "right")
    assert left.shape == right.shape and not np.array_equal(left, right)
    rec = Recording(world.generate(tmp_path / "w", progress=False, workers=1) / "rec_0000")
    assert rec.cameras == ("left", "right")
    np.testing.assert_array_equal(rec.labels, sim.near_collision)
    mono = dataclasses.replace(world, stereo=False)
    rec = Recording(mono.generate(tmp_path / "m", progress=False, workers=1) / "rec_0000")
    assert rec.cameras == ("left",) and not (rec.path / "right.npy").exists()
    np.testing.assert_array_equal(rec.frames("left", range(12)), left)
    with pytest.raises(ValueError, match="camera must be 'left' or 'right'"):
        next(world.render(sim, "middle"))


def test_generate_writes_complete_recordings_and_reuses_them(tmp_path, monkeypatch):
    monkeypatch.setenv("TTCZOO_HOME", str(tmp_path))
    world = SyntheticWorld(seed=5, num_recordings=2, image_size=16, duration_s=2.0)
    assert world.default_root() == tmp_path / "worlds" / f"synth-{world.cache_key()}"
    root = world.generate(progress=False, workers=1)
    assert root == world.default_root()
    meta = json.loads((root / "dataset.json").read_text())
    assert meta["cache_key"] == world.cache_key() and meta["world_version"] == WORLD_VERSION
    assert meta["recordings"] == ["rec_0000", "rec_0001"] and meta["params"] == world.params()
    for i, name in enumerate(meta["recordings"]):
        rec = Recording(root / name)
        sim = world.simulate(i)
        assert rec.num_frames == 20 and rec.height == rec.width == 16 and rec.fps == 10.0
        np.testing.assert_array_equal(rec.labels, sim.near_collision)
        np.testing.assert_allclose(rec.min_distance_m, sim.min_distance_m, atol=1e-4)
        gt = rec.ground_truth()
        for key in ("positions", "distances", "boxes", "visibility", "in_view"):
            np.testing.assert_array_equal(gt[key], getattr(sim, key))
        assert rec.meta["extra"]["num_people"] == len(sim.people)
        assert rec.meta["extra"]["world_version"] == WORLD_VERSION
        assert rec.meta["source"] == f"synthetic-world:{world.cache_key()}"

    calls = []
    original = SyntheticWorld.render

    def counting(self, sim, camera="left"):
        calls.append((sim.index, camera))
        return original(self, sim, camera)

    monkeypatch.setattr(SyntheticWorld, "render", counting)
    assert world.generate(progress=False) == root
    assert calls == []  # complete: nothing re-rendered
    shutil.rmtree(root / "rec_0001")
    world.generate(progress=False, workers=1)
    assert calls == [(1, "left"), (1, "right")]  # resumed: only the missing one
    with pytest.raises(ValueError, match="another world"):
        dataclasses.replace(world, seed=6).generate(root, progress=False)


@pytest.mark.slow  # two spawned worker processes import torch: seconds
def test_worker_processes_render_what_one_process_renders(tmp_path):
    """The default path (a process pool) against the serial one, on a second's worth."""
    world = SyntheticWorld(seed=5, num_recordings=2, image_size=16, duration_s=1.0)
    pooled = world.generate(tmp_path / "pool", progress=False, workers=2)
    serial = world.generate(tmp_path / "serial", progress=False, workers=1)
    for name in ("rec_0000", "rec_0001"):
        a, b = Recording(pooled / name), Recording(serial / name)
        for camera in ("left", "right"):
            np.testing.assert_array_equal(a.frames(camera, range(10)), b.frames(camera, range(10)))
        np.testing.assert_array_equal(a.labels, b.labels)


def test_failure_mid_generation_leaves_no_complete_folder(tmp_path, monkeypatch):
    world = SyntheticWorld(seed=0, num_recordings=2, image_size=16, duration_s=2.0, stereo=False)
    original = SyntheticWorld.render

    def failing(self, sim, camera="left"):
        for k, frame in enumerate(original(self, sim, camera)):
            if sim.index == 1 and k == 5:
                raise RuntimeError("disk full")
            yield frame

    monkeypatch.setattr(SyntheticWorld, "render", failing)
    with pytest.raises(RuntimeError, match="disk full"):
        world.generate(tmp_path, progress=False, workers=1)  # the patch lives in this process
    assert is_complete_recording(tmp_path / "rec_0000")
    assert not (tmp_path / "dataset.json").exists()
    leftovers = [p for p in tmp_path.iterdir() if p.name != "rec_0000"]
    assert not any(is_complete_recording(p) for p in leftovers)


def test_cache_key_is_stable_and_covers_fields():
    a, b = SyntheticWorld(), SyntheticWorld()
    assert a.cache_key() == b.cache_key() and len(a.cache_key()) == 12
    keys = {
        a.cache_key(),
        SyntheticWorld(seed=1).cache_key(),
        SyntheticWorld(image_size=64).cache_key(),
        SyntheticWorld(stereo=False).cache_key(),
        SyntheticWorld(platform_speed_mps=(0.3, 1.0)).cache_key(),
        SyntheticWorld(horizon_s=4.0).cache_key(),
    }
    assert len(keys) == 6


def test_the_split_is_not_part_of_the_world():
    world = SyntheticWorld(seed=3, num_recordings=5)
    resplit = dataclasses.replace(world, val_fraction=0.3, test_fraction=0.4, split_seed=9)
    assert resplit.cache_key() == world.cache_key()
    assert resplit.params() == world.params() and resplit.default_root() == world.default_root()
    assert not {"val_fraction", "test_fraction", "split_seed", "_cache"} & set(world.params())
    assert world.params()["platform_speed_mps"] == [0.2, 1.5]  # JSON-ready
    assert resplit != world  # as sources they differ: they split the recordings differently


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"image_size": 4}, "image_size must be at least 16 px, got 4"),
        ({"num_recordings": -1}, "num_recordings and max_people must be >= 0"),
        ({"duration_s": 0.0}, "duration_s, fps and horizon_s must be positive"),
        ({"walking_speed_mps": (1.0, 0.5)}, "walking_speed_mps must be a range"),
        ({"hallway_width_m": (1.5, 3.0)}, "hallway_width_m must start at 2 m"),
        ({"version": 1}, "version must be one of 2, 3, got 1"),
        ({"version": 2, "react_p": 0.1, "imaging": False}, "react_p, imaging are knobs of world"),
        (
            {"environments": ("corridor", "moon")},
            r"environments must be .*got \['corridor', 'moon'\]",
        ),
        ({"environments": ()}, "environments must be a non-empty choice"),
        ({"stop_p": 1.5}, r"stop_p must be a probability in \[0, 1\]"),
        ({"encounter_rate_hz": -1.0}, "encounter_rate_hz must be >= 0"),
        ({"lens_distortion": 0.2}, "lens_distortion must be at most 0.07"),
        ({"lateral_offset_m": (1.0, 0.5)}, "lateral_offset_m must be a range"),
    ],
)
def test_bad_fields_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SyntheticWorld(**kwargs)


def test_version_2_keeps_its_parameters_and_cache_key():
    """Version 2's knobs and key are what they were before version 3 existed."""
    old = SyntheticWorld(version=2)
    assert old.cache_key() == "a06062e44769"  # the default world of ttczoo before version 3
    assert "react_p" not in old.params() and "version" not in old.params()
    new = SyntheticWorld()
    assert new.version == 3 and new.params()["version"] == 3
    assert new.cache_key() != SyntheticWorld(react_p=0.1).cache_key()


def test_a_version_3_recording_says_how_it_was_made():
    world = SyntheticWorld(seed=4, image_size=32, duration_s=6.0, environments=("open_hall",))
    sim = world.simulate(1)
    summary = sim.summary()
    assert summary["environment"] == "open_hall" and sim.hallway.environment == "open_hall"
    assert set(summary["camera_sway_deg"]) == {"yaw", "pitch", "roll"}
    assert summary["imaging"] is not None and summary["lens_k1"] <= 0
    assert sim.ground_truth()["camera_rotation"].shape == (sim.num_frames, 3, 3)
    from ttczoo.world.people import KINDS

    assert sim.people and {p.kind for p in sim.people} <= set(KINDS)
    frames = np.stack(list(world.render(sim)))
    assert frames.shape == (sim.num_frames, 32, 32, 3) and frames.dtype == np.uint8
    again = np.stack(list(world.render(world.simulate(1))))
    np.testing.assert_array_equal(frames, again)  # deterministic, imaging noise included


# ------------------------------------------------------------------------ the world as a source


def test_the_world_is_a_source_split_by_recording(world_home, monkeypatch):
    world = dataclasses.replace(TINY_WORLD, val_fraction=0.2, test_fraction=0.3, split_seed=1)
    monkeypatch.setattr(SyntheticWorld, "render", lambda *a: pytest.fail("rendered again"))
    world.prepare()  # generated once for the session: found complete
    names = world.recording_names()
    assert names == [f"rec_{i:04d}" for i in range(6)]
    split = world.split_names()
    assert split == split_recordings(names, val_fraction=0.2, test_fraction=0.3, seed=1)
    for name in ("train", "val", "test"):
        windows = world.windows(name, RULE, with_targets_only=False)
        assert {names[r] for r in windows.recording} == set(split[name])
    assert world.frames().cameras(0) == ("left", "right")
    assert world.describe().startswith(f"synthetic world {world.cache_key()} (seed 5): 6 rec")


def test_the_world_serves_a_data_module(world_home):
    data = ClipDataModule(TINY_WORLD, num_frames=2, batch_size=4)
    data.prepare_data()
    data.setup("fit")
    batch = next(iter(data.train_dataloader()))
    assert batch["clip"].shape == (4, 2, 3, 16, 16)
    assert data.target_mean == pytest.approx(float(np.mean(data.windows("train").ttc_s)))
    assert data.hparams["source"]["class_path"] == "ttczoo.world.synthetic.SyntheticWorld"


def test_config_round_trip():
    world = dataclasses.replace(TINY_WORLD, walking_speed_mps=(0.6, 1.2), split_seed=2)
    config = world.config()
    assert config["class_path"] == "ttczoo.world.synthetic.SyntheticWorld"
    assert config["init_args"]["walking_speed_mps"] == [0.6, 1.2]  # JSON-ready
    assert config["init_args"]["split_seed"] == 2 and "_cache" not in config["init_args"]
    json.dumps(config)
    again = source_from_config(config)
    assert again == world and again.cache_key() == world.cache_key()
    assert source_from_config({"class_path": "SyntheticWorld", "init_args": {}}) == SyntheticWorld()


def test_the_world_pickles_without_its_opened_recordings(world_home):
    world = dataclasses.replace(TINY_WORLD, split_seed=2)  # the same recordings, split anew
    split = world.split_names()
    assert world._cache["recordings"]
    copy = pickle.loads(pickle.dumps(world))
    assert copy._cache == {} and copy == world and copy.split_names() == split
