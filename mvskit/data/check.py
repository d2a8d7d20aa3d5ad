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
from mvskit.io.cam import Camera
from mvskit.io.errors import DataError, MissingFileError, Problem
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


class _Checker:
    def __init__(self, dataset: MVSDataset) -> None:
        self.ds = dataset
        self.problems: list[Problem] = list(dataset.problems)
        self.cams: dict[Any, Camera | None] = {}
        self.sizes: dict[Any, tuple[int, int] | None] = {}
        self.files: dict[Any, ViewFiles | None] = {}
        self.reported: set[Any] = set()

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
        for path, reader in ((files.depth, pfm_size), (files.mask, image_size)):
            if path is None or not path.is_file():
                continue
            if self.ds.kind == "dtu_train" and self.ds.depth_source == "raw":  # type: ignore[attr-defined]
                continue  # raw maps are larger by design; checked when loading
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
                        f"{files.image} is {size[0]}x{size[1]} (expected {want[0]}x{want[1]})",
                    )
                )

    def run(self) -> list[Problem]:
        ds = self.ds
        for entry in ds.entries:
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
                if ref_cam is not None and cam is not None and rng is not None and size:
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
        if not ds.entries and not self.problems:
            self.problems.append(Problem(ds.root, "the dataset has no usable sample"))
        return self.problems


def check_dataset(
    dataset: MVSDataset | str | os.PathLike[str], kind: str = "auto", **options: Any
) -> list[Problem]:
    """Every problem of a dataset, as :class:`~mvskit.io.Problem` records (empty when it is
    clean). Pass a built dataset, or a root with ``kind`` (``"auto"`` detects it) and the
    options :func:`~mvskit.data.build_dataset` takes."""
    if not isinstance(dataset, MVSDataset):
        from mvskit.data.factory import build_dataset

        dataset = build_dataset(kind, dataset, strict=False, **options)
    return _Checker(dataset).run()
