"""The common machinery of the dataset adapters.

A layout subclass says where files are (:meth:`MVSDataset.pair_file`,
:meth:`MVSDataset.view_files`, ...) and how its stored intrinsics relate to its stored
images; this class builds the list of samples from the pair files and loads each sample:
images as float32 RGB / 255, cameras from the cam files, the reference's depth range by the
chosen rule, optional ground truth, the resolution policy, and the optional training
augmentations. Everything is float32 and follows the official loaders' arithmetic, so the
official settings reproduce the official tensors.
"""

from __future__ import annotations

import copy
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch.utils.data import Dataset

from mvskit.data.augment import color_jitter, draw_scale
from mvskit.data.depth import DEPTH_ENDS, DepthEnd, depth_hypotheses
from mvskit.data.resize import Resize, ResizePlan
from mvskit.data.sample import MVSSample
from mvskit.data.views import FewSources, choose_views, has_enough_sources
from mvskit.io.cam import Camera, read_cam
from mvskit.io.errors import DataError, MissingFileError, Problem
from mvskit.io.image import read_image, read_mask
from mvskit.io.lists import read_list
from mvskit.io.pair import ViewPair, read_pair
from mvskit.io.pfm import read_pfm


@dataclass(frozen=True)
class ViewFiles:
    """Where one view's files are. ``depth`` and ``mask`` are ``None`` when the layout has
    no ground truth for it."""

    image: Path
    cam: Path
    depth: Path | None = None
    mask: Path | None = None


@dataclass(frozen=True)
class Entry:
    """One item of a dataset: a pair-file entry of a scan, under one lighting."""

    scan: str
    pair: ViewPair
    pair_file: Path
    light: int | None = None


def natural_key(name: str) -> list[Any]:
    """Sort key that puts ``scan2`` before ``scan10``."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


class MVSDataset(Dataset):
    """Base of the dataset adapters; see :mod:`mvskit.data` for the options.

    Subclasses set the class attributes (``kind`` and the per-layout defaults) and
    implement :meth:`discover_scans`, :meth:`scan_dir`, :meth:`pair_file` and
    :meth:`view_files`.
    """

    kind: ClassVar[str] = ""
    #: rows 0 and 1 of a stored K times this give the K of the stored image
    intrinsics_factor: float = 1.0
    default_num_views: ClassVar[int | None] = 5
    default_interval_scale: ClassVar[float] = 1.0
    default_depth_end: ClassVar[DepthEnd] = "arange"
    default_few_sources: ClassVar[FewSources] = "repeat"
    default_resize: ClassVar[str | None] = None

    def __init__(
        self,
        root: str | os.PathLike[str],
        *,
        scans: Sequence[str] | str | os.PathLike[str] | None = None,
        num_views: int | str | None = "default",
        num_depth: int = 192,
        interval_scale: float | None = None,
        depth_end: DepthEnd | None = None,
        resize: Resize | str | dict[str, Any] | None = "default",
        few_sources: FewSources | None = None,
        random_sources: bool = False,
        scale_range: tuple[float, float] | None = None,
        color_jitter: tuple[float, float] | None = None,
        ground_truth: bool | None = None,
        size_mismatch: str = "error",
        strict: bool = True,
    ) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise MissingFileError(self.root, f"{self.kind} dataset root is not a folder")
        views = self.default_num_views if num_views == "default" else num_views
        if views is not None and (
            not isinstance(views, int) or isinstance(views, bool) or views < 2
        ):
            raise ValueError(f"num_views must be an integer >= 2 or None, got {num_views!r}")
        self.num_views: int | None = views
        if num_depth < 2:
            raise ValueError(f"num_depth must be at least 2, got {num_depth}")
        self.num_depth = num_depth
        self.interval_scale = (
            self.default_interval_scale if interval_scale is None else float(interval_scale)
        )
        self.depth_end: DepthEnd = depth_end or self.default_depth_end
        if self.depth_end not in DEPTH_ENDS:
            raise ValueError(f"depth_end {depth_end!r} is not one of {', '.join(DEPTH_ENDS)}")
        self.resize = Resize.parse(self.default_resize if resize == "default" else resize)
        self.few_sources: FewSources = few_sources or self.default_few_sources
        if self.few_sources not in ("repeat", "skip", "error"):
            raise ValueError(
                f"few_sources must be 'repeat', 'skip' or 'error', got {few_sources!r}"
            )
        self.random_sources = random_sources
        self.scale_range: tuple[float, float] | None = (
            (float(scale_range[0]), float(scale_range[1])) if scale_range is not None else None
        )
        self.color_jitter: tuple[float, float] | None = (
            (float(color_jitter[0]), float(color_jitter[1])) if color_jitter is not None else None
        )
        # checked here, not when a loader worker first draws from them mid-run
        if self.scale_range is not None and not 0 < self.scale_range[0] <= self.scale_range[1]:
            raise ValueError(f"scale_range must satisfy 0 < lo <= hi, got {scale_range!r}")
        if self.color_jitter is not None and min(self.color_jitter) < 0:
            raise ValueError(
                f"color_jitter (brightness, contrast) must not be negative, got {color_jitter!r}"
            )
        self.ground_truth = ground_truth
        if size_mismatch not in ("error", "resize"):
            raise ValueError(f"size_mismatch must be 'error' or 'resize', got {size_mismatch!r}")
        self.size_mismatch = size_mismatch
        self.strict = strict
        self.problems: list[Problem] = []
        self.scans = self._resolve_scans(scans)
        self.entries = self._build_entries()

    # --- layout hooks ---------------------------------------------------------------
    def discover_scans(self) -> list[str]:
        raise NotImplementedError

    def scan_dir(self, scan: str) -> Path:
        raise NotImplementedError

    def pair_file(self, scan: str) -> Path:
        raise NotImplementedError

    def lights(self, scan: str) -> list[int | None]:
        return [None]

    def view_files(self, scan: str, view: int, light: int | None) -> ViewFiles:
        raise NotImplementedError

    def scene_scale(self, scan: str) -> float:
        """A per-scan factor applied to translations and depths (1: none)."""
        return 1.0

    def depth_file(self, files: ViewFiles) -> Path | None:
        """The view's ground-truth depth file, ``None`` when it has none (an error when
        ``ground_truth=True``)."""
        if files.depth is not None and files.depth.is_file():
            return files.depth
        if self.ground_truth:
            raise MissingFileError(files.depth or files.image, "ground-truth depth not found")
        return None

    def read_ground_truth(
        self, files: ViewFiles, image_size: tuple[int, int], scale: float, depth_range: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Reference depth and mask at the stored image's size, or ``None`` if there is
        none: :meth:`read_depth` of ``files.depth`` and its :meth:`ground_truth_mask`."""
        path = self.depth_file(files)
        if path is None:
            return None
        depth = self.read_depth(path, files, image_size, scale)
        return depth, self.ground_truth_mask(depth, files, image_size, depth_range)

    def read_depth(
        self, path: Path, files: ViewFiles, image_size: tuple[int, int], scale: float
    ) -> np.ndarray:
        """The depth map at ``path`` (PFM) times ``scale``; the default checks that it has
        the stored image's size."""
        depth = read_pfm(path)
        check_map_size(path, depth.shape[:2], files.image, image_size)
        return depth * np.float32(scale) if scale != 1.0 else depth

    def ground_truth_mask(
        self, depth: np.ndarray, files: ViewFiles, size: tuple[int, int], depth_range: np.ndarray
    ) -> np.ndarray:
        """The valid pixels of ``depth``; the default: ``files.mask`` (PNG) where there is
        one, and positive finite depths."""
        valid = np.isfinite(depth) & (depth > 0)
        if files.mask is not None and files.mask.is_file():
            mask = read_mask(files.mask)
            check_map_size(files.mask, mask.shape, files.image, size)
            return mask & valid
        return valid

    # --- building -------------------------------------------------------------------
    def _fail(self, err: DataError) -> None:
        if self.strict:
            raise err
        self.problems.append(Problem.from_error(err))

    def _resolve_scans(self, scans: Sequence[str] | str | os.PathLike[str] | None) -> list[str]:
        if scans is None:
            names = self.discover_scans()
            if not names:
                raise DataError(
                    self.root, f"no scans found for the {self.kind} layout ({self.layout_hint()})"
                )
            return names
        if isinstance(scans, str | os.PathLike):
            path = Path(scans)
            if not path.is_file() and not path.is_absolute() and (self.root / path).is_file():
                path = self.root / path
            if not path.is_file() and isinstance(scans, str):
                if self.scan_dir(scans).is_dir():
                    return [scans]  # one scan name (``--scans scan1``), not a list file
                raise MissingFileError(
                    path, f"scans={scans!r} is neither a list file nor a scan of {self.root}"
                )
            names = read_list(path)
        else:
            names = [str(s) for s in scans]
        for name in names:
            if not self.scan_dir(name).is_dir():
                self._fail(MissingFileError(self.scan_dir(name), f"scan {name!r} not found"))
        return names

    def layout_hint(self) -> str:
        return "see docs/data.md for the expected layout"

    def _build_entries(self) -> list[Entry]:
        entries: list[Entry] = []
        for scan in self.scans:
            if not self.scan_dir(scan).is_dir():
                continue
            path = self.pair_file(scan)
            try:
                pairs = read_pair(path)
                lights = self.lights(scan)
            except DataError as err:
                self._fail(err)
                continue
            for pair in pairs:
                if not has_enough_sources(pair, self.num_views, self.few_sources):
                    if self.few_sources == "error" and pair.sources:
                        self._fail(
                            DataError(
                                path,
                                f"view {pair.ref} lists {len(pair.sources)} sources, "
                                f"{(self.num_views or 2) - 1} are needed",
                                pair.line or None,
                            )
                        )
                    continue
                entries.extend(Entry(scan, pair, path, light) for light in lights)
        return entries

    # --- loading ----------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.entries)

    def without_scans(self, scans: Sequence[str]) -> MVSDataset:
        """A copy of this dataset without the samples of ``scans`` (e.g. the scans an
        earlier, interrupted ``mvskit infer`` finished)."""
        skip = set(scans)
        subset = copy.copy(self)
        subset.scans = [s for s in self.scans if s not in skip]
        subset.entries = [e for e in self.entries if e.scan not in skip]
        return subset

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(root={str(self.root)!r}, scans={len(self.scans)}, "
            f"samples={len(self)}, num_views={self.num_views}, resize={self.resize.mode!r})"
        )

    def camera(self, files: ViewFiles) -> Camera:
        """The view's camera with K at the stored image's resolution."""
        cam = read_cam(files.cam)
        if self.intrinsics_factor != 1.0:
            cam.K = cam.K.copy()
            cam.K[:2] *= np.float32(self.intrinsics_factor)
        return cam

    def load_image(self, files: ViewFiles) -> np.ndarray:
        """Float32 RGB / 255 :math:`(H, W, 3)` of the stored image (jittered if asked)."""
        image = read_image(files.image)
        if self.color_jitter is not None:
            image = color_jitter(image, *self.color_jitter)
        return np.asarray(image, dtype=np.float32) / 255.0

    def prepare(
        self, image: np.ndarray, K: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, ResizePlan]:
        """Layout-specific fixed processing, then the resolution policy."""
        plan = self.resize.plan(*image.shape[:2])
        return plan.image(image), plan.intrinsics(K), plan

    def __getitem__(self, index: int) -> MVSSample:
        entry = self.entries[index]
        view_ids = choose_views(
            entry.pair,
            self.num_views,
            few=self.few_sources,
            random_sources=self.random_sources,
            pair_file=entry.pair_file,
        )
        scale = self.scene_scale(entry.scan) * draw_scale(self.scale_range)
        images, Ks, Es = [], [], []
        depth = mask = values = None
        ref_files: ViewFiles | None = None
        raw_size = out_size = (0, 0)
        for k, vid in enumerate(view_ids):
            files = self.view_files(entry.scan, vid, entry.light)
            image = self.load_image(files)
            cam = self.camera(files)
            E = cam.cam_from_world.copy()
            if scale != 1.0:
                E[:3, 3] *= scale
            size = image.shape[:2]
            if k == 0:
                ref_files, raw_size = files, size
                rng, values = depth_hypotheses(
                    cam, self.depth_end, self.num_depth, self.interval_scale, scale
                )
                gt = None
                if self.ground_truth is not False:
                    gt = self.read_ground_truth(files, size, scale, rng)
            elif size != raw_size and self.size_mismatch == "error":
                assert ref_files is not None
                raise DataError(
                    files.image,
                    f"images of different sizes in one sample: this source is "
                    f"{size[0]}x{size[1]}, the reference {ref_files.image} is "
                    f"{raw_size[0]}x{raw_size[1]} (resize the dataset, or pass "
                    "--option size_mismatch=resize to resize sources to the reference)",
                )
            image, K, plan = self.prepare(image, cam.K)
            if k == 0:
                out_size = image.shape[:2]
                if gt is not None:
                    depth, mask = plan.map(gt[0]), plan.map(gt[1])
            elif image.shape[:2] != out_size:
                match = self.resize.with_size(*out_size).plan(*image.shape[:2])
                image, K = match.image(image), match.intrinsics(K)
            images.append(image.transpose(2, 0, 1))
            Ks.append(K)
            Es.append(E)
        meta = {"kind": self.kind, "scan": entry.scan, "view_ids": view_ids, "light": entry.light}
        return MVSSample(
            images=torch.from_numpy(np.stack(images)),
            intrinsics=torch.from_numpy(np.stack(Ks)),
            cam_from_world=torch.from_numpy(np.stack(Es)),
            depth_range=torch.from_numpy(rng),
            depth=torch.from_numpy(depth) if depth is not None else None,
            mask=torch.from_numpy(mask) if mask is not None else None,
            depth_values=torch.from_numpy(values) if values is not None else None,
            meta=meta,
        )

    # --- checking -----------------------------------------------------------------------
    def expected_map_size(self, image_size: tuple[int, int]) -> tuple[int, int] | None:
        """The size the layout's ground-truth files must have for an image of
        ``image_size`` (``None``: no fixed size, checked when the sample is loaded)."""
        return image_size


class ScanFolderDataset(MVSDataset):
    """A layout with one folder per scan under :meth:`scans_root` (default: the root), each
    holding its pair file at ``pair_name`` (relative to the scan folder) and its views."""

    pair_name: ClassVar[str] = "pair.txt"

    def scans_root(self) -> Path:
        return self.root

    def discover_scans(self) -> list[str]:
        """The folders of :meth:`scans_root` that hold a pair file, in natural order."""
        root = self.scans_root()
        found = [p.name for p in root.iterdir() if (p / self.pair_name).is_file()]
        return sorted(found, key=natural_key)

    def scan_dir(self, scan: str) -> Path:
        return self.scans_root() / scan

    def pair_file(self, scan: str) -> Path:
        return self.scan_dir(scan) / self.pair_name


def check_map_size(
    path: Path, size: tuple[int, ...], image: Path, image_size: tuple[int, int]
) -> None:
    if tuple(size) != tuple(image_size):
        raise DataError(
            path,
            f"mismatched map size: {size[0]}x{size[1]}, but the image {image} is "
            f"{image_size[0]}x{image_size[1]}",
        )
