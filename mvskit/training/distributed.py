"""Process groups for data-parallel training under ``torchrun``.

``torchrun --nproc_per_node N`` sets ``WORLD_SIZE``, ``RANK`` and ``LOCAL_RANK``; with
``WORLD_SIZE > 1`` a process group is created (``nccl`` when the processes use CUDA,
``gloo`` on CPU) and each process uses ``cuda:LOCAL_RANK`` when CUDA is selected. Without
those variables everything runs in one process.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class DistInfo:
    """Where this process stands in the job."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def _env_int(name: str, default: int) -> int:
    value = os.environ.get(name)
    if value is None or value == "":
        return default
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"environment variable {name}={value!r} is not an integer") from None


def from_environment() -> DistInfo:
    """The ranks ``torchrun`` (or any launcher using its variables) assigned."""
    info = DistInfo(
        rank=_env_int("RANK", 0),
        world_size=_env_int("WORLD_SIZE", 1),
        local_rank=_env_int("LOCAL_RANK", 0),
    )
    if not 0 <= info.rank < info.world_size:
        raise ValueError(f"RANK={info.rank} is not within WORLD_SIZE={info.world_size}")
    return info


def resolve_device(requested: str | None, info: DistInfo) -> torch.device:
    """``requested`` (``cpu``, ``cuda``, ``cuda:1``, ...) or the best available; under
    several processes on CUDA each takes the GPU of its local rank."""
    name = requested or ("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device {name!r} requested but CUDA is not available")
        if info.distributed or device.index is None:
            index = info.local_rank if info.distributed else 0
            device = torch.device("cuda", index)
        torch.cuda.set_device(device)
    return device


def init_process_group(info: DistInfo, device: torch.device) -> None:
    """Creates the default process group (no-op for one process or if it exists)."""
    if not info.distributed or dist.is_initialized():
        return
    backend = "nccl" if device.type == "cuda" else "gloo"
    dist.init_process_group(backend=backend, rank=info.rank, world_size=info.world_size)


def shutdown() -> None:
    if dist.is_initialized():
        dist.destroy_process_group()


def barrier() -> None:
    if dist.is_initialized():
        dist.barrier()


def all_reduce_sum(values: torch.Tensor) -> torch.Tensor:
    """Sum of ``values`` over all processes (unchanged for one process)."""
    if dist.is_initialized():
        dist.all_reduce(values, op=dist.ReduceOp.SUM)
    return values


def broadcast_object(obj: object, info: DistInfo) -> object:
    """``obj`` of rank 0 on every process."""
    if not dist.is_initialized():
        return obj
    holder = [obj if info.is_main else None]
    dist.broadcast_object_list(holder, src=0)
    return holder[0]
