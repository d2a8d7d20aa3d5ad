"""Selecting a dataset adapter by name."""

from __future__ import annotations

import difflib
import os
from pathlib import Path
from typing import Any

from mvskit.data.base import MVSDataset
from mvskit.data.blendedmvs import BlendedMVSDataset
from mvskit.data.dtu import DTUTestDataset, DTUTrainDataset
from mvskit.data.mvsnet import MVSNetDataset
from mvskit.data.tanks import TanksDataset
from mvskit.kernel.registry import DatasetEntry, get_registry
from mvskit.utils.names import did_you_mean

#: The dataset adapters core ships; core's plugin registers them (``data.kind``), and a
#: plugin may register more through ``register.dataset``.
DATASETS: tuple[type[MVSDataset], ...] = (
    MVSNetDataset,
    DTUTrainDataset,
    DTUTestDataset,
    BlendedMVSDataset,
    TanksDataset,
)


def dataset_kinds() -> list[str]:
    """The names :func:`build_dataset` accepts."""
    return list(get_registry().datasets())


def dataset_options(kind: str) -> list[str]:
    """The keyword options of a dataset kind."""
    return _lookup(kind).options()


def _lookup(kind: str) -> DatasetEntry:
    datasets = get_registry().datasets()
    if kind in datasets:
        return datasets[kind]
    close = difflib.get_close_matches(kind, datasets, n=3)
    hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    raise ValueError(f"unknown dataset kind {kind!r} (known: {', '.join(datasets)}){hint}")


def detect_kind(root: str | os.PathLike[str]) -> str | None:
    """The layout of a dataset folder, or ``None`` when none matches."""
    root = Path(root)
    if not root.is_dir():
        return None
    if (root / "Cameras" / "pair.txt").is_file():
        if (root / "Cameras" / "train").is_dir() and any((root / "Rectified").glob("*_train")):
            return "dtu_train"
        if (root / "Rectified").is_dir():
            return "dtu_test"
    if (root / "intermediate").is_dir() or (root / "advanced").is_dir():
        return "tanks"
    subdirs = [p for p in root.iterdir() if p.is_dir()]
    if any((p / "cams" / "pair.txt").is_file() for p in subdirs):
        return "blendedmvs"
    if any((p / "pair.txt").is_file() for p in subdirs):
        return "mvsnet"
    return None


def build_dataset(kind: str, root: str | os.PathLike[str], **options: Any) -> MVSDataset:
    """A dataset adapter by name: ``"mvsnet"``, ``"dtu_train"``, ``"dtu_test"``,
    ``"blendedmvs"``, ``"tanks"``; ``"auto"`` detects the layout of ``root``.

    Raises:
        ValueError: unknown kind or option (the message lists the valid ones).
    """
    if kind == "auto":
        found = detect_kind(root)
        if found is None:
            raise ValueError(
                f"{root}: cannot tell the dataset layout (known: "
                f"{', '.join(dataset_kinds())}); pass the kind explicitly"
            )
        kind = found
    entry = _lookup(kind)
    valid = entry.options()
    unknown = [k for k in options if k not in valid]
    if unknown:
        raise ValueError(
            f"unknown option{'s' if len(unknown) > 1 else ''} "
            f"{did_you_mean(unknown, valid)} for dataset {kind!r}; valid: {', '.join(valid)}"
        )
    return entry.cls(root, **options)
