"""Camera and plane-sweep geometry shared by every component."""

from mvskit.geometry.camera import (
    back_project,
    crop_intrinsics,
    invert_rigid,
    pixel_grid,
    project,
    projection_matrix,
    relative_pose,
    relative_projection,
    scale_intrinsics,
)
from mvskit.geometry.heads import soft_argmax, upsample_confidence, winner_take_all
from mvskit.geometry.warping import homography, plane_sweep, sampling_grid, source_pixels

__all__ = [
    "back_project",
    "crop_intrinsics",
    "homography",
    "invert_rigid",
    "pixel_grid",
    "plane_sweep",
    "project",
    "projection_matrix",
    "relative_pose",
    "relative_projection",
    "sampling_grid",
    "scale_intrinsics",
    "soft_argmax",
    "source_pixels",
    "upsample_confidence",
    "winner_take_all",
]
