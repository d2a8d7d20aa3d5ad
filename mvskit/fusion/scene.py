"""A scene in the MVSNet output layout, as fusion views loaded on demand.

Layout (what ``mvskit infer`` and the official test scripts write)::

    SCENE/depth_est/%08d.pfm     depth
    SCENE/confidence/%08d.pfm    confidence
    SCENE/cams/%08d_cam.txt      camera of the depth map's pixels (depth line not needed)
    SCENE/images/%08d.jpg        colours (any suffix mvskit.io.find_image knows)
    SCENE/pair.txt               reference views and their sources, in fusion order

Views are held in a small least-recently-used cache, so memory stays bounded on scenes
of any length. A view needed only as a source (:meth:`MVSNetScene.source_view`) is loaded
without decoding its image, which fusion never reads there. An image larger than its
depth map by an integer factor ``k`` is sampled at every ``k``-th pixel (the strided
convention of the depth map's intrinsics).
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import overload

import numpy as np
import torch

from mvskit.io import (
    DataError,
    MissingFileError,
    find_image,
    read_cam,
    read_image,
    read_pair,
    read_pfm,
)
from mvskit.kernel.interfaces.fuser import FusionView


class MVSNetScene(Sequence[FusionView]):
    """The views of one scene folder, in ``pair.txt`` order (views that appear only as
    sources follow, without sources of their own).

    Args:
        folder: the scene folder.
        pair_file: the pair file (default ``folder/pair.txt``).
        cache_views: how many loaded views to keep.
    """

    def __init__(
        self,
        folder: str | os.PathLike[str],
        pair_file: str | os.PathLike[str] | None = None,
        cache_views: int = 24,
    ) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise NotADirectoryError(f"{self.folder}: scene folder not found")
        self.pair_file = Path(pair_file) if pair_file is not None else self.folder / "pair.txt"
        pairs = read_pair(self.pair_file)
        ids: list[int] = []
        sources: dict[int, list[int]] = {}
        for p in pairs:
            if p.ref not in sources:
                ids.append(p.ref)
                sources[p.ref] = list(p.sources)
        for p in pairs:
            for s in p.sources:
                if s not in sources:
                    ids.append(s)
                    sources[s] = []
        self.ids = ids
        self._pos = {v: i for i, v in enumerate(ids)}
        self._sources = sources
        self._cache: OrderedDict[int, FusionView] = OrderedDict()
        self._geometry: OrderedDict[int, FusionView] = OrderedDict()  # views without colours
        self.cache_views = max(1, cache_views)
        self.check_files()

    @property
    def name(self) -> str:
        """The scene folder's name (of the resolved path for ``.``)."""
        return self.folder.name or self.folder.resolve().name

    def paths(self, view: int) -> dict[str, Path]:
        stem = f"{view:08d}"
        return {
            "depth": self.folder / "depth_est" / f"{stem}.pfm",
            "confidence": self.folder / "confidence" / f"{stem}.pfm",
            "cam": self.folder / "cams" / f"{stem}_cam.txt",
        }

    def check_files(self) -> None:
        """Raises :class:`MissingFileError` listing every missing file (up to ten)."""
        missing: list[Path | None] = []
        for v in self.ids:
            missing += [p for p in self.paths(v).values() if p is not None and not p.is_file()]
            try:
                find_image(self.folder / "images", f"{v:08d}")
            except MissingFileError as exc:
                missing.append(exc.path)
        if missing:
            shown = ", ".join(str(p) for p in missing[:10])
            more = f" and {len(missing) - 10} more" if len(missing) > 10 else ""
            raise MissingFileError(
                self.folder, f"{len(missing)} files of the MVSNet layout are missing: {shown}{more}"
            )

    def __len__(self) -> int:
        return len(self.ids)

    @overload
    def __getitem__(self, index: int) -> FusionView: ...

    @overload
    def __getitem__(self, index: slice) -> list[FusionView]: ...

    def __getitem__(self, index: int | slice) -> FusionView | list[FusionView]:
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        index = self._wrap(index)
        if index in self._cache:
            return _recent(self._cache, index)
        geometry = self._geometry.pop(index, None)
        if geometry is not None:
            view = replace(geometry, image=self._image(index, tuple(geometry.depth.shape)))
        else:
            view = self._load(index)
        return _keep(self._cache, index, view, self.cache_views)

    def source_view(self, index: int) -> FusionView:
        """The view at ``index`` for use as a source view: depth, confidence and cameras
        as ``self[index]`` has them, but unless the view is loaded already its image is
        not decoded (``image`` is an all-zero placeholder of the right shape)."""
        index = self._wrap(index)
        if index in self._cache:
            return _recent(self._cache, index)
        if index in self._geometry:
            return _recent(self._geometry, index)
        return _keep(self._geometry, index, self._load(index, image=False), self.cache_views)

    def _wrap(self, index: int) -> int:
        """``index`` in ``[0, len)``, negative indices counted from the end."""
        if not -len(self) <= index < len(self):
            raise IndexError(f"view index {index} out of range for {len(self)} views")
        return index % len(self)

    def _image(self, index: int, shape: tuple[int, ...]) -> torch.Tensor:
        image_path = find_image(self.folder / "images", f"{self.ids[index]:08d}")
        image = _match_size(read_image(image_path), shape, image_path)
        return torch.from_numpy(np.array(image, dtype=np.uint8, copy=True))

    def _load(self, index: int, image: bool = True) -> FusionView:
        vid = self.ids[index]
        paths = self.paths(vid)
        depth = read_pfm(paths["depth"])
        conf = read_pfm(paths["confidence"])
        for key, arr in (("depth", depth), ("confidence", conf)):
            if arr.ndim != 2:
                raise DataError(paths[key], f"expected a one-channel map, got shape {arr.shape}")
        if conf.shape != depth.shape:
            raise DataError(
                paths["confidence"],
                f"size {conf.shape[1]}x{conf.shape[0]} differs from the depth map's "
                f"{depth.shape[1]}x{depth.shape[0]}",
            )
        cam = read_cam(paths["cam"], check_depth=False)
        H, W = depth.shape
        if image:
            colours = self._image(index, (H, W))
        else:
            colours = torch.zeros((1, 1, 3), dtype=torch.uint8).expand(H, W, 3)
        return FusionView(
            depth=torch.from_numpy(np.ascontiguousarray(depth, dtype=np.float32)),
            confidence=torch.from_numpy(np.ascontiguousarray(conf, dtype=np.float32)),
            image=colours,
            K=torch.from_numpy(np.asarray(cam.K, dtype=np.float32)),
            cam_from_world=torch.from_numpy(np.asarray(cam.cam_from_world, dtype=np.float32)),
            sources=[self._pos[s] for s in self._sources[vid]],
            name=f"{vid:08d}",
        )

    def view_id(self, index: int) -> int:
        """The file id of the view at ``index``."""
        return self.ids[index]


def _recent(cache: OrderedDict[int, FusionView], index: int) -> FusionView:
    """The cached view at ``index``, marked as the most recently used."""
    cache.move_to_end(index)
    return cache[index]


def _keep(
    cache: OrderedDict[int, FusionView], index: int, view: FusionView, size: int
) -> FusionView:
    """``view`` cached at ``index``; the least recently used beyond ``size`` views goes."""
    cache[index] = view
    if len(cache) > size:
        cache.popitem(last=False)
    return view


def _match_size(image: np.ndarray, shape: Sequence[int], path: Path) -> np.ndarray:
    H, W = shape
    h, w = image.shape[:2]
    if (h, w) == (H, W):
        return image
    if h % H == 0 and w % W == 0 and h // H == w // W:
        k = h // H
        return image[::k, ::k]
    raise DataError(
        path,
        f"image is {h}x{w} (HxW) but its depth map is {H}x{W} (expected the same size or "
        f"an integer multiple)",
    )
