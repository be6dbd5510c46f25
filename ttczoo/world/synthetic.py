"""The synthetic near-collision world: the default data set, generated on first use.

A platform carrying a stereo camera is pushed down an indoor hallway while pedestrians walk
towards it, across, ahead of it or stand about. Every recording is planned so that near
collisions (a person in view closer than 1 m) come at least one horizon apart, which spreads the
time-to-collision targets evenly over 0.1 ... 6 s.

    SyntheticWorld ──simulate(i)──► WorldRecording (scene, paths, per-frame ground truth)
                   ──render(sim)──► frames, one camera at a time
                   ──generate()───► root/rec_0000 … (ttczoo recordings) + dataset.json
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing
import os
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from ttczoo.cache import ttczoo_home
from ttczoo.data.errors import DataError
from ttczoo.data.partial import die_with_parent, exclusive, kill_workers, sigterm_as_exit
from ttczoo.data.recordings import (
    RecordingWriteError,
    RecordingWriter,
    find_recordings,
    is_complete_recording,
    remove_partial_recordings,
)
from ttczoo.data.sources import RecordingSource
from ttczoo.task import FPS, HORIZON_S
from ttczoo.world.frames import render_v3
from ttczoo.world.people import body_track, draw_body, track_colours
from ttczoo.world.plan import sample_people, sample_scene
from ttczoo.world.render import HallwayRenderer
from ttczoo.world.scenario import plan_scenario
from ttczoo.world.scene import ENVIRONMENTS
from ttczoo.world.truth import (
    NEAR_COLLISION_M,
    STEREO_BASELINE_M,
    WorldRecording,
    near_collision_labels,
    simulate_people,
)

__all__ = [
    "WORLD_VERSION",
    "WORLD_VERSIONS",
    "NEAR_COLLISION_M",
    "STEREO_BASELINE_M",
    "SyntheticWorld",
    "WorldRecording",
    "near_collision_labels",
    "simulate_people",
]

#: The newest world version (the default); part of the cache key. A version, once released,
#: renders and labels as it did: older ones stay selectable with ``version``.
WORLD_VERSION = 3
#: Versions this ttczoo renders.
WORLD_VERSIONS = (2, 3)
#: Fields of a data source, not of the world: the split of its recordings (and a cache).
_SOURCE_FIELDS = ("val_fraction", "test_fraction", "split_seed", "_cache")
#: Knobs of version 3 only (version 2 leaves them out of its parameters and cache key).
_V3_FIELDS = (
    "version",
    "environments",
    "encounter_rate_hz",
    "lateral_offset_m",
    "react_p",
    "stop_p",
    "turn_p",
    "group_p",
    "late_entry_p",
    "obstacle_p",
    "robot_stop_rate_hz",
    "heading_weave_deg",
    "floor_jitter_deg",
    "lens_distortion",
    "imaging",
)
MARKER = "dataset.json"


@dataclass(frozen=True)
class SyntheticWorld(RecordingSource):
    """A deterministic synthetic near-collision data set, and a data source: its recordings are
    generated into the cache on first use and split by recording.

    Args:
        seed: World seed; recording ``i`` depends only on ``(seed, i)`` and the fields below.
        num_recordings: Recordings to generate.
        duration_s: Length of each recording.
        fps: Frame rate.
        image_size: Width and height of the square images.
        stereo: Also render the right camera (0.12 m to the right).
        max_people: Most pedestrians in one recording (default 5 in version 2, 20 in version 3).
        horizon_s: Forecast horizon; planned near collisions are at least this far apart.
        platform_speed_mps: Range of the platform's mean speed.
        walking_speed_mps: Range of the pedestrians' walking speed.
        hallway_width_m: Range of hallway widths.
        val_fraction: Share of recordings for validation (not part of the world: its cache key
            leaves the split out).
        test_fraction: Share of recordings for test.
        split_seed: Seed of the split.
        version: World version: 3 (default) or 2 (the world of ``ttc-synth`` version 1: planned
            near collisions, constant-speed walkers, a steady camera; the knobs below are
            version 3's and must keep their defaults with it).
        environments: Places drawn per recording: ``corridor``, ``open_hall``, ``walkway``.
        encounter_rate_hz: Planned encounters with the robot per second of recording.
        lateral_offset_m: Range of the planned lateral offset of an encounter from the robot's
            path (uniform; under about 1 m is a near collision unless someone swerves).
        react_p: Share of people who avoid the robot (the others walk on as planned).
        stop_p: Share of walkers who stop for a while.
        turn_p: Share of walkers who change lanes on the way.
        group_p: Share of encounters with a companion walking abreast.
        late_entry_p: Share of encounters who step out of a door, a side corridor or from behind
            an obstacle rather than walk in from afar.
        obstacle_p: Share of recordings with pillars, cabinets, benches or planters.
        robot_stop_rate_hz: How often the robot stops.
        heading_weave_deg: Largest heading weave of the camera (steering).
        floor_jitter_deg: Largest pitch and roll jitter from the floor, at 1 m/s.
        lens_distortion: Largest barrel distortion, as OpenCV's ``-k1`` (at most 0.07: beyond,
            a one-term barrel folds the image corners of a 91-degree lens back).
        imaging: Draw an imaging style per recording (motion blur, auto-exposure, gamma, colour
            cast, sensor noise, JPEG compression); False records the clean render.
    """

    seed: int = 0
    num_recordings: int = 24
    duration_s: float = 30.0
    fps: float = FPS
    image_size: int = 112
    stereo: bool = True
    max_people: int | None = None
    horizon_s: float = HORIZON_S
    platform_speed_mps: tuple[float, float] = (0.2, 1.5)
    walking_speed_mps: tuple[float, float] = (0.5, 1.8)
    hallway_width_m: tuple[float, float] = (2.4, 5.0)
    version: int = WORLD_VERSION
    environments: tuple[str, ...] = ENVIRONMENTS
    encounter_rate_hz: float = 0.6
    lateral_offset_m: tuple[float, float] = (0.0, 2.0)
    react_p: float = 0.6
    stop_p: float = 0.15
    turn_p: float = 0.2
    group_p: float = 0.25
    late_entry_p: float = 0.35
    obstacle_p: float = 0.6
    robot_stop_rate_hz: float = 1 / 30
    heading_weave_deg: float = 4.0
    floor_jitter_deg: float = 1.0
    lens_distortion: float = 0.06
    imaging: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.max_people is None:  # each version's own default (part of the cache key)
            object.__setattr__(self, "max_people", 5 if self.version == 2 else 20)
        if self.version not in WORLD_VERSIONS:
            raise ValueError(
                f"version must be one of {', '.join(map(str, WORLD_VERSIONS))}, got {self.version}"
            )
        if self.version == 2:
            changed = [
                f.name
                for f in dataclasses.fields(SyntheticWorld)
                if f.name in _V3_FIELDS[1:] and getattr(self, f.name) != f.default
            ]
            if changed:
                raise ValueError(
                    f"{', '.join(changed)} are knobs of world version 3; version 2 has none of them"
                )
        unknown = sorted(set(self.environments) - set(ENVIRONMENTS))
        if unknown or not self.environments:
            raise ValueError(
                f"environments must be a non-empty choice of {', '.join(ENVIRONMENTS)}, "
                f"got {list(self.environments)}"
            )
        for name in ("react_p", "stop_p", "turn_p", "group_p", "late_entry_p", "obstacle_p"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(
                    f"{name} must be a probability in [0, 1], got {getattr(self, name)}"
                )
        for name in (
            "encounter_rate_hz",
            "robot_stop_rate_hz",
            "heading_weave_deg",
            "floor_jitter_deg",
            "lens_distortion",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.lens_distortion > 0.07:
            raise ValueError(f"lens_distortion must be at most 0.07, got {self.lens_distortion}")
        lo, hi = self.lateral_offset_m
        if not 0 <= lo <= hi:
            raise ValueError(f"lateral_offset_m must be a range 0 <= low <= high, got {lo, hi}")
        if self.num_recordings < 0 or self.max_people < 0:
            raise ValueError("num_recordings and max_people must be >= 0")
        if not (self.duration_s > 0 and self.fps > 0 and self.horizon_s > 0):
            raise ValueError("duration_s, fps and horizon_s must be positive")
        if self.image_size < 16:
            raise ValueError(f"image_size must be at least 16 px, got {self.image_size}")
        for name in ("platform_speed_mps", "walking_speed_mps", "hallway_width_m"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"{name} must be a range (low, high) with 0 < low <= high")
        if self.hallway_width_m[0] < 2.0:
            raise ValueError("hallway_width_m must start at 2 m or more (people need room)")

    @property
    def num_frames(self) -> int:
        return int(round(self.duration_s * self.fps))

    @property
    def cameras(self) -> tuple[str, ...]:
        return ("left", "right") if self.stereo else ("left",)

    def params(self) -> dict:
        """The world's fields (not the split) as JSON-ready values (version 2: its own only)."""
        skip = _SOURCE_FIELDS + (_V3_FIELDS if self.version == 2 else ())
        return {
            f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
            for f in dataclasses.fields(SyntheticWorld)
            if f.name not in skip
        }

    def prepare(self) -> None:
        self.generate()

    def recording_paths(self) -> list[Path]:
        return find_recordings(self.generate())  # returns at once when the cache is complete

    def describe(self) -> str:
        text = f"synthetic world {self.cache_key()} (seed {self.seed})"
        return f"{text}: {super().describe()}" if "recordings" in self._cache else text

    def cache_key(self) -> str:
        """12 hex digits identifying the fields and the world version."""
        blob = json.dumps({"world_version": self.version, **self.params()}, sort_keys=True)
        return hashlib.sha1(blob.encode()).hexdigest()[:12]

    def default_root(self) -> Path:
        return ttczoo_home() / "worlds" / f"synth-{self.cache_key()}"

    def simulate(self, index: int) -> WorldRecording:
        """Plan recording ``index`` and compute its ground truth (no pixels)."""
        if self.version >= 3:
            return self._simulate_v3(index)
        rng = np.random.default_rng([self.seed, index])
        hall, cam, platform = sample_scene(rng, self)
        people = sample_people(rng, self, hall, cam, platform)
        return simulate_people(
            hall=hall,
            camera=cam,
            platform=platform,
            people=people,
            num_frames=self.num_frames,
            fps=self.fps,
            seed=self.seed,
            index=index,
        )

    def _simulate_v3(self, index: int) -> WorldRecording:
        rng = np.random.default_rng([self.seed, index, 3])
        plan = plan_scenario(rng, self)
        return simulate_people(
            hall=plan.hallway,
            camera=plan.camera,
            platform=plan.robot,
            people=plan.people,
            num_frames=self.num_frames,
            fps=self.fps,
            seed=self.seed,
            index=index,
            rotations=plan.robot.camera_rotations(np.arange(self.num_frames) / self.fps),
            lens_k1=plan.lens_k1,
            obstacles=plan.obstacles,
            imaging=plan.imaging,
            version=3,
        )

    def render(self, sim: WorldRecording, camera: str = "left") -> Iterator[np.ndarray]:
        """Yield the frames of ``camera`` (``left`` or ``right``) as (H, W, 3) uint8 RGB."""
        if sim.version >= 3:
            yield from render_v3(sim, camera)
            return
        cam = sim.camera_for(camera)
        renderer = HallwayRenderer(sim.hallway, cam)
        tracks = [body_track(p, sim.times_s, cam, sim.ego_z_m, sim.hallway) for p in sim.people]
        colours = [
            track_colours(p, tr, sim.hallway, renderer.far_colour, renderer.vignette_map)
            for p, tr in zip(sim.people, tracks)
        ]
        depth = np.array([tr.depth_m for tr in tracks]).reshape(len(tracks), sim.num_frames)
        rng = np.random.default_rng([sim.seed, sim.index, 1 + (camera == "right")])
        size = cam.image_size
        # Sensor noise: random windows into one larger noise field (drawing fresh Gaussian noise
        # every frame would cost more than the rendering).
        bank = np.round(rng.standard_normal((2 * size, 2 * size, 3)) * sim.hallway.noise_std)
        bank = bank.astype(np.int16)
        offsets = rng.integers(0, size + 1, (sim.num_frames, 2))
        for k in range(sim.num_frames):
            img = renderer.background(float(sim.ego_z_m[k]))
            for i in np.argsort(-depth[:, k], kind="stable"):  # far to near: correct occlusion
                draw_body(img, tracks[i], k, colours[i])
            oy, ox = offsets[k]
            yield cv2.add(img, bank[oy : oy + size, ox : ox + size], dtype=cv2.CV_8U)

    def generate(
        self, root: Path | str | None = None, *, progress: bool = True, workers: int | None = None
    ) -> Path:
        """Write the recordings into ``root`` (default ``default_root()``) and return it.

        Returns at once when ``root/dataset.json`` marks a complete generation of this world;
        recordings already complete are kept (an interrupted generation resumes). ``workers``
        processes render in parallel (default: one per CPU, at most 8; 1 renders in-process).

        Nothing half-made is left: one process generates into ``root`` at a time (a second
        waits for the first and then finds the world made); an error, Ctrl-C or SIGTERM ends
        the workers and removes their unfinished recordings; the workers die with their parent
        however it ends (``kill -9`` too), and what a killed run left is removed by the next.
        """
        root = Path(root) if root is not None else self.default_root()
        names = [f"rec_{i:04d}" for i in range(self.num_recordings)]
        if self._generated(root, names):
            return root
        with exclusive(root), sigterm_as_exit():
            if self._generated(root, names):  # another process made it while we waited
                return root
            remove_partial_recordings(root)  # a killed run's: we hold the folder's lock
            todo = [i for i, n in enumerate(names) if not is_complete_recording(root / n)]
            try:
                self._write_all(root, names, todo, progress=progress, workers=workers)
            except BaseException:
                remove_partial_recordings(root)  # the workers are gone: theirs are stale
                raise
            self._write_marker(root, names)
        return root

    def _generated(self, root: Path, names: list[str]) -> bool:
        marker = root / MARKER
        if not marker.is_file():
            return False
        meta = json.loads(marker.read_text())
        if meta.get("cache_key") != self.cache_key():
            raise DataError(
                f"{marker} describes another world (cache key {meta.get('cache_key')}, "
                f"expected {self.cache_key()})",
                hint="use an empty folder for this world",
            )
        return all(is_complete_recording(root / n) for n in names)

    def _write_all(
        self, root: Path, names: list[str], todo: list[int], *, progress: bool, workers: int | None
    ) -> None:
        if workers is None:
            workers = min(os.cpu_count() or 1, 8)
        workers = max(1, min(workers, len(todo)))
        bar = tqdm(
            total=len(todo),
            desc=f"synthetic world {self.cache_key()}",
            unit="rec",
            disable=not progress,
        )
        with bar:
            if workers == 1:
                for i in todo:
                    self._write(i, root / names[i])
                    bar.update()
                return
            # spawn, not fork: a child forked from a process whose OpenCV/OpenMP thread pools
            # are already running can deadlock in its first parallel call (seen with cv2).
            ctx = multiprocessing.get_context("spawn")
            pool = ProcessPoolExecutor(
                workers, mp_context=ctx, initializer=die_with_parent, initargs=(os.getpid(),)
            )
            try:
                futures = [pool.submit(_write_recording, self, i, root / names[i]) for i in todo]
                for future in as_completed(futures):
                    future.result()
                    bar.update()
            except BaseException:
                kill_workers(pool)  # now, not after the recordings in progress are done
                raise
            pool.shutdown()

    def _write_marker(self, root: Path, names: list[str]) -> None:
        marker = root / MARKER
        meta = {
            "world_version": self.version,
            "cache_key": self.cache_key(),
            "params": self.params(),
            "recordings": names,
        }
        tmp = marker.with_name(f"{MARKER}.tmp")
        try:
            tmp.write_text(json.dumps(meta, indent=2))
            os.replace(tmp, marker)  # written last: its presence means the generation is complete
        except OSError as e:
            tmp.unlink(missing_ok=True)
            raise RecordingWriteError(
                e.errno, f"synthetic world {root}: writing {MARKER} failed: {e.strerror or e}"
            ) from e

    def _write(self, index: int, path: Path) -> None:
        """Simulate, render and write recording ``index`` (atomically) to ``path``."""
        sim = self.simulate(index)
        size = self.image_size
        with RecordingWriter(
            path,
            num_frames=sim.num_frames,
            height=size,
            width=size,
            cameras=self.cameras,
            fps=self.fps,
            source=f"synthetic-world:{self.cache_key()}",
            extra={"world_version": self.version, **sim.summary()},
        ) as writer:
            for camera in self.cameras:
                for k, frame in enumerate(self.render(sim, camera)):
                    writer.write_frame(camera, k, frame)
            writer.set_labels(sim.near_collision, sim.min_distance_m)
            writer.set_ground_truth(**sim.ground_truth())


def _write_recording(world: SyntheticWorld, index: int, path: Path) -> None:
    # Module-level so that worker processes can run it; one OpenCV thread per worker process.
    cv2.setNumThreads(1)
    world._write(index, path)
