"""The MVSNet output layout that existing fusion tools read.

Per scan, under ``OUT/<scan>/``::

    depth_est/%08d.pfm        final depth (float32 z-depth, dataset unit)
    confidence/%08d.pfm       confidence of the same pixels (float32 in [0, 1])
    cams/%08d_cam.txt         camera of the depth map's pixels (K scaled to its resolution)
    images/%08d.jpg           the reference image as the network saw it (resized likewise)
    pair.txt                  the scan's view pairs
    previews/%08d_depth.png   depth colour map (robust percentile range)
    previews/%08d_confidence.png
    previews/%08d_sheet.png   contact sheet: image | depth | confidence [| ground truth | error]

Every file is written atomically: a temporary file in ``OUT/.mvskit-tmp/`` (removed on any
exit Python sees, swept by the next run after a kill), then a rename. ``OUT/.mvskit-output.json``
lists the scans mvskit wrote and those that are finished (their ``pair.txt`` is written
when the last view of the scan is), which ``--overwrite`` and ``--resume`` go by. The
camera's depth line is ``near interval 192 far`` from the sample's depth range.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvskit.inference.previews import (
    confidence_preview,
    contact_sheet,
    depth_preview,
    error_preview,
    robust_range,
    to_uint8_image,
)
from mvskit.io import ViewPair, write_cam, write_image, write_pair, write_pfm
from mvskit.io.output import OutputFolder, scratch

NUM_DEPTH_PLANES = 192


@dataclass
class ViewResult:
    """One reference view's outputs, as NumPy arrays at the depth map's resolution.

    Attributes:
        scan: scan (scene) name.
        view: the reference view id.
        sources: the source view ids used.
        depth: :math:`(h, w)` float32.
        confidence: :math:`(h, w)` float32.
        image: :math:`(h, w, 3)` uint8 reference image.
        K: :math:`(3, 3)` intrinsics of the depth map's pixels.
        cam_from_world: :math:`(4, 4)`.
        depth_range: ``(near, far)``.
        gt_depth, gt_mask: optional :math:`(h, w)` ground truth.
    """

    scan: str
    view: int
    sources: list[int]
    depth: np.ndarray
    confidence: np.ndarray
    image: np.ndarray
    K: np.ndarray
    cam_from_world: np.ndarray
    depth_range: tuple[float, float]
    gt_depth: np.ndarray | None = None
    gt_mask: np.ndarray | None = None


class MVSNetWriter:
    """Writes :class:`ViewResult` objects into the MVSNet output layout under ``root``."""

    def __init__(self, root: Path, *, previews: bool = True, command: str = "infer") -> None:
        self.root = Path(root)
        self.previews = previews
        self.output = OutputFolder(self.root, command)
        self._recorded: set[str] = set()

    @contextlib.contextmanager
    def session(self) -> Iterator[None]:
        """While it is active, temporary files go to ``OUT/.mvskit-tmp/`` (see
        :func:`~mvskit.io.output.scratch`)."""
        with scratch(self.root):
            yield

    def scan_dir(self, scan: str) -> Path:
        return self.root / scan

    def write(self, r: ViewResult) -> None:
        if r.scan not in self._recorded:
            self.output.record([r.scan])
            self._recorded.add(r.scan)
        base = self.scan_dir(r.scan)
        name = f"{r.view:08d}"
        write_pfm(base / "depth_est" / f"{name}.pfm", r.depth.astype(np.float32))
        write_pfm(base / "confidence" / f"{name}.pfm", r.confidence.astype(np.float32))
        near, far = (float(v) for v in r.depth_range)
        interval = (far - near) / (NUM_DEPTH_PLANES - 1)
        write_cam(
            base / "cams" / f"{name}_cam.txt",
            r.K.astype(np.float32),
            r.cam_from_world.astype(np.float32),
            near,
            interval,
            NUM_DEPTH_PLANES,
            far,
        )
        write_image(base / "images" / f"{name}.jpg", r.image)
        if self.previews:
            self._previews(base / "previews", name, r)

    def _previews(self, folder: Path, name: str, r: ViewResult) -> None:
        valid = np.isfinite(r.depth) & (r.depth > 0)
        rng = robust_range(r.depth, valid)
        if r.gt_depth is not None:
            gt_valid = (r.gt_mask if r.gt_mask is not None else r.gt_depth > 0) & np.isfinite(
                r.gt_depth
            )
            rng = robust_range(r.gt_depth, gt_valid) or rng
        depth_rgb = depth_preview(r.depth, valid, value_range=rng)
        conf_rgb = confidence_preview(r.confidence)
        write_image(folder / f"{name}_depth.png", depth_rgb)
        write_image(folder / f"{name}_confidence.png", conf_rgb)
        panels = [("image", r.image), ("depth", depth_rgb), ("confidence", conf_rgb)]
        if r.gt_depth is not None:
            panels.append(("ground truth", depth_preview(r.gt_depth, gt_valid, value_range=rng)))
            error = np.abs(r.depth.astype(np.float64) - r.gt_depth)
            panels.append(("abs error", error_preview(error, gt_valid & valid)))
        write_image(folder / f"{name}_sheet.png", contact_sheet(panels))

    def write_pairs(self, scan: str, pairs: list[ViewPair] | list[tuple[int, list[int]]]) -> None:
        write_pair(self.scan_dir(scan) / "pair.txt", pairs)

    def finish_scan(self, scan: str, pairs: list[ViewPair] | list[tuple[int, list[int]]]) -> None:
        """Writes the scan's ``pair.txt`` and records it as finished."""
        self.write_pairs(scan, pairs)
        self.output.record([], finished=[scan])


def image_for_output(image_chw: np.ndarray, stride: int = 1) -> np.ndarray:
    """The reference image :math:`(3, H, W)` in [0, 1] as ``uint8`` :math:`(h, w, 3)`,
    sampled at every ``stride``-th pixel like a stride-``stride`` depth map."""
    return to_uint8_image(image_chw)[::stride, ::stride]
