"""The synthetic near-collision world: hallways, pedestrians, a platform with a stereo camera.

It produces ttczoo recordings (and, for the annotation pipeline, the released data's raw format),
so everything runs on a fresh machine with no dataset:

    SyntheticWorld ──simulate──► WorldRecording ──render──► frames ──generate──► recordings
    Benchmark("ttc-synth")   a fixed world and split that zoo entries report on
"""

from ttczoo.world.benchmark import Benchmark, get_benchmark
from ttczoo.world.synthetic import WORLD_VERSION, SyntheticWorld

__all__ = ["WORLD_VERSION", "Benchmark", "SyntheticWorld", "get_benchmark"]
