"""The training order as a function of (seed, epoch, position) (ttczoo/data/sampling.py) and the
data module's resume state: a resumed epoch serves the batches the uninterrupted one would have,
augmented alike, whatever the worker count; DDP ranks share an epoch and evaluation exactly."""

from __future__ import annotations

import itertools

import pytest
import torch

from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.sampling import ResumableShuffle, eval_sampler
from ttczoo.data.sources import Recordings

# Augmentations that draw per clip: what a resumed epoch must draw alike.
AUGMENTED = {"flip_p": 0.5, "colour_jitter": 0.3, "crop_scale": 0.7, "frame_jitter_p": 0.3}


@pytest.fixture
def source(tiny_recordings) -> Recordings:
    return Recordings(str(tiny_recordings), val_fraction=0.2, test_fraction=0.2)


def _epoch(data: ClipDataModule, epoch: int, batches: int = 5) -> list[dict[str, torch.Tensor]]:
    """The first ``batches`` training batches of ``epoch``."""
    loader = data.train_dataloader()
    loader.sampler.set_epoch(epoch)  # what Lightning does at each epoch start
    return list(itertools.islice(loader, batches))


def _same(a: list[dict], b: list[dict]) -> bool:
    return len(a) == len(b) and all(
        torch.equal(x[k], y[k]) for x, y in zip(a, b) for k in ("clip", "recording", "end_frame")
    )


def test_the_order_is_the_seed_s_and_the_epoch_s_and_can_start_mid_epoch():
    dataset = list(range(23))
    full = list(ResumableShuffle(dataset, seed=7))
    assert sorted(i for i, _ in full) == dataset  # each once
    assert full == list(ResumableShuffle(dataset, seed=7))
    assert full != list(ResumableShuffle(dataset, seed=8))
    later = ResumableShuffle(dataset, seed=7)
    later.set_epoch(1)
    assert list(later) != full
    resumed = ResumableShuffle(dataset, seed=7)
    resumed.resume_at(0, 10)
    resumed.set_epoch(0)  # the same epoch: the skip holds
    assert list(resumed) == full[10:] and len(resumed) == len(full)
    resumed.set_epoch(1)  # the next epoch starts at its beginning
    assert list(resumed) == list(later)


def test_ddp_ranks_share_each_epoch_and_evaluation_gives_every_window_once():
    dataset = list(range(11))
    ranks = [ResumableShuffle(dataset, seed=3, num_replicas=2, rank=r) for r in (0, 1)]
    served = [list(r) for r in ranks]
    assert len(served[0]) == len(served[1]) == 6  # padded to even shares, as DistributedSampler
    assert {i for share in served for i, _ in share} == set(dataset)
    # A rank's resumed share is the tail of its own share.
    ranks[1].resume_at(0, 2)
    assert list(ranks[1]) == served[1][2:]
    shares = [list(eval_sampler(dataset, num_replicas=2, rank=r, batch_size=3)) for r in (0, 1)]
    assert sorted(shares[0] + shares[1]) == dataset  # no window twice: sums equal one process's
    # one process's batches (0-2, 3-5, 6-8, 9-10) dealt in turn: each batch as one process has it
    assert shares == [[0, 1, 2, 6, 7, 8], [3, 4, 5, 9, 10]]
    # fewer batches than ranks: single windows dealt in turn, none of the ranks left empty
    small = [list(eval_sampler(range(3), num_replicas=2, rank=r, batch_size=4)) for r in (0, 1)]
    assert small == [[0, 2], [1]]
    assert [
        len(eval_sampler(dataset, num_replicas=3, rank=r, batch_size=4)) for r in (0, 1, 2)
    ] == [4, 4, 3]


def test_a_resumed_epoch_serves_the_remaining_batches_augmented_alike(source):
    data = ClipDataModule(source, num_frames=3, batch_size=4, **AUGMENTED)
    data.train_seed = 11
    epoch1 = _epoch(data, 1, batches=6)
    resumed = ClipDataModule(source, num_frames=3, batch_size=4, **AUGMENTED)
    resumed.load_state_dict({"train_seed": 11, "epoch": 1, "batches_done": 3})
    assert _same(_epoch(resumed, 1, batches=3), epoch1[3:])
    assert not _same(_epoch(data, 2, batches=6), epoch1)  # another epoch, another order


def test_augmentation_does_not_depend_on_workers_or_the_global_rng(source):
    data = ClipDataModule(source, num_frames=3, batch_size=4, **AUGMENTED)
    data.train_seed = 5
    in_process = _epoch(data, 0, batches=3)
    torch.manual_seed(12345)  # whatever drew from the global RNG before
    with_worker = ClipDataModule(source, num_frames=3, batch_size=4, num_workers=1, **AUGMENTED)
    with_worker.train_seed = 5
    assert _same(_epoch(with_worker, 0, batches=3), in_process)
