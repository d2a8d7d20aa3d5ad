"""BlendedMVS, low-resolution set (768x576)::

    ROOT/<scan>/cams/pair.txt
    ROOT/<scan>/cams/<view:08d>_cam.txt           depth line 'MIN INTERVAL NUM MAX'
    ROOT/<scan>/blended_images/<view:08d>.jpg
    ROOT/<scan>/rendered_depth_maps/<view:08d>.pfm

The depth range is ``[min, max]`` of the reference's depth line and the mask is the depth
inside that range, as in the official training loaders. Reference views with fewer listed
sources than needed are skipped. ``normalize_scale=True`` rescales each scan so that its
first reference view's ``depth_min`` is 100 (the official training loaders do this, with
the first camera they happen to read; here it is always the first entry of pair.txt).
List files such as ``training_list.txt`` are looked up in ROOT.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mvskit.data.base import ScanFolderDataset, ViewFiles
from mvskit.io.cam import read_cam
from mvskit.io.pair import read_pair


class BlendedMVSDataset(ScanFolderDataset):
    """BlendedMVS low-res (see the module docstring). Extra option: ``normalize_scale``."""

    kind = "blendedmvs"
    pair_name = "cams/pair.txt"
    default_depth_end = "file"
    default_few_sources = "skip"

    def __init__(self, root: Any, *, normalize_scale: bool = False, **options: Any) -> None:
        self.normalize_scale = normalize_scale
        self._scales: dict[str, float] = {}
        super().__init__(root, **options)

    def layout_hint(self) -> str:
        return "expected ROOT/<scan>/cams/pair.txt and blended_images/"

    def view_files(self, scan: str, view: int, light: int | None) -> ViewFiles:
        folder = self.scan_dir(scan)
        return ViewFiles(
            image=folder / "blended_images" / f"{view:08d}.jpg",
            cam=folder / "cams" / f"{view:08d}_cam.txt",
            depth=folder / "rendered_depth_maps" / f"{view:08d}.pfm",
        )

    def scene_scale(self, scan: str) -> float:
        if not self.normalize_scale:
            return 1.0
        if scan not in self._scales:
            first = read_pair(self.pair_file(scan))[0].ref
            cam = read_cam(self.view_files(scan, first, None).cam)
            assert cam.depth_min is not None
            self._scales[scan] = 100.0 / cam.depth_min
        return self._scales[scan]

    def ground_truth_mask(
        self, depth: np.ndarray, files: ViewFiles, size: tuple[int, int], depth_range: np.ndarray
    ) -> np.ndarray:
        return (depth >= depth_range[0]) & (depth <= depth_range[1])
