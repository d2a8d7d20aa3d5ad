"""Validation: depth-map errors (and the loss) of a network over a dataset.

The network runs in eval mode under ``torch.inference_mode``; metrics are
:mod:`mvskit.evaluation`'s per-image ade and tde(X), averaged over images. Under data
parallelism each process evaluates its share and the per-image values are gathered, so
the result is the same for any number of processes.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch
import torch.distributed as dist
from torch import Tensor

from mvskit.data.workers import unwrap_failures
from mvskit.evaluation import DEFAULT_THRESHOLDS, depth_metrics_per_image, summarize_depth_metrics
from mvskit.kernel.interfaces import Loss
from mvskit.kernel.records import MVSBatch
from mvskit.losses.targets import stage_stride
from mvskit.network import CascadeMVSNet
from mvskit.training.batching import prepare_batch


def final_target(batch: MVSBatch, depth: Tensor) -> tuple[Tensor, Tensor]:
    """Ground truth and mask at the pixels of a final depth map :math:`(B, h, w)` (the
    full-resolution maps, or every ``s``-th pixel of them for a stride-``s`` last stage)."""
    assert batch.depth is not None
    mask = batch.mask if batch.mask is not None else batch.depth > 0
    stride = stage_stride(batch.image_size, (int(depth.shape[-2]), int(depth.shape[-1])))
    return batch.depth[:, ::stride, ::stride], mask[:, ::stride, ::stride]


@torch.inference_mode()
def validate(
    network: CascadeMVSNet,
    batches: Iterable[MVSBatch],
    *,
    loss: Loss | None = None,
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
    device: torch.device | str = "cpu",
) -> dict[str, float]:
    """``{"ade", "tde_<X>"..., "images", "loss"}`` over ``batches`` (``loss``: the
    sample mean of the loss component, when given)."""
    was_training = network.training
    network.eval()
    parts: list[dict[str, Tensor]] = []
    loss_sum, samples = 0.0, 0
    try:
        for batch in unwrap_failures(batches):
            batch = prepare_batch(batch, device)
            if batch.depth is None:
                raise ValueError("validation needs ground-truth depth; a batch has none")
            out = network(batch)
            gt, mask = final_target(batch, out.depth)
            per_image = depth_metrics_per_image(out.depth, gt, mask, thresholds)
            parts.append({k: v.cpu() for k, v in per_image.items()})
            if loss is not None:
                loss_sum += float(loss(out, batch).total) * batch.batch_size
            samples += batch.batch_size
    finally:
        network.train(was_training)
    if dist.is_initialized():
        gathered: list[object] = [None] * dist.get_world_size()
        dist.all_gather_object(gathered, (parts, loss_sum, samples))
        parts = [p for g in gathered for p in g[0]]  # type: ignore[index]
        loss_sum = sum(g[1] for g in gathered)  # type: ignore[index]
        samples = sum(g[2] for g in gathered)  # type: ignore[index]
    if not parts:
        raise ValueError("the validation set is empty")
    merged = {k: torch.cat([p[k] for p in parts]) for k in parts[0]}
    result = summarize_depth_metrics(merged)
    if loss is not None:
        result["loss"] = loss_sum / max(samples, 1)
    return result
