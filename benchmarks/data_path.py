"""Training-loop clips/s of ttczoo's data path against the paper's, and bytes on disk per window.

    python benchmarks/data_path.py [--image-sizes 224,112] [--workers 0,2] [--batch-size 8]
                                   [--num-frames 6] [--model resnet8|vgg16|none] [--seconds 15]
                                   [--recordings 8]

Both paths train the same model on the same windows of one synthetic world (generated into the
cache at each image size, left camera only), with the same batch, shuffling and augmentation:
a horizontal flip with p = 0.5 per window, every frame alike, and no stereo pairs on either side
(the paper used them too; leaving them out on both keeps the samples equal).

- ``paper``: the paper's data path. The world's training windows are written to an ``.h5`` in
  its layout (``rgb (N, F, H, W, 3)`` uint8, so each frame is stored F times; uncompressed, one
  HDF5 chunk per window, as ``window_reading.py --h5-from-world`` writes it). A ``Dataset``
  opens the file once per worker, reads ``rgb[i]``, turns each frame into a PIL image, flips it
  in PIL, applies ``ToTensor`` and ``Normalize`` (ImageNet mean/std) per frame and stacks them:
  float32 clips leave the loader.
- ``ttczoo``: :class:`~ttczoo.data.datamodule.ClipDataModule` on the recordings (frames stored
  once, memory-mapped), flipping uint8 clips; the batch is normalised in one pass by
  :meth:`~ttczoo.models.spec.InputSpec.normalize` (the backbone's input step, here with the same
  ImageNet mean/std) inside the timed loop.

Every batch then takes one training step of the model (forward, the head's loss, backward, SGD
step); ``--model none`` times the data paths alone (ttczoo's batches are still normalised).
Each setting is warmed up for a few batches (worker start-up, first file reads), then timed for
``--seconds``. Per image size the script also prints what one clip costs in each stage (medians,
timed in the main process, with torch's default threads as the 0-worker loop has them). Bytes
per window: the ``.h5`` file's size over its windows, against the frame files the ttczoo loader
reads (``left.npy`` of the training recordings) over the same windows.
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import PIL
import torch
from PIL import Image
from torch.utils.data import DataLoader, Dataset, default_collate
from torchvision import transforms
from window_reading import write_h5_from

from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.transforms import train_transform
from ttczoo.models import create_model
from ttczoo.models.spec import IMAGENET_MEAN, IMAGENET_STD, InputSpec
from ttczoo.world.synthetic import SyntheticWorld

WARMUP_BATCHES = 2
DURATION_S = 20.0
MODELS = {
    "resnet8": "ResNet-8 (RGB) + concat + regression",
    "vgg16": "VGG-16 + concat + regression",
    "none": "none (data path only)",
}

Step = Callable[[torch.Tensor, torch.Tensor], None]


class PaperWindows(Dataset):
    """The paper's training windows: an ``.h5`` window file, flipped and normalised per frame in
    PIL.

    Args:
        path: ``.h5`` file in the paper's layout (``rgb``, ``labels``).
        flip_p: Probability of flipping a window horizontally (all its frames alike).

    Each item is a dict: ``clip`` (F, 3, H, W) float32, normalised; ``ttc_s`` float32.
    """

    def __init__(self, path: Path, *, flip_p: float = 0.5) -> None:
        self.path, self.flip_p = Path(path), flip_p
        with h5py.File(self.path, "r") as f:
            self.labels = np.asarray(f["labels"][()], dtype=np.float32)
        self.to_tensor = transforms.ToTensor()
        self.normalize = transforms.Normalize(IMAGENET_MEAN, IMAGENET_STD)
        self._rgb, self._pid = None, None

    def __len__(self) -> int:
        return len(self.labels)

    def read(self, index: int) -> np.ndarray:
        """Window `index`'s frames, (F, H, W, 3) uint8: one chunk of the file."""
        if self._pid != os.getpid():  # a handle inherited through fork is not safe to use
            self._rgb, self._pid = h5py.File(self.path, "r")["rgb"], os.getpid()
        return self._rgb[index]

    @staticmethod
    def images(frames: np.ndarray, flip: bool) -> list[Image.Image]:
        images = [Image.fromarray(frame) for frame in frames]
        if flip:
            images = [image.transpose(Image.Transpose.FLIP_LEFT_RIGHT) for image in images]
        return images

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        images = self.images(self.read(index), random.random() < self.flip_p)
        clip = torch.stack([self.normalize(self.to_tensor(image)) for image in images])
        return {"clip": clip, "ttc_s": torch.tensor(self.labels[index])}


@dataclass(frozen=True)
class DataPath:
    """One data path at one image size: its loader and how its batches become model input."""

    loader: DataLoader
    to_input: Callable[[torch.Tensor], torch.Tensor]


def imagenet_spec(image_size: int) -> InputSpec:
    return InputSpec((image_size, image_size), mean=IMAGENET_MEAN, std=IMAGENET_STD)


def ttczoo_path(data: ClipDataModule, image_size: int) -> DataPath:
    return DataPath(data.train_dataloader(), imagenet_spec(image_size).normalize)


def paper_path(h5: Path, *, batch_size: int, workers: int) -> DataPath:
    loader = DataLoader(
        PaperWindows(h5),
        batch_size=batch_size,
        shuffle=True,
        num_workers=workers,
        persistent_workers=workers > 0,  # as ClipDataModule: no worker restarts between epochs
    )
    return DataPath(loader, lambda clip: clip)


def training_step(model: str, image_size: int, num_frames: int, target_mean: float) -> Step:
    """One SGD step of a fresh `model` (seeded: both paths start from the same weights)."""
    if model == "none":
        return lambda clip, ttc_s: None
    torch.manual_seed(0)
    backbone_args = {"image_size": image_size}
    if model == "resnet8":
        backbone_args["in_channels"] = 3  # RGB, as the paper's frames: both paths feed 3 channels
    net = create_model(
        model, "concat", "regression", num_frames=num_frames, backbone_args=backbone_args
    )
    net.set_target_mean(target_mean)
    net.train()
    optimizer = torch.optim.SGD(net.parameters(), lr=1e-3)

    def step(clip: torch.Tensor, ttc_s: torch.Tensor) -> None:
        loss = net.head.loss(net(clip), ttc_s - net.target_mean)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    return step


def batches(loader: DataLoader) -> Iterator[dict]:
    """The loader's batches, epoch after epoch."""
    while True:
        yield from loader


def clips_per_second(path: DataPath, step: Step, seconds: float) -> float:
    """Clips/s of the training loop over `path`, after WARMUP_BATCHES untimed batches."""
    count, start = 0, None
    for k, batch in enumerate(batches(path.loader)):
        step(path.to_input(batch["clip"]), batch["ttc_s"])
        if k + 1 == WARMUP_BATCHES:
            start = time.perf_counter()
        elif start is not None:
            count += len(batch["ttc_s"])
            if time.perf_counter() - start >= seconds:
                return count / (time.perf_counter() - start)
    raise AssertionError("unreachable: batches() never ends")


def median_ms(work: Callable[[int], object], items: Iterable[int]) -> float:
    """Median milliseconds of ``work(i)`` over `items` (robust to another process's bursts)."""
    times = []
    for i in items:
        start = time.perf_counter()
        work(i)
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def stage_costs(
    h5: Path, data: ClipDataModule, image_size: int, step: Step | None, batch_size: int
) -> dict[str, dict[str, float]]:
    """Milliseconds per clip of each stage of both paths (and of `step`, when given), in this
    process (flipped clips)."""
    paper, ours = PaperWindows(h5), data.dataset("train")
    picks = np.random.default_rng(0).permutation(len(paper))[: 4 * batch_size]
    frames = {i: paper.read(i) for i in picks}
    images = {i: paper.images(frames[i], flip=True) for i in picks}
    tensors = {i: [paper.to_tensor(image) for image in images[i]] for i in picks}
    clips = {i: torch.from_numpy(ours.read_clip(i)).permute(0, 3, 1, 2) for i in picks}
    flip = train_transform(flip_p=1.0)
    batch = torch.stack([clips[i] for i in picks[:batch_size]])
    normalize = imagenet_spec(image_size).normalize
    ttc_s = torch.zeros(batch_size)
    paper_items = [paper[i] for i in picks[:batch_size]]
    our_items = [ours[i] for i in picks[:batch_size]]
    costs = {
        "paper": {
            "h5 read": median_ms(paper.read, picks),
            "PIL + flip": median_ms(lambda i: paper.images(frames[i], flip=True), picks),
            "ToTensor": median_ms(lambda i: [paper.to_tensor(m) for m in images[i]], picks),
            "Normalize": median_ms(lambda i: [paper.normalize(t) for t in tensors[i]], picks),
            "collate": median_ms(lambda _: default_collate(paper_items), range(4)) / batch_size,
        },
        "ttczoo": {
            "memmap read": median_ms(ours.read_clip, picks),
            "flip": median_ms(lambda i: flip(clips[i]).contiguous(), picks),
            "collate": median_ms(lambda _: default_collate(our_items), range(4)) / batch_size,
            "normalize": median_ms(lambda _: normalize(batch), range(4)) / batch_size,
        },
    }
    if step is not None:
        step_ms = median_ms(lambda _: step(normalize(batch), ttc_s), range(2)) / batch_size
        costs["model"] = {"step (incl. normalize)": step_ms}
    return costs


def recording_bytes(data: ClipDataModule) -> int:
    """Bytes of the frame files the training loader reads: the training recordings' left camera
    (frames stored once, as ``.npy``)."""
    train = set(data.split_names()["train"])
    return sum(
        (r.path / "left.npy").stat().st_size for r in data.source.recordings() if r.name in train
    )


def measure_size(size: int, args: argparse.Namespace) -> tuple[list[tuple], list[str]]:
    """Table rows (size, workers, paper clips/s, ttczoo clips/s) and notes of one image size."""
    world = SyntheticWorld(
        seed=0, num_recordings=args.recordings, duration_s=DURATION_S, image_size=size, stereo=False
    )
    world.generate()
    data_args = dict(num_frames=args.num_frames, batch_size=args.batch_size, stereo=False)
    data = ClipDataModule(world, **data_args)
    windows = len(data.windows("train"))

    def fresh_step() -> Step:
        return training_step(args.model, size, args.num_frames, data.target_mean)

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        h5 = write_h5_from(data, Path(tmp) / "train.h5", max_windows=windows)
        h5_bytes = h5.stat().st_size
        for workers in args.workers:
            paper = paper_path(h5, batch_size=args.batch_size, workers=workers)
            paper_rate = clips_per_second(paper, fresh_step(), args.seconds)
            del paper  # its workers end here, not during the next measurement
            ttczoo = ttczoo_path(ClipDataModule(world, **data_args, num_workers=workers), size)
            ttczoo_rate = clips_per_second(ttczoo, fresh_step(), args.seconds)
            del ttczoo
            rows.append((size, workers, paper_rate, ttczoo_rate))
        step = fresh_step() if args.model != "none" else None
        costs = stage_costs(h5, data, size, step, args.batch_size)
    train = len(data.split_names()["train"])
    npy_bytes = recording_bytes(data)
    notes = [
        f"{size} px: {train} training recordings, {windows} training windows, "
        f"{windows / (train * world.num_frames):.0%} of their frames end one",
        f"  bytes/window: paper .h5 {h5_bytes / windows:,.0f} ({h5_bytes / 2**20:.0f} MiB), "
        f"ttczoo recordings {npy_bytes / windows:,.0f} ({npy_bytes / 2**20:.0f} MiB); "
        f"ttczoo/paper {npy_bytes / h5_bytes:.3f} (1/N = {1 / args.num_frames:.3f})",
    ]
    for name, stages in costs.items():
        parts = ", ".join(f"{stage} {ms:.2f}" for stage, ms in stages.items())
        total = f" (sum {sum(stages.values()):.2f})" if len(stages) > 1 else ""
        notes.append(f"  ms/clip {name}: {parts}{total}")
    return rows, notes


def parse_ints(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected integers separated by commas, got {text!r}"
        ) from None
    if min(values) < 0:
        raise argparse.ArgumentTypeError(f"expected non-negative integers, got {text!r}")
    return values


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--image-sizes", type=parse_ints, default=[224, 112])
    parser.add_argument("--workers", type=parse_ints, default=[0, 2])
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--num-frames", type=int, default=6)
    parser.add_argument("--model", choices=list(MODELS), default="resnet8")
    parser.add_argument("--seconds", type=float, default=15.0, help="timed seconds per setting")
    parser.add_argument("--recordings", type=int, default=8, help="recordings of the world")
    args = parser.parse_args()
    if min(args.image_sizes) < 16:
        parser.error("--image-sizes must be at least 16 px (the synthetic world's smallest)")
    if args.model == "vgg16" and min(args.image_sizes) < 32:
        parser.error("--model vgg16 needs --image-sizes of at least 32 px")
    if args.batch_size < 1 or args.num_frames < 1 or args.recordings < 2 or args.seconds <= 0:
        parser.error("--batch-size, --num-frames must be >= 1, --recordings >= 2, --seconds > 0")

    started, load_before = time.perf_counter(), os.getloadavg()[0]
    rows, notes = [], []
    for size in args.image_sizes:
        size_rows, size_notes = measure_size(size, args)
        rows += size_rows
        notes += size_notes
    print(
        f"data path: training-loop clips/s, model {MODELS[args.model]}"
        + (", SGD step per batch" if args.model != "none" else "")
        + f", batch {args.batch_size}, {args.num_frames} frames, flip p=0.5 per window, no stereo "
        f"pairs; {WARMUP_BATCHES} warm-up batches, then {args.seconds:g} s per setting"
    )
    print(
        f"machine: {os.cpu_count()} CPUs, torch {torch.__version__} "
        f"({torch.get_num_threads()} threads), h5py {h5py.__version__}, Pillow {PIL.__version__}; "
        f"load average {load_before:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
    )
    print(
        f"world: synthetic v3, seed 0, {args.recordings} recordings x {DURATION_S:g} s, left "
        "camera, one world per image size; .h5: uncompressed, one chunk per window"
    )
    print(f"{'size':>5} {'workers':>8} {'paper':>9} {'ttczoo':>9} {'ttczoo/paper':>13}")
    for size, workers, paper, ours in rows:
        print(f"{size:>5} {workers:>8} {paper:>9.1f} {ours:>9.1f} {ours / paper:>13.2f}")
    for note in notes:
        print(note)
    print(f"total {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
