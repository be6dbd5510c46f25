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

from ttczoo.data.dataset import FrameReader
from ttczoo.data.sources import ClipSource, Split, WindowRule
from ttczoo.data.windows import WindowIndex
from ttczoo.world.synthetic import WORLD_VERSION, SyntheticWorld

__all__ = ["BENCHMARKS", "Benchmark", "DataBenchmark", "benchmark_names", "get_benchmark"]


@dataclass(frozen=True)
class DataBenchmark:
    """A fixed data set and split to compare models on.

    Args:
        name: Registry name, e.g. ``ttc-synth``.
        version: Bumped whenever the windows or their targets change.
        world: The synthetic world with its split by recording (generated on first use).
        world_version: ``WORLD_VERSION`` the benchmark was defined on.
        test_window_step: Every k-th end frame of the test recordings is scored (1: all),
            whatever the data module's ``eval_window_step``.
        description: One line for tables.
    """

    name: str
    version: int
    world: SyntheticWorld
    world_version: int
    test_window_step: int = 1
    description: str = ""

    @property
    def label(self) -> str:
        """``name@version``, as zoo manifests cite it."""
        return f"{self.name}@{self.version}"

    def check_world_version(self) -> None:
        """Refuse to run on a world whose rendering or labels changed since the definition."""
        if self.world_version != WORLD_VERSION:
            raise RuntimeError(
                f"benchmark {self.label} was defined on synthetic world version "
                f"{self.world_version}, this ttczoo renders version {WORLD_VERSION}, so its "
                "numbers would not be comparable; define a new benchmark version "
                "(ttczoo/world/benchmark.py)"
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
        }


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
        val_fraction=0.05,
        test_fraction=0.6,
        split_seed=0,
    ),
    world_version=2,
    test_window_step=1,
    description="synthetic hallways, 600 recordings x 20 s at 64 px; test = 360 recordings",
)

BENCHMARKS: dict[str, DataBenchmark] = {TTC_SYNTH.name: TTC_SYNTH}


def benchmark_names() -> list[str]:
    return sorted(BENCHMARKS)


def get_benchmark(name: str) -> DataBenchmark:
    """The benchmark called ``name`` (``name@version`` must match its version)."""
    base, _, version = str(name).partition("@")
    if base not in BENCHMARKS:
        close = difflib.get_close_matches(base, BENCHMARKS, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise KeyError(f"unknown benchmark {name!r}{hint} (known: {', '.join(benchmark_names())})")
    bench = BENCHMARKS[base]
    if version and version != str(bench.version):
        raise KeyError(
            f"benchmark {name!r}: this ttczoo defines {bench.label}, not version {version}"
        )
    return bench


@dataclass(frozen=True)
class Benchmark(ClipSource):
    """A named benchmark as a data source: its world, its split, its test windows.

    Args:
        name: ``ttc-synth`` (optionally ``@version``); ``benchmark_names()`` lists them.
    """

    name: str = "ttc-synth"

    def __post_init__(self) -> None:
        self.definition.check_world_version()  # also refuses an unknown name, listing the known

    @property
    def definition(self) -> DataBenchmark:
        return get_benchmark(self.name)

    @property
    def world(self) -> SyntheticWorld:
        return self.definition.world

    def prepare(self) -> None:
        self.world.prepare()

    def split_names(self) -> dict[str, list[str]]:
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
        return self.world.windows(split, rule, with_targets_only=with_targets_only)

    def frames(self) -> FrameReader:
        return self.world.frames()

    def target_stats(self, rule: WindowRule) -> tuple[float, float]:
        return self.world.target_stats(rule)

    def describe(self) -> str:
        return f"benchmark {self.definition.label}: {self.world.describe()}"
