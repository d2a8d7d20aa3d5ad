"""The generic MVSNet test layout (DTU test data, user data, ``mvskit synth`` and
``mvskit colmap2mvs`` output)::

    ROOT/<scan>/pair.txt
    ROOT/<scan>/images/<view:08d>.jpg     (or .png ...; images_post/ wins when present)
    ROOT/<scan>/cams/<view:08d>_cam.txt   (K belongs to the stored image)
    ROOT/<scan>/depths/<view:08d>.pfm     (optional ground truth)
    ROOT/<scan>/masks/<view:08d>.png      (optional validity of the ground truth)

Defaults are those of the official test loader ``general_eval4``: the first
``num_views - 1`` sources of each pair entry (the first one repeated when there are fewer),
the float32 ``arange`` depth rule over 192 planes; the interval scale is 1 (the DTU scripts
pass 1.06) and images keep their size (``resize="official:864x1152"`` is the DTU setting).
"""

from __future__ import annotations

from mvskit.data.base import ScanFolderDataset, ViewFiles
from mvskit.io.image import find_image


class MVSNetDataset(ScanFolderDataset):
    """Scans in the MVSNet test layout (see the module docstring)."""

    kind = "mvsnet"

    def layout_hint(self) -> str:
        return "expected ROOT/<scan>/pair.txt, cams/ and images/"

    def view_files(self, scan: str, view: int, light: int | None) -> ViewFiles:
        folder = self.scan_dir(scan)
        stem = f"{view:08d}"
        post = folder / "images_post" / f"{stem}.jpg"
        image = post if post.is_file() else find_image(folder / "images", stem)
        return ViewFiles(
            image=image,
            cam=folder / "cams" / f"{stem}_cam.txt",
            depth=folder / "depths" / f"{stem}.pfm",
            mask=folder / "masks" / f"{stem}.png",
        )
