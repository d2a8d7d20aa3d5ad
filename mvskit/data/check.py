"""Checking a whole dataset and reporting every problem, not just the first.

For each scan: the pair file; every view it names (reference or source) must have a camera
file that reads and checks, and an image that decodes (its header is read); each
reference's depth range must be positive and increasing under the dataset's rule; ground
truth, where present, must match its image's size; the views of one sample must share one
image size (unless the dataset resizes sources); and, as a warning, each source must see the
reference's mid-depth point in front of it, which catches camera-to-world extrinsics stored
where world-to-camera ones belong.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from mvskit.data.base import MVSDataset, ViewFiles
from mvskit.data.depth import depth_hypotheses
from mvskit.data.factory import build_dataset
from mvskit.io.cam import Camera
from mvskit.io.errors import DataError, DatasetError, MissingFileError, Problem
from mvskit.io.image import image_size
from mvskit.io.pfm import pfm_size


def _sees(ref: Camera, src: Camera, depth: float, size: tuple[int, int]) -> str | None:
    """Why ``src`` does not see the point at ``depth`` on the reference's optical axis."""
    K = ref.K.astype(np.float64)
    ray = np.linalg.solve(K, np.array([K[0, 2], K[1, 2], 1.0]))
    E = ref.cam_from_world.astype(np.float64)
    point = E[:3, :3].T @ (ray * depth - E[:3, 3])
    S = src.cam_from_world.astype(np.float64)
    cam = S[:3, :3] @ point + S[:3, 3]
    if cam[2] <= 0:
        return "lies behind it"
    u, v, _ = src.K.astype(np.float64) @ (cam / cam[2])
    h, w = size
    if not (-w <= u <= 2 * w and -h <= v <= 2 * h):
        return f"projects far outside its image, at ({u:.0f}, {v:.0f})"
    return None


def _agreement(
    depth_a: np.ndarray, cam_a: Camera, depth_b: np.ndarray, cam_b: Camera
) -> float | None:
    """Fraction of view a's valid pixels that land, in view b, on b's depth within 1 %
    (``None`` when too few land inside b's image)."""
    H, W = depth_a.shape
    ys, xs = np.mgrid[0:H, 0:W]
    ok = depth_a > 0
    pix = np.stack([xs[ok], ys[ok], np.ones(ok.sum())]).astype(np.float64)
    Ea, Eb = cam_a.cam_from_world.astype(np.float64), cam_b.cam_from_world.astype(np.float64)
    cam = np.linalg.solve(cam_a.K.astype(np.float64), pix) * depth_a[ok]
    world = Ea[:3, :3].T @ (cam - Ea[:3, 3:])
    in_b = Eb[:3, :3] @ world + Eb[:3, 3:]
    uvw = cam_b.K.astype(np.float64) @ in_b
    front = uvw[2] > 0
    u = np.round(uvw[0] / np.where(front, uvw[2], 1)).astype(np.int64)
    v = np.round(uvw[1] / np.where(front, uvw[2], 1)).astype(np.int64)
    hb, wb = depth_b.shape
    inside = front & (u >= 0) & (u < wb) & (v >= 0) & (v < hb)
    if inside.sum() < 0.05 * max(1, ok.sum()):
        return 0.0 if ok.sum() else None
    found = depth_b[v[inside], u[inside]]
    valid = found > 0
    if valid.sum() == 0:
        return None
    rel = np.abs(found[valid] - in_b[2][inside][valid]) / in_b[2][inside][valid]
    return float(np.mean(rel < 0.01))


class _Checker:
    def __init__(self, dataset: MVSDataset, fast: bool = False) -> None:
        self.ds = dataset
        self.fast = fast
        self.problems: list[Problem] = list(dataset.problems)
        self.cams: dict[Any, Camera | None] = {}
        self.sizes: dict[Any, tuple[int, int] | None] = {}
        self.files: dict[Any, ViewFiles | None] = {}
        self.reported: set[Any] = set()
        self.pairs_seen: set[tuple[str, int, int]] = set()

    def add(self, err: DataError, severity: str = "error") -> None:
        key = (err.path, err.line, err.reason)
        if key not in self.reported:
            self.reported.add(key)
            self.problems.append(Problem.from_error(err, severity))

    def view(
        self, scan: str, vid: int, light: int | None, pair_file: Any, line: int, role: str
    ) -> tuple[ViewFiles | None, Camera | None, tuple[int, int] | None]:
        key = (scan, vid, light)
        if key not in self.files:
            try:
                files: ViewFiles | None = self.ds.view_files(scan, vid, light)
            except MissingFileError as err:
                self.add(DataError(pair_file, f"{role} view {vid} has no image: {err}", line))
                files = None
            cam = size = None
            if files is not None:
                if not files.cam.is_file():
                    self.add(
                        DataError(
                            pair_file, f"{role} view {vid} has no camera file {files.cam}", line
                        )
                    )
                else:
                    try:
                        cam = self.ds.camera(files)
                    except DataError as err:
                        self.add(err)
                if not files.image.is_file():
                    self.add(
                        DataError(pair_file, f"{role} view {vid} has no image {files.image}", line)
                    )
                else:
                    try:
                        size = image_size(files.image)
                    except DataError as err:
                        self.add(err)
            self.files[key], self.cams[key], self.sizes[key] = files, cam, size
        return self.files[key], self.cams[key], self.sizes[key]

    def ground_truth(self, files: ViewFiles, size: tuple[int, int]) -> None:
        want = self.ds.expected_map_size(size)
        if want is None:
            return
        for path, reader in ((files.depth, pfm_size), (files.mask, image_size)):
            if path is None or not path.is_file():
                continue
            try:
                got = reader(path)
            except DataError as err:
                self.add(err)
                continue
            if got != want:
                self.add(
                    DataError(
                        path,
                        f"mismatched map size: {got[0]}x{got[1]}, but the image "
                        f"{files.image} is {size[0]}x{size[1]}"
                        + (f" (expected {want[0]}x{want[1]})" if want != size else ""),
                    )
                )

    def consistency(self, entry: Any) -> None:
        """Reprojects the reference's ground truth into its first source's (once a scan)."""
        ds, pair = self.ds, entry.pair
        ref = self.view(entry.scan, pair.ref, entry.light, entry.pair_file, pair.line, "")
        src = self.view(entry.scan, pair.sources[0], entry.light, entry.pair_file, 0, "")
        if None in (*ref, *src):
            return
        maps = []
        for files, cam, size in (ref, src):
            assert files is not None and cam is not None and size is not None
            try:
                rng = depth_hypotheses(cam, ds.depth_end, ds.num_depth, ds.interval_scale)[0]
                gt = ds.read_ground_truth(files, size, 1.0, rng)
            except DataError:
                return  # reported elsewhere
            if gt is None:
                return
            maps.append(np.where(gt[1], gt[0], 0.0))
        assert ref[0] is not None and ref[1] is not None and src[1] is not None
        share = _agreement(maps[0], ref[1], maps[1], src[1])
        if share is not None and share < 0.3:
            self.add(
                DataError(
                    ref[0].depth,
                    f"the ground truth of views {pair.ref} and {pair.sources[0]} "
                    f"disagree: {100 * share:.0f}% of the reference's pixels reproject onto the "
                    "source's depth within 1% (expected most): are the extrinsics camera-to-world "
                    "instead of world-to-camera, or the intrinsics for another image size?",
                ),
                "warning",
            )

    def run(self) -> list[Problem]:
        ds = self.ds
        first: dict[str, Any] = {}
        for entry in ds.entries:
            first.setdefault(entry.scan, entry)
            pair = entry.pair
            line = pair.line
            ref_files, ref_cam, ref_size = self.view(
                entry.scan, pair.ref, entry.light, entry.pair_file, line, "reference"
            )
            if ref_cam is not None:
                try:
                    rng, _ = depth_hypotheses(
                        ref_cam, ds.depth_end, ds.num_depth, ds.interval_scale
                    )
                except DataError as err:
                    self.add(err)
                    rng = None
            else:
                rng = None
            if ref_files is not None and ref_size is not None and ds.ground_truth is not False:
                self.ground_truth(ref_files, ref_size)
            src_line = line + 1 if line else None
            for vid in pair.sources:
                files, cam, size = self.view(
                    entry.scan,
                    vid,
                    entry.light,
                    entry.pair_file,
                    src_line or 0,
                    f"source (of {pair.ref})",
                )
                if ref_size and size and size != ref_size and ds.size_mismatch == "error":
                    assert files is not None and ref_files is not None
                    self.add(
                        DataError(
                            files.image,
                            f"images of different sizes in one sample: "
                            f"{size[0]}x{size[1]}, but the reference {ref_files.image} is "
                            f"{ref_size[0]}x{ref_size[1]}",
                        )
                    )
                seen_key = (entry.scan, pair.ref, vid)
                if (
                    ref_cam is not None
                    and cam is not None
                    and rng is not None
                    and size
                    and (seen_key not in self.pairs_seen)
                ):
                    self.pairs_seen.add(seen_key)
                    why = _sees(ref_cam, cam, float(rng.mean()), size)
                    if why:
                        self.add(
                            DataError(
                                cam.path,
                                f"the mid-depth point of reference view {pair.ref} "
                                f"{why}: are these extrinsics camera-to-world instead of "
                                "world-to-camera, or is the depth range wrong?",
                            ),
                            "warning",
                        )
        if ds.ground_truth is not False and not self.fast:
            for entry in first.values():
                self.consistency(entry)
        if not ds.entries and not self.problems:
            self.problems.append(Problem(ds.root, "the dataset has no usable sample"))
        return self.problems


def check_dataset(
    dataset: MVSDataset | str | os.PathLike[str],
    kind: str = "auto",
    *,
    fast: bool = False,
    **options: Any,
) -> list[Problem]:
    """Every problem of a dataset, as :class:`~mvskit.io.Problem` records (empty when it is
    clean). Pass a built dataset, or a root with ``kind`` (``"auto"`` detects it) and the
    options :func:`~mvskit.data.build_dataset` takes.

    Args:
        fast: skip the one check that reads whole depth maps (the reprojection agreement
            of each scan's ground truth); cameras, depth ranges, pairs, image and map
            sizes are all checked from headers.
    """
    if not isinstance(dataset, MVSDataset):
        dataset = build_dataset(kind, dataset, strict=False, **options)
    return _Checker(dataset, fast=fast).run()


def require_clean(dataset: object, what: str = "dataset") -> None:
    """Raises :class:`~mvskit.io.errors.DatasetError` listing every error of the fast
    :func:`check_dataset` (warnings are not errors); a dataset that is not an
    :class:`MVSDataset` is not checked. ``mvskit train`` runs it before it writes a file."""
    if not isinstance(dataset, MVSDataset):
        return
    problems = [p for p in check_dataset(dataset, fast=True) if p.severity == "error"]
    if problems:
        raise DatasetError(problems, f"the {what} {dataset.root}")
