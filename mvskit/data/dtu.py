"""The DTU layouts.

Training layout (the MVSNet preprocessing of DTU; also written by ``mvskit synth``)::

    ROOT/Cameras/pair.txt                               shared by every scan
    ROOT/Cameras/train/<view:08d>_cam.txt               K at 1/4 of the training images
    ROOT/Rectified/<scan>_train/rect_<view+1:03d>_<light>_r5000.png   lights 0-6, 640x512
    ROOT/Depths_raw/<scan>/depth_map_<view:04d>.pfm     1600x1200 (x2 of the images + margin)
    ROOT/Depths_raw/<scan>/depth_visual_<view:04d>.png  valid where > 10
    ROOT/Depths/<scan>_train/depth_map_<view:04d>.pfm   optional, at 1/4 of the images
    ROOT/Rectified_raw/<scan>/rect_...png               optional 1600x1200 images

The stored training cameras belong to a quarter of the image, so K is multiplied by 4. Raw
depth follows the official recipe: nearest-neighbour halving, then a centre crop to the
image (1600x1200 -> 800x600 -> 640x512). ``depth_source="low"`` uses ``Depths/`` instead,
repeated 4x4 (coarse). ``resolution="raw"`` uses ``Rectified_raw/`` centre-cropped to
1280x1024 (K x 8 of the stored one) with the raw depth cropped alike. The depth range is
``[min, min + 192 interval]`` with interval x 1.06, as in training.

Test layout (GeoMVSNet's DTU test loader)::

    ROOT/Cameras/pair.txt
    ROOT/Cameras/<view:08d>_cam.txt                     K of the full-resolution image
    ROOT/Rectified/<scan>/rect_<view+1:03d>_3_r5000.png

with light 3, the official resize inside 1200x1600 to multiples of 64 and the range
``[min, min + 191.5 interval]``. (ICG-MVSNet and MVSTER read DTU test data in the generic
MVSNet layout instead: :class:`~mvskit.data.mvsnet.MVSNetDataset`.)
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mvskit.data.base import MVSDataset, ViewFiles, check_map_size, natural_key
from mvskit.data.resize import ResizePlan
from mvskit.io.errors import DataError, MissingFileError
from mvskit.io.image import read_mask
from mvskit.io.pair import read_pair
from mvskit.io.pfm import read_pfm

RAW_CROP = (1024, 1280)


def _lights_of(folder: Path, view: int) -> list[int]:
    pattern = re.compile(rf"rect_{view + 1:03d}_(\d+)_r5000\.png$")
    found = sorted(
        int(m.group(1))
        for p in folder.glob(f"rect_{view + 1:03d}_*_r5000.png")
        if (m := pattern.match(p.name))
    )
    return found


class _DTULayout(MVSDataset):
    """What both DTU layouts share: one pair file for every scan, and scan folders under
    ``Rectified/``."""

    def pair_file(self, scan: str) -> Path:
        return self.root / "Cameras" / "pair.txt"

    def rectified_folders(self) -> list[str]:
        """The names of the folders of ``Rectified/`` (none when it is missing)."""
        folder = self.root / "Rectified"
        if not folder.is_dir():
            return []
        return [p.name for p in folder.iterdir() if p.is_dir()]


class DTUTrainDataset(_DTULayout):
    """DTU in the training layout (see the module docstring).

    Extra options: ``lights`` (``None``: every light found for the scan's first view, which
    is 0-6 for DTU; or a list), ``depth_source`` (``"raw"`` or ``"low"``), ``resolution``
    (``"mid"`` or ``"raw"``).
    """

    kind = "dtu_train"
    intrinsics_factor = 4.0
    default_interval_scale = 1.06
    default_depth_end = "full"

    def __init__(
        self,
        root: Any,
        *,
        lights: list[int] | None = None,
        depth_source: str = "raw",
        resolution: str = "mid",
        **options: Any,
    ) -> None:
        if depth_source not in ("raw", "low"):
            raise ValueError(f"depth_source must be 'raw' or 'low', got {depth_source!r}")
        if resolution not in ("mid", "raw"):
            raise ValueError(f"resolution must be 'mid' or 'raw', got {resolution!r}")
        if resolution == "raw" and depth_source == "low":
            raise ValueError(
                "depth_source='low' (Depths/, at 1/4 of the 640x512 images) cannot serve "
                "resolution='raw' (1280x1024 crops of Rectified_raw/); use depth_source='raw'"
            )
        self.light_list = list(lights) if lights is not None else None
        self.depth_source = depth_source
        self.resolution = resolution
        if resolution == "raw":
            self.intrinsics_factor = 8.0
        super().__init__(root, **options)

    def layout_hint(self) -> str:
        return "expected ROOT/Cameras/pair.txt, Cameras/train/ and Rectified/<scan>_train/"

    def discover_scans(self) -> list[str]:
        found = [n[: -len("_train")] for n in self.rectified_folders() if n.endswith("_train")]
        return sorted(found, key=natural_key)

    def scan_dir(self, scan: str) -> Path:
        if self.resolution == "raw":
            return self.root / "Rectified_raw" / scan
        return self.root / "Rectified" / f"{scan}_train"

    def lights(self, scan: str) -> list[int | None]:
        if self.light_list is not None:
            return list(self.light_list)
        path = self.pair_file(scan)
        if not path.is_file():
            raise MissingFileError(path, "pair file not found")
        first = read_pair(path)[0].ref
        found = _lights_of(self.scan_dir(scan), first)
        if not found:
            raise MissingFileError(
                self.scan_dir(scan) / f"rect_{first + 1:03d}_3_r5000.png",
                "no image of the scan's first view under any light",
            )
        return list(found)

    def view_files(self, scan: str, view: int, light: int | None) -> ViewFiles:
        image = self.scan_dir(scan) / f"rect_{view + 1:03d}_{light}_r5000.png"
        if self.depth_source == "low":
            folder = self.root / "Depths" / f"{scan}_train"
        else:
            folder = self.root / "Depths_raw" / scan
        return ViewFiles(
            image=image,
            cam=self.root / "Cameras" / "train" / f"{view:08d}_cam.txt",
            depth=folder / f"depth_map_{view:04d}.pfm",
            mask=folder / f"depth_visual_{view:04d}.png",
        )

    def expected_map_size(self, image_size: tuple[int, int]) -> tuple[int, int] | None:
        if self.depth_source == "low":
            return image_size[0] // 4, image_size[1] // 4
        return None  # raw maps are larger by design; checked after the official processing

    def _target_size(self, image_size: tuple[int, int]) -> tuple[int, int]:
        """The size of the image the network gets (and of its ground truth) for a stored
        image of ``image_size``: the raw images are cropped to :data:`RAW_CROP`."""
        return RAW_CROP if self.resolution == "raw" else image_size

    def _process(
        self, values: np.ndarray, path: Path, files: ViewFiles, size: tuple[int, int]
    ) -> np.ndarray:
        h, w = values.shape[:2]
        if self.depth_source == "low":
            check_map_size(path, (h, w), files.image, (size[0] // 4, size[1] // 4))
            out = np.repeat(np.repeat(values, 4, axis=0), 4, axis=1)
            return np.ascontiguousarray(out[: size[0], : size[1]])
        if self.resolution == "mid":
            values = cv2.resize(values, (w // 2, h // 2), interpolation=cv2.INTER_NEAREST)
            h, w = values.shape[:2]
        th, tw = self._target_size(size)
        if h < th or w < tw:
            raise DataError(
                path,
                f"mismatched map size: {values.shape[0]}x{values.shape[1]} after the official "
                f"processing is smaller than the image {files.image} ({th}x{tw})",
            )
        top, left = (h - th) // 2, (w - tw) // 2
        return np.ascontiguousarray(values[top : top + th, left : left + tw])

    def read_depth(
        self, path: Path, files: ViewFiles, image_size: tuple[int, int], scale: float
    ) -> np.ndarray:
        depth = np.asarray(read_pfm(path), dtype=np.float32)
        if scale != 1.0:
            depth = depth * np.float32(scale)
        return self._process(depth, path, files, image_size)

    def ground_truth_mask(
        self, depth: np.ndarray, files: ViewFiles, size: tuple[int, int], depth_range: np.ndarray
    ) -> np.ndarray:
        if files.mask is not None and files.mask.is_file():
            valid = read_mask(files.mask).astype(np.float32)
            mask = self._process(valid, files.mask, files, size) > 0.5
        else:
            mask = np.ones(self._target_size(size), dtype=bool)
        return mask & np.isfinite(depth) & (depth > 0)

    def prepare(
        self, image: np.ndarray, K: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, ResizePlan]:
        if self.resolution == "raw":
            h, w = image.shape[:2]
            top, left = (h - RAW_CROP[0]) // 2, (w - RAW_CROP[1]) // 2
            if top < 0 or left < 0:
                raise ValueError(
                    f"resolution='raw' needs images of at least "
                    f"{RAW_CROP[0]}x{RAW_CROP[1]}, got {h}x{w}"
                )
            image = np.ascontiguousarray(image[top : top + RAW_CROP[0], left : left + RAW_CROP[1]])
        return super().prepare(image, K)


class DTUTestDataset(_DTULayout):
    """DTU in GeoMVSNet's test layout (see the module docstring). Extra option: ``light``
    (default 3)."""

    kind = "dtu_test"
    default_interval_scale = 1.06
    default_depth_end = "half"
    default_resize = "official:1200x1600"

    def __init__(self, root: Any, *, light: int = 3, **options: Any) -> None:
        self.light = light
        super().__init__(root, **options)

    def layout_hint(self) -> str:
        return "expected ROOT/Cameras/pair.txt, Cameras/<view>_cam.txt and Rectified/<scan>/"

    def discover_scans(self) -> list[str]:
        found = [n for n in self.rectified_folders() if not n.endswith("_train")]
        return sorted(found, key=natural_key)

    def scan_dir(self, scan: str) -> Path:
        return self.root / "Rectified" / scan

    def lights(self, scan: str) -> list[int | None]:
        return [self.light]

    def view_files(self, scan: str, view: int, light: int | None) -> ViewFiles:
        return ViewFiles(
            image=self.root / "Rectified" / scan / f"rect_{view + 1:03d}_{light}_r5000.png",
            cam=self.root / "Cameras" / f"{view:08d}_cam.txt",
        )
