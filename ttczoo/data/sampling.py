"""The training order and its randomness as pure functions of (seed, epoch, position).

    epoch e ──ResumableShuffle(seed)──► (window index, sample seed), from position p on
    (window index, sample seed) ──SeededSamples──► the dataset's item, augmented under that seed

A run killed after ``k`` batches of epoch ``e`` and resumed serves batch ``k`` of epoch ``e``
next, augmented exactly as the uninterrupted run would have: nothing depends on the global RNG,
on how many worker processes draw samples, on the loader prefetching ahead, or on what else
consumed random numbers in between. Evaluation under DDP uses :func:`eval_sampler`, which deals
one process's batches to the ranks, so every window is forecast once, in the batch it would be
in one process: summed metrics and predictions equal the single-process ones.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sized
from typing import Any

import torch
from torch.utils.data import Dataset, DistributedSampler

__all__ = ["EvalBatches", "ResumableShuffle", "SeededSamples", "eval_sampler", "run_seed"]


def run_seed() -> int:
    """The run's seed: the one ``seed_everything`` set (the CLI always sets one), else a draw
    from torch's global RNG (so an unseeded run still differs from the next)."""
    seed = os.environ.get("PL_GLOBAL_SEED")
    return int(seed) if seed is not None else int(torch.randint(2**31 - 1, ()).item())


class ResumableShuffle(DistributedSampler):
    """A seeded shuffle of ``dataset`` per epoch (this rank's share under DDP) that yields
    ``(index, sample_seed)`` and can start mid-epoch.

    The order of epoch ``e`` is a permutation drawn from ``seed + e``, padded and dealt out to
    the ranks as ``DistributedSampler`` does; each position also gets its own sample seed drawn
    from the same generator. ``start`` skips the first samples of
    one epoch (a resumed run's finished batches); ``set_epoch`` to another epoch clears it, and
    ``len`` stays the whole share, so the loop's batch count is that of a full epoch.

    Args:
        dataset: The training dataset (sized).
        seed: The run's seed.
        num_replicas, rank: The DDP world size and this rank (1 and 0 outside DDP).
    """

    def __init__(self, dataset: Sized, *, seed: int, num_replicas: int = 1, rank: int = 0) -> None:
        super().__init__(
            dataset, num_replicas=num_replicas, rank=rank, shuffle=True, seed=seed, drop_last=False
        )
        self.start = 0

    def resume_at(self, epoch: int, start: int) -> None:
        """Serve epoch ``epoch`` from its sample ``start`` on (this rank's positions)."""
        self.epoch, self.start = epoch, start

    def set_epoch(self, epoch: int) -> None:
        if epoch != self.epoch:
            self.start = 0  # the skip belongs to the epoch it was recorded in
        super().set_epoch(epoch)

    def __iter__(self) -> Iterator[tuple[int, int]]:
        generator = torch.Generator()
        generator.manual_seed(self.seed + self.epoch)
        order = torch.randperm(len(self.dataset), generator=generator)
        if not len(order):
            return
        # Padded to a whole share per rank as DistributedSampler pads: the first ones again.
        order = order.repeat(-(-self.total_size // len(order)))[: self.total_size]
        seeds = torch.randint(2**62, (self.total_size,), generator=generator)
        first = self.rank + self.start * self.num_replicas
        for position in range(first, self.total_size, self.num_replicas):
            yield int(order[position]), int(seeds[position])


class SeededSamples(Dataset):
    """``dataset[index]`` drawn under torch's RNG seeded with the sample's own seed (what the
    augmentations draw from), leaving the caller's RNG as it was."""

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def __getitem__(self, key: tuple[int, int]) -> Any:
        index, seed = key
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            return self.dataset[index]


class EvalBatches(DistributedSampler):
    """Evaluation under DDP: one process's batches, in order, dealt to the ranks in turn.

    Every window is on exactly one rank (no padding), and every batch holds the very windows it
    holds in one process, so the forecasts are one process's bit for bit (a kernel's rounding may
    depend on the batch it is given). Ranks may get a batch more than others, which evaluation
    allows. With fewer batches than ranks, single windows are dealt in turn instead, so that no
    rank is left without one (Lightning refuses an empty loader on one rank). A
    DistributedSampler, so that Lightning keeps it.
    """

    def __init__(self, dataset: Sized, *, num_replicas: int, rank: int, batch_size: int) -> None:
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=False)
        n = len(dataset)
        if -(-n // batch_size) < num_replicas:
            self.indices = list(range(rank, n, num_replicas))
        else:
            stride = num_replicas * batch_size
            self.indices = [
                i
                for start in range(rank * batch_size, n, stride)
                for i in range(start, min(start + batch_size, n))
            ]
        self.num_samples = self.total_size = len(self.indices)

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices)

    def __len__(self) -> int:
        return len(self.indices)


def eval_sampler(dataset: Sized, *, num_replicas: int, rank: int, batch_size: int) -> EvalBatches:
    """The evaluation sampler of ``rank`` under DDP (:class:`EvalBatches`)."""
    return EvalBatches(dataset, num_replicas=num_replicas, rank=rank, batch_size=batch_size)
