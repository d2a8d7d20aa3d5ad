"""Tiny tensors for the training tests: random samples, and a small ICG config."""

from __future__ import annotations

import torch
from torch.utils.data import Dataset

from mvskit.kernel.records import MVSBatch

#: The ICG preset shrunk for speed (two views of 64x64 run in well under a second).
TINY = [
    "train.batch_size=2",
    "train.epochs=2",
    "train.num_workers=0",
    "train.log_every=1",
    "train.checkpoint_every=3",
    "train.deterministic=true",
]


class RandomScenes(Dataset):
    """Samples of random images and a random depth map (exercise the loop, not learning)."""

    def __init__(self, n: int, size: tuple[int, int] = (64, 64), views: int = 3) -> None:
        self.n, self.size, self.views = n, size, views

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> MVSBatch:
        g = torch.Generator().manual_seed(1000 + i)
        H, W = self.size
        V = self.views
        K = torch.tensor([[50.0, 0, W / 2], [0, 50.0, H / 2], [0, 0, 1]])
        E = torch.eye(4).repeat(V, 1, 1)
        E[:, 0, 3] = torch.arange(V) * 0.1
        depth = 2 + torch.rand(1, H, W, generator=g)
        # a draw from the global generator: its seeding is part of the reproducibility rules
        noise = 0.01 * torch.rand(1)
        return MVSBatch(
            images=torch.rand(1, V, 3, H, W, generator=g) + noise,
            intrinsics=K.expand(1, V, 3, 3).clone(),
            cam_from_world=E[None],
            depth_range=torch.tensor([[1.5, 4.0]]),
            depth=depth,
            mask=depth < 2.9,
            meta={"scan": [f"s{i}"], "view_ids": [list(range(V))]},
        )
