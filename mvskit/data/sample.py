"""One multi-view sample, and :func:`collate` that batches samples into an
:class:`~mvskit.kernel.records.MVSBatch`.

Conventions are those of :class:`~mvskit.kernel.records.MVSBatch` without the batch axis: view 0
is the reference, ``intrinsics`` belong to the images as they are handed to the network,
``cam_from_world`` is world-to-camera with OpenCV axes, depth is z-depth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor

from mvskit.kernel.records import MVSBatch, ViewFields, check_view_fields


@dataclass
class MVSSample(ViewFields):
    """A reference view, its sources, their cameras and (optionally) ground truth.

    Attributes:
        images: :math:`(V, 3, H, W)` float32 RGB in [0, 1].
        intrinsics: :math:`(V, 3, 3)` float32, pixels of ``images``.
        cam_from_world: :math:`(V, 4, 4)` float32.
        depth_range: :math:`(2,)` float32 ``[near, far]`` of the reference view.
        depth: optional :math:`(H, W)` float32 z-depth of the reference view.
        mask: optional :math:`(H, W)` bool validity of ``depth``.
        depth_values: optional :math:`(D,)` float32 hypothesis list, as the official test
            loaders build it (``depth_range`` is its first and last value).
        meta: ``scan``, ``view_ids`` (reference first), ``light`` (or ``None``), ``kind``.
    """

    depth_values: Tensor | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        chk = check_view_fields(self, self.LEAD)
        if self.depth_values is not None:
            chk.check(self.depth_values, "MVSSample.depth_values", ("D",))
        # images built from HWC arrays are channels-last views; the networks' convolutions
        # and reductions are much slower on those
        self.images = self.images.contiguous()

    def to_batch(self) -> MVSBatch:
        """This sample as a batch of one."""
        return collate([self])


def _stack_optional(samples: Sequence[MVSSample], name: str) -> Tensor | None:
    values = [getattr(s, name) for s in samples]
    present = [v is not None for v in values]
    if not any(present):
        return None
    if not all(present):
        missing = [i for i, p in enumerate(present) if not p]
        raise ValueError(
            f"collate: samples {missing} have no {name} while others do; ground truth must be "
            "present in every sample of a batch or in none"
        )
    return torch.stack(values)


def collate(samples: Sequence[MVSSample]) -> MVSBatch:
    """Batches samples; usable as a ``torch.utils.data.DataLoader`` ``collate_fn``.

    ``meta`` of the batch maps each key to the list of the samples' values; a batch whose
    samples all carry ``depth_values`` of one length also gets ``meta["depth_values"]``
    :math:`(B, D)`.

    Raises:
        ValueError: the samples differ in view count or image size (the message says which
            sample and what it holds), or only some carry ground truth.
    """
    if not samples:
        raise ValueError("collate: no samples")
    first = samples[0]
    for i, s in enumerate(samples):
        if not isinstance(s, MVSSample):
            raise TypeError(f"collate: sample {i} is a {type(s).__name__}, not an MVSSample")
        if s.num_views != first.num_views or s.image_size != first.image_size:
            raise ValueError(
                f"collate: sample {i} ({s.meta.get('scan')}, views {s.meta.get('view_ids')}) "
                f"has {s.num_views} views of {s.image_size[0]}x{s.image_size[1]}, sample 0 has "
                f"{first.num_views} of {first.image_size[0]}x{first.image_size[1]}; samples of "
                "one batch need equal view counts and image sizes (fix num_views and resize)"
            )
    meta: dict[str, Any] = {}
    for key in dict.fromkeys(k for s in samples for k in s.meta):
        meta[key] = [s.meta.get(key) for s in samples]
    values = [s.depth_values for s in samples if s.depth_values is not None]
    if len(values) == len(samples) and len({int(v.shape[0]) for v in values}) == 1:
        meta["depth_values"] = torch.stack(values)
    return MVSBatch(
        images=torch.stack([s.images for s in samples]),
        intrinsics=torch.stack([s.intrinsics for s in samples]),
        cam_from_world=torch.stack([s.cam_from_world for s in samples]),
        depth_range=torch.stack([s.depth_range for s in samples]),
        depth=_stack_optional(samples, "depth"),
        mask=_stack_optional(samples, "mask"),
        meta=meta,
    )
