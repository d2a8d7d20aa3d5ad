"""The data a comparison trains, tests and scores on."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from mvskit.data import build_dataset
from mvskit.io import read_list


class SampleSet(Protocol):
    """A map-style dataset: ``len`` and indexing (every ``mvskit.data`` dataset)."""

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> Any: ...


@dataclass
class ComparisonData:
    """Training samples, test samples (with ground-truth depth) and, optionally, the
    ground-truth point cloud of each test scan.

    Attributes:
        train: map-style dataset of training samples.
        test: map-style dataset of test samples (MVSNet test layout, ``meta`` with
            ``scan`` and ``view_ids``); also the validation set of the training runs.
        test_root: the folder of the test scans (their ``pair.txt`` files).
        clouds: scan name -> ground-truth PLY, for point-cloud scores.
        description: where the data came from (for the report).
    """

    train: SampleSet
    test: SampleSet
    test_root: Path
    clouds: dict[str, Path] = field(default_factory=dict)
    description: str = ""

    @classmethod
    def from_synthetic(
        cls,
        root: str | Path,
        *,
        views: int | None = None,
        train_views: int | None = None,
        train_layout: str = "mvs",
        **test_options: Any,
    ) -> ComparisonData:
        """A ``mvskit synth`` folder: training on the scans of ``lists/train.txt`` (MVSNet
        layout; with ``train_layout="dtu"`` the DTU training layout with its lighting
        variants and shared cameras), testing on the MVSNet layout of ``lists/val.txt``,
        scored against ``points/``."""
        root = Path(root)
        if not (root / "synth.json").is_file():
            raise FileNotFoundError(
                f"{root} is not a synthetic dataset (no synth.json); "
                f"make one with `mvskit synth {root}`"
            )
        train_scans = read_list(root / "lists" / "train.txt")
        test_scans = read_list(root / "lists" / "val.txt")
        if not train_scans or not test_scans:
            raise ValueError(
                f"{root}: need scans in both lists/train.txt and lists/val.txt "
                f"(generate at least 2 scenes)"
            )
        n_train = train_views or views
        if train_layout not in ("mvs", "dtu"):
            raise ValueError(f"train_layout must be 'mvs' or 'dtu', got {train_layout!r}")
        train = build_dataset(
            "mvsnet" if train_layout == "mvs" else "dtu_train",
            root / train_layout,
            scans=train_scans,
            **({"num_views": n_train} if n_train else {}),
        )
        test = build_dataset(
            "mvsnet",
            root / "mvs",
            scans=test_scans,
            **({"num_views": views} if views else {}),
            **test_options,
        )
        clouds = {
            s: root / "points" / f"{s}.ply"
            for s in test_scans
            if (root / "points" / f"{s}.ply").is_file()
        }
        return cls(
            train=train,
            test=test,
            test_root=root / "mvs",
            clouds=clouds,
            description=f"synthetic: {len(train_scans)} training scans "
            f"({len(train)} samples), {len(test_scans)} test scans "
            f"({len(test)} samples) in {root}",
        )
