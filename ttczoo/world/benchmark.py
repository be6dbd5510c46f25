"""Named, versioned data benchmarks: a fixed world and split that every zoo entry reports on.

``ttc-synth`` is the synthetic near-collision benchmark: a fixed ``SyntheticWorld`` (seed,
recordings, length, resolution, stereo), split by recording with a fixed seed, and a test split
that scores every window. Its version changes whenever its numbers would: the world version it
was defined on is part of it, and ``check_world_version`` refuses a world that has changed since.

    ClipDataModule(Benchmark("ttc-synth"), num_frames=6)     # or in a config:
    data: {source: {class_path: Benchmark, init_args: {name: ttc-synth}}}
"""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ttczoo.data.sources import ClipSource, Split, WindowRule
from ttczoo.data.windows import WindowIndex
from ttczoo.world.synthetic import WORLD_VERSIONS, SyntheticWorld

if TYPE_CHECKING:  # torch: not for world generation's worker processes
    from ttczoo.data.dataset import FrameReader

__all__ = ["BENCHMARKS", "Benchmark", "DataBenchmark", "benchmark_names", "get_benchmark"]


@dataclass(frozen=True)
class DataBenchmark:
    """A fixed data set and split to compare models on.

    Args:
        name: Registry name, e.g. ``ttc-synth``.
        version: Bumped whenever the windows or their targets change.
        world: The synthetic world with its split by recording (generated on first use).
        world_version: World version the benchmark was defined on (its world's ``version``).
        test_window_step: Every k-th end frame of the test recordings is scored (1: all),
            whatever the data module's ``eval_window_step``.
        description: One line for tables.
        held_out: A second world in a style never seen in training (every recording is
            test); ``Benchmark(name, held_out=True)`` scores it.
    """

    name: str
    version: int
    world: SyntheticWorld
    world_version: int
    test_window_step: int = 1
    description: str = ""
    held_out: SyntheticWorld | None = None

    @property
    def label(self) -> str:
        """``name@version``, as zoo manifests cite it."""
        return f"{self.name}@{self.version}"

    def check_world_version(self) -> None:
        """Refuse to run on a world whose rendering or labels changed since the definition."""
        worlds = [self.world] + ([self.held_out] if self.held_out is not None else [])
        if self.world_version not in WORLD_VERSIONS or any(
            w.version != self.world_version for w in worlds
        ):
            raise RuntimeError(
                f"benchmark {self.label} was defined on synthetic world version "
                f"{self.world_version}; this ttczoo renders versions "
                f"{', '.join(map(str, WORLD_VERSIONS))} and its world is version "
                f"{self.world.version}, so its numbers would not be comparable; define a new "
                "benchmark version (ttczoo/world/benchmark.py)"
            )

    def params(self) -> dict:
        """JSON-ready description (stored in zoo manifests)."""
        return {
            "name": self.name,
            "version": self.version,
            "world": self.world.params(),
            "world_version": self.world_version,
            "val_fraction": self.world.val_fraction,
            "test_fraction": self.world.test_fraction,
            "split_seed": self.world.split_seed,
            "test_window_step": self.test_window_step,
        } | ({"held_out": self.held_out.params()} if self.held_out is not None else {})


TTC_SYNTH = DataBenchmark(
    name="ttc-synth",
    version=1,
    # Most recordings go to test: the error of a model's MAE is set by the number of distinct
    # test recordings (windows of one recording are strongly correlated), and 48 of them gave a
    # standard error of 0.04 s for the difference of two models (benchmarks/zoo_reproduce.py).
    world=SyntheticWorld(
        seed=2019,
        num_recordings=600,
        duration_s=20.0,
        image_size=64,
        stereo=True,
        max_people=5,
        version=2,
        val_fraction=0.05,
        test_fraction=0.6,
        split_seed=0,
    ),
    world_version=2,
    test_window_step=1,
    description="synthetic hallways, 600 recordings x 20 s at 64 px; test = 360 recordings",
)

TTC_SYNTH_V2 = DataBenchmark(
    name="ttc-synth",
    version=2,
    # World version 3 (people who change pace, stop, turn, walk in groups, avoid the robot or
    # not, step out of doors; a robot that stops and sways; imaging effects) in corridors and
    # open halls. Test: 840 recordings, so that the MAE difference of two methods on the same
    # windows has a standard error near 0.01 s (benchmarks/benchmark_resolution.py: 0.004-0.013);
    # train: 1155 recordings, 3,228 near collisions. Held out: outdoor walkways, never in training.
    world=SyntheticWorld(
        seed=2026,
        num_recordings=2100,
        duration_s=20.0,
        image_size=64,
        stereo=True,
        environments=("corridor", "open_hall"),
        val_fraction=0.05,
        test_fraction=0.4,
        split_seed=0,
    ),
    world_version=3,
    test_window_step=1,
    description="world v3 corridors and halls, 2100 recordings x 20 s at 64 px; test = 840",
    held_out=SyntheticWorld(
        seed=2027,
        num_recordings=240,
        duration_s=20.0,
        image_size=64,
        stereo=False,
        environments=("walkway",),
        val_fraction=0.0,
        test_fraction=0.0,
    ),
)

#: Every benchmark by ``name@version``; a bare name means its newest version.
BENCHMARKS: dict[str, DataBenchmark] = {b.label: b for b in (TTC_SYNTH, TTC_SYNTH_V2)}


def benchmark_names() -> list[str]:
    return sorted({label.partition("@")[0] for label in BENCHMARKS})


def get_benchmark(name: str) -> DataBenchmark:
    """The benchmark called ``name`` (its newest version) or ``name@version``."""
    base, _, version = str(name).partition("@")
    versions = {b.version: b for b in BENCHMARKS.values() if b.name == base}
    if not versions:
        close = difflib.get_close_matches(base, benchmark_names(), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise KeyError(f"unknown benchmark {name!r}{hint} (known: {', '.join(benchmark_names())})")
    if not version:
        return versions[max(versions)]
    if not version.isdigit() or int(version) not in versions:
        known = ", ".join(versions[v].label for v in sorted(versions))
        raise KeyError(f"benchmark {name!r}: this ttczoo defines {known}, not version {version}")
    return versions[int(version)]


@dataclass(frozen=True)
class Benchmark(ClipSource):
    """A named benchmark as a data source: its world, its split, its test windows.

    Args:
        name: ``ttc-synth`` (its newest version) or ``name@version``; ``benchmark_names()``
            lists them.
        held_out: Score the benchmark's held-out style instead: every one of its recordings is
            test, train and val are empty, and the target statistics (the constant baseline)
            stay those of the benchmark's own training split.
        render_size: Render the benchmark's recordings at this square size instead of its own
            (None): the same people, paths, labels, split and windows, so that a net reading
            more pixels is scored on the windows the others are; generated into a cache of its
            own on first use, with the left camera only (``ttc-synth@2`` at 112 px takes
            15 GB so), so the data's ``stereo`` option has no right camera to draw there. (Not
            ``image_size``: a config switching ``data.source`` from a ``SyntheticWorld`` would
            carry that world's value over.)
    """

    name: str = "ttc-synth"
    held_out: bool = False
    render_size: int | None = None

    def __post_init__(self) -> None:
        self.definition.check_world_version()  # also refuses an unknown name, listing the known
        if self.held_out and self.definition.held_out is None:
            raise ValueError(f"benchmark {self.definition.label} has no held-out style")
        size = self.render_size
        if size is not None and (isinstance(size, bool) or not isinstance(size, int)):
            raise TypeError(f"render_size must be a whole number of pixels, got {size!r}")
        self.world  # noqa: B018 - builds the rendered world: a size it cannot take fails now

    @property
    def definition(self) -> DataBenchmark:
        return get_benchmark(self.name)

    @property
    def world(self) -> SyntheticWorld:
        """The world the windows come from (the held-out one with ``held_out``), rendered at
        ``render_size``."""
        return self._rendered(self.definition.held_out if self.held_out else self.definition.world)

    def _rendered(self, world: SyntheticWorld) -> SyntheticWorld:
        if self.render_size is None or self.render_size == world.image_size:
            return world
        return dataclasses.replace(world, image_size=self.render_size, stereo=False)

    def at_size(self, image_size: int) -> Benchmark:
        """This benchmark rendered at ``image_size`` px (itself at its own size): the same
        windows, for a net whose input is that size."""
        own = image_size == self.definition.world.image_size
        return dataclasses.replace(self, render_size=None if own else int(image_size))

    def _split(self, split: Split) -> Split:
        # The held-out world has no val or test share: all its recordings are in "train",
        # its "test" is empty.
        if not self.held_out:
            return split
        return {"test": "all", "all": "all"}.get(split, "test")

    def prepare(self) -> None:
        self.world.prepare()

    def split_names(self) -> dict[str, list[str]]:
        if self.held_out:
            return {"train": [], "val": [], "test": self.world.recording_names()}
        return self.world.split_names()

    def recording_names(self) -> list[str]:
        return self.world.recording_names()

    def recordings(self):
        """The world's recordings (for methods that read their ground truth)."""
        return self.world.recordings()

    def unlabelled(self) -> list[str]:
        return self.world.unlabelled()

    def windows(self, split: Split, rule: WindowRule, *, with_targets_only: bool) -> WindowIndex:
        if split == "test":
            rule = dataclasses.replace(rule, window_step=self.definition.test_window_step)
        return self.world.windows(self._split(split), rule, with_targets_only=with_targets_only)

    def frames(self) -> FrameReader:
        return self.world.frames()

    def target_stats(self, rule: WindowRule) -> tuple[float, float]:
        # The benchmark's own training split, read from the rendering in use (labels do not
        # depend on it), so that a larger rendering needs no second world on disk.
        return self._rendered(self.definition.world).target_stats(rule)

    def describe(self) -> str:
        style = " (held-out style)" if self.held_out else ""
        size = f" rendered at {self.render_size} px" if self.render_size is not None else ""
        return f"benchmark {self.definition.label}{style}{size}: {self.world.describe()}"
