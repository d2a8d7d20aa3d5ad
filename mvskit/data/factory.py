"""Selecting a dataset adapter by name."""

from __future__ import annotations

import difflib
import inspect
import os
from pathlib import Path
from typing import Any

from mvskit.data.base import MVSDataset
from mvskit.data.blendedmvs import BlendedMVSDataset
from mvskit.data.dtu import DTUTestDataset, DTUTrainDataset
from mvskit.data.mvsnet import MVSNetDataset
from mvskit.data.tanks import TanksDataset

DATASETS: dict[str, type[MVSDataset]] = {
    cls.kind: cls
    for cls in (MVSNetDataset, DTUTrainDataset, DTUTestDataset, BlendedMVSDataset, TanksDataset)
}


def dataset_kinds() -> list[str]:
    """The names :func:`build_dataset` accepts."""
    return list(DATASETS)


def dataset_options(kind: str) -> list[str]:
    """The keyword options of a dataset kind."""
    cls = _lookup(kind)
    names = []
    for klass in cls.__mro__:
        if klass is object or "__init__" not in vars(klass):
            continue
        for name, p in inspect.signature(vars(klass)["__init__"]).parameters.items():
            if p.kind is p.KEYWORD_ONLY and name not in names:
                names.append(name)
    return names


def _lookup(kind: str) -> type[MVSDataset]:
    if kind in DATASETS:
        return DATASETS[kind]
    close = difflib.get_close_matches(kind, DATASETS, n=3)
    hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    raise ValueError(f"unknown dataset kind {kind!r} (known: {', '.join(DATASETS)}){hint}")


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
                f"{', '.join(DATASETS)}); pass the kind explicitly"
            )
        kind = found
    cls = _lookup(kind)
    valid = dataset_options(kind)
    unknown = [k for k in options if k not in valid]
    if unknown:
        hints = []
        for k in unknown:
            close = difflib.get_close_matches(k, valid, n=1)
            hints.append(f"{k!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        raise ValueError(
            f"unknown option{'s' if len(unknown) > 1 else ''} "
            f"{', '.join(hints)} for dataset {kind!r}; valid: {', '.join(valid)}"
        )
    return cls(root, **options)
