"""Tanks and Temples (intermediate and advanced) in the MVSNet layout::

    ROOT/<split>/<scene>/pair.txt
    ROOT/<split>/<scene>/images/<view:08d>.jpg      1920x1080 (some scenes 2048x1080)
    ROOT/<split>/<scene>/cams/<view:08d>_cam.txt    K of the full image

The short-range camera sets give the depth line as ``MIN MAX`` (or ``MIN INTERVAL NUM
MAX``); the range is ``[first, last]`` value, as the official loaders read it. The default
policy crops the height to a multiple of 64 around the centre (1080 -> 1024, the official
crop of 28 rows top and bottom); ``cams_dir`` selects another camera folder. ROOT may also be
the split folder itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mvskit.data.base import ScanFolderDataset, ViewFiles
from mvskit.io.image import find_image

SCENES = {
    "intermediate": [
        "Family",
        "Francis",
        "Horse",
        "Lighthouse",
        "M60",
        "Panther",
        "Playground",
        "Train",
    ],
    "advanced": ["Auditorium", "Ballroom", "Courtroom", "Museum", "Palace", "Temple"],
}


class TanksDataset(ScanFolderDataset):
    """Tanks and Temples (see the module docstring). Extra options: ``split``
    (``"intermediate"`` or ``"advanced"``), ``cams_dir`` (default ``"cams"``)."""

    kind = "tanks"
    default_num_views = 11
    default_depth_end = "file"
    default_resize = "crop:64"

    def __init__(
        self, root: Any, *, split: str = "intermediate", cams_dir: str = "cams", **options: Any
    ) -> None:
        if split not in SCENES:
            raise ValueError(f"split must be one of {', '.join(SCENES)}, got {split!r}")
        self.split = split
        self.cams_dir = cams_dir
        base = Path(root)
        self.split_dir = base / split if (base / split).is_dir() else base
        super().__init__(root, **options)

    def layout_hint(self) -> str:
        return f"expected ROOT/{self.split}/<scene>/pair.txt, cams/ and images/"

    def scans_root(self) -> Path:
        return self.split_dir

    def discover_scans(self) -> list[str]:
        """The split's official scenes first (in the official order), then any others."""
        found = super().discover_scans()
        known = [s for s in SCENES[self.split] if s in found]
        return known + [s for s in found if s not in known]

    def view_files(self, scan: str, view: int, light: int | None) -> ViewFiles:
        folder = self.scan_dir(scan)
        return ViewFiles(
            image=find_image(folder / "images", f"{view:08d}"),
            cam=folder / self.cams_dir / f"{view:08d}_cam.txt",
        )
