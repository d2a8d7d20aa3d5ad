"""Fusing a scene into a PLY file, streaming over reference views.

Memory holds one reference view's working set, the scene's view cache and (only with
voxel downsampling) the occupied voxels; points go to the PLY body as each view is done,
and the file appears atomically when every view has been fused.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from mvskit.fusion.diagnosis import FusionStatistics, empty_cloud_hint
from mvskit.fusion.voxel import VoxelGrid
from mvskit.io import write_mask
from mvskit.io.output import scratch
from mvskit.io.ply import PlyWriter
from mvskit.kernel.interfaces.fuser import Fuser, FusionView


@dataclass
class FusionReport:
    """What :func:`fuse_to_ply` did.

    Attributes:
        ply: the file written.
        points: points in it.
        views: reference views fused.
        seconds: wall time.
        per_view: one entry per reference view: ``view`` (name or index), ``points``,
            ``photo``, ``geo`` and ``final`` (fractions of pixels passing each mask; the
            geometric test runs only on photometric passes unless the fuser has
            ``full_masks``, so ``geo`` then counts pixels passing both).
        fuser: the fuser's config as a config file holds it (a Tanks and Temples
            ``scene`` stands for its preset values).
        empty: when no point was kept, why (the confidence and consistency statistics
            seen) and which settings to try (:func:`~mvskit.fusion.diagnosis.empty_cloud_hint`);
            ``None`` otherwise.
    """

    ply: Path
    points: int
    views: int
    seconds: float
    per_view: list[dict[str, Any]] = field(default_factory=list)
    fuser: dict[str, Any] = field(default_factory=dict)
    empty: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "ply": str(self.ply),
            "points": self.points,
            "views": self.views,
            "seconds": round(self.seconds, 3),
            "fuser": self.fuser,
            "per_view": self.per_view,
            **({"empty": self.empty} if self.empty else {}),
        }


def fuse_to_ply(
    fuser: Fuser,
    views: Sequence[FusionView],
    out: str | os.PathLike[str],
    *,
    refs: Sequence[int] | None = None,
    progress: bool = True,
    masks_dir: str | os.PathLike[str] | None = None,
    scene: str | None = None,
) -> FusionReport:
    """Fuses ``views`` with ``fuser`` into the PLY file ``out``.

    Args:
        refs: the reference views to fuse (default: every view with sources, in order).
        scene: the scene's name, for fusers whose settings depend on it (see
            :meth:`~mvskit.kernel.interfaces.fuser.Fuser.for_scene`); default: ``views.name``
            where ``views`` has one (an :class:`~mvskit.fusion.scene.MVSNetScene` does).
        progress: show a progress bar.
        masks_dir: also write each view's ``<name>_photo.png``, ``<name>_geo.png`` and
            ``<name>_final.png`` masks there (as the official scripts do).
    """
    start = time.perf_counter()
    scene = scene if scene is not None else getattr(views, "name", None)
    if scene is not None:
        fuser = fuser.for_scene(scene)
    grid = VoxelGrid(fuser.voxel_size) if fuser.voxel_size else None
    per_view: list[dict[str, Any]] = []
    stats = FusionStatistics()
    with scratch(Path(out).parent):  # the PLY body streams into the folder's .mvskit-tmp/
        writer = PlyWriter(out)
        try:
            order = fuser.references(views) if refs is None else list(refs)
            with tqdm(
                total=len(order),
                desc=f"fusing ({fuser.component_name()})",
                unit="view",
                disable=not progress,
            ) as bar:
                for result in fuser.iter_fuse(views, order):
                    bar.set_postfix(points=len(result.points), refresh=False)
                    bar.update(1)
                    pts = result.points
                    if grid is not None:
                        grid.add(pts)
                    else:
                        writer.add(pts.xyz, pts.rgb)
                    ref_view = views[result.ref]
                    stats.add(
                        ref_view.depth,
                        ref_view.confidence,
                        result.photo_mask,
                        result.geo_mask,
                        result.final_mask,
                    )
                    name = ref_view.name or f"{result.ref:08d}"
                    if masks_dir is not None:
                        folder = Path(masks_dir)
                        for key, mask in (
                            ("photo", result.photo_mask),
                            ("geo", result.geo_mask),
                            ("final", result.final_mask),
                        ):
                            write_mask(folder / f"{name}_{key}.png", mask.cpu().numpy())
                    per_view.append(
                        {
                            "view": name,
                            "points": len(pts),
                            "photo": round(float(result.photo_mask.float().mean()), 6),
                            "geo": round(float(result.geo_mask.float().mean()), 6),
                            "final": round(float(result.final_mask.float().mean()), 6),
                        }
                    )
            if grid is not None:
                cloud = grid.cloud()
                writer.add(cloud.xyz, cloud.rgb)
            path = writer.close()
        except BaseException:
            writer.abort()
            raise
    return FusionReport(
        ply=path,
        points=writer.count,
        views=len(per_view),
        seconds=time.perf_counter() - start,
        per_view=per_view,
        fuser=fuser.config.model_dump(mode="json"),
        empty=empty_cloud_hint(stats, fuser) if writer.count == 0 else None,
    )
