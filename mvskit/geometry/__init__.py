"""Camera and plane-sweep geometry shared by every component."""

from mvskit.geometry import camera
from mvskit.geometry.camera import *  # noqa: F403 (the names of camera.__all__)
from mvskit.geometry.heads import soft_argmax, upsample_confidence, winner_take_all
from mvskit.geometry.warping import homography, plane_sweep, sampling_grid, source_pixels

__all__ = [
    *camera.__all__,
    "homography",
    "plane_sweep",
    "sampling_grid",
    "soft_argmax",
    "source_pixels",
    "upsample_confidence",
    "winner_take_all",
]
