"""Datasets that read real dataset layouts into :class:`~mvskit.kernel.records.MVSBatch`.

- :func:`build_dataset` (``kind, root, **options``) selects an adapter by name:
  ``mvsnet`` (:class:`MVSNetDataset`), ``dtu_train`` (:class:`DTUTrainDataset`),
  ``dtu_test`` (:class:`DTUTestDataset`), ``blendedmvs`` (:class:`BlendedMVSDataset`),
  ``tanks`` (:class:`TanksDataset`).
- Items are :class:`MVSSample`; :func:`collate` batches them (a ``DataLoader``
  ``collate_fn``).
- :class:`Resize` holds the resolution policies; the depth rules are in
  :mod:`mvskit.data.depth`.
- :func:`check_dataset` reports every problem of a dataset at once.

Common options: ``scans`` (names, or a list file), ``num_views`` (``None``: every listed
source), ``num_depth``, ``interval_scale``, ``depth_end``, ``resize``, ``few_sources``,
``random_sources``, ``scale_range``, ``color_jitter``, ``ground_truth``, ``size_mismatch``.
See ``docs/data.md``.
"""

from mvskit.data.base import Entry, MVSDataset, ViewFiles
from mvskit.data.blendedmvs import BlendedMVSDataset
from mvskit.data.check import check_dataset
from mvskit.data.depth import depth_hypotheses, depth_interval
from mvskit.data.dtu import DTUTestDataset, DTUTrainDataset
from mvskit.data.factory import build_dataset, dataset_kinds, dataset_options, detect_kind
from mvskit.data.mvsnet import MVSNetDataset
from mvskit.data.resize import Resize, ResizePlan, official_size
from mvskit.data.sample import MVSSample, collate
from mvskit.data.tanks import TanksDataset

__all__ = [
    "BlendedMVSDataset",
    "DTUTestDataset",
    "DTUTrainDataset",
    "Entry",
    "MVSDataset",
    "MVSNetDataset",
    "MVSSample",
    "Resize",
    "ResizePlan",
    "TanksDataset",
    "ViewFiles",
    "build_dataset",
    "check_dataset",
    "collate",
    "dataset_kinds",
    "dataset_options",
    "depth_hypotheses",
    "depth_interval",
    "detect_kind",
    "official_size",
]
