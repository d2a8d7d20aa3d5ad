"""Data order and loaders for training and validation.

Reproducibility rules:

- The order of epoch ``e`` is a permutation drawn from ``seed`` and ``e`` only
  (``torch.utils.data.DistributedSampler`` with ``shuffle``, ``drop_last``), so one process
  with global batch ``B`` and ``W`` processes with ``B / W`` each see the same samples at
  every step (rank ``r`` takes positions ``r, r + W, ...`` of the permutation).
- Every sample's randomness (augmentation, random source views) is seeded from
  ``(seed, epoch, index)`` right before the dataset reads it (:class:`SeededSamples`),
  so it does not depend on the number of loader workers, on which worker reads the
  sample, or on whether the run was resumed.
- Resuming in the middle of an epoch skips the batches already done without reading them.
"""

from __future__ import annotations

import hashlib
import random
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from mvskit.kernel.records import MVSBatch
from mvskit.training.batching import concat_batches
from mvskit.training.distributed import DistInfo

Collate = Callable[[list[Any]], MVSBatch]


def sample_seed(seed: int, epoch: int, index: int) -> int:
    """A 63-bit seed for sample ``index`` of ``epoch`` (stable across platforms)."""
    digest = hashlib.blake2b(f"{seed}:{epoch}:{index}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") & (2**63 - 1)


class SeededSamples(Dataset):
    """``dataset[index]`` with Python, NumPy and torch seeded from ``(seed, epoch, index)``
    for the duration of the read; the global generators are restored afterwards."""

    def __init__(self, dataset: Dataset, seed: int, epoch: int) -> None:
        self.dataset = dataset
        self.seed = seed
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def __getitem__(self, index: int) -> Any:
        s = sample_seed(self.seed, self.epoch, index)
        py, np_state, torch_state = random.getstate(), np.random.get_state(), torch.get_rng_state()
        random.seed(s)
        np.random.seed(s % 2**32)
        torch.manual_seed(s)
        try:
            return self.dataset[index]
        finally:
            random.setstate(py)
            np.random.set_state(np_state)
            torch.set_rng_state(torch_state)


def default_collate(samples: list[Any]) -> MVSBatch:
    """Collates samples that are :class:`MVSBatch` objects (or have ``to_batch()``)."""
    batches = []
    for s in samples:
        if isinstance(s, MVSBatch):
            batches.append(s)
        elif hasattr(s, "to_batch"):
            batches.append(s.to_batch())
        else:
            raise TypeError(
                f"cannot collate a {type(s).__name__}: pass the dataset's collate function "
                f"(samples must be MVSBatch objects or have to_batch())"
            )
    return concat_batches(batches)


def steps_per_epoch(num_samples: int, batch_size: int) -> int:
    """Optimiser steps in one epoch (incomplete global batches are dropped)."""
    return num_samples // batch_size


def epoch_indices(num_samples: int, seed: int, epoch: int, dist: DistInfo) -> list[int]:
    """This process's sample indices of ``epoch``, in order."""
    sampler: DistributedSampler[int] = DistributedSampler(
        range(num_samples),  # type: ignore[arg-type]
        num_replicas=dist.world_size,
        rank=dist.rank,
        shuffle=True,
        seed=seed,
        drop_last=True,
    )
    sampler.set_epoch(epoch)
    return list(sampler)


class _Batches(torch.utils.data.Sampler[list[int]]):
    def __init__(self, batches: Sequence[list[int]]) -> None:
        self.batches = batches

    def __iter__(self) -> Iterator[list[int]]:
        return iter(self.batches)

    def __len__(self) -> int:
        return len(self.batches)


def _worker_init(worker_id: int) -> None:
    torch.set_num_threads(1)


def train_loader(
    dataset: Dataset,
    *,
    seed: int,
    epoch: int,
    per_process_batch: int,
    dist: DistInfo,
    skip_batches: int = 0,
    num_workers: int = 0,
    collate: Collate = default_collate,
    pin_memory: bool = False,
) -> DataLoader:
    """The loader of ``epoch`` for this process, starting after ``skip_batches`` steps."""
    n = len(dataset)  # type: ignore[arg-type]
    indices = epoch_indices(n, seed, epoch, dist)
    count = len(indices) // per_process_batch
    batches = [
        indices[i * per_process_batch : (i + 1) * per_process_batch]
        for i in range(skip_batches, count)
    ]
    return DataLoader(
        SeededSamples(dataset, seed, epoch),
        batch_sampler=_Batches(batches),
        num_workers=num_workers,
        collate_fn=collate,
        worker_init_fn=_worker_init if num_workers else None,
        pin_memory=pin_memory,
        persistent_workers=False,
    )


def val_loader(
    dataset: Dataset,
    *,
    batch_size: int,
    dist: DistInfo,
    num_workers: int = 0,
    collate: Collate = default_collate,
    seed: int = 0,
) -> DataLoader:
    """Validation samples of this process (rank ``r`` takes ``r, r + W, ...``; nothing is
    repeated or dropped), in order."""
    n = len(dataset)  # type: ignore[arg-type]
    mine = list(range(dist.rank, n, dist.world_size))
    batches = [mine[i : i + batch_size] for i in range(0, len(mine), batch_size)]
    return DataLoader(
        SeededSamples(dataset, seed, -1),
        batch_sampler=_Batches(batches),
        num_workers=num_workers,
        collate_fn=collate,
        worker_init_fn=_worker_init if num_workers else None,
    )
