"""Depth-map fusion: geometric-consistency fusers, voxel downsampling, scene I/O.

Registered fusers (kind ``fuser``): ``mvskit.dynamic_dtu``, ``mvskit.dynamic_tnt``,
``mvskit.pcd``. See ``docs/fusion.md``.
"""

from mvskit.fusion.base import ConsistencyFuser, FuserSettings
from mvskit.fusion.build import build_fuser
from mvskit.fusion.consistency import (
    ConsistencyLevels,
    ConsistencyResult,
    PairCameras,
    check_consistency,
)
from mvskit.fusion.dynamic import DynamicFuser, DynamicSettings, dynamic_levels
from mvskit.fusion.dynamic_dtu import DynamicDTUFuser
from mvskit.fusion.dynamic_tnt import DynamicTnTFuser
from mvskit.fusion.pcd import PcdFuser
from mvskit.fusion.remap import PaddedImages, remap_bilinear
from mvskit.fusion.run import FusionReport, fuse_to_ply
from mvskit.fusion.scene import MVSNetScene
from mvskit.fusion.voxel import VoxelGrid, voxel_downsample
from mvskit.kernel.interfaces.fuser import Fuser, FusionView, PointCloud, ViewFusion

FUSERS = (DynamicDTUFuser, DynamicTnTFuser, PcdFuser)

__all__ = [
    "FUSERS",
    "ConsistencyFuser",
    "ConsistencyLevels",
    "ConsistencyResult",
    "DynamicDTUFuser",
    "DynamicFuser",
    "DynamicSettings",
    "DynamicTnTFuser",
    "Fuser",
    "FuserSettings",
    "FusionReport",
    "FusionView",
    "MVSNetScene",
    "PaddedImages",
    "PairCameras",
    "PcdFuser",
    "PointCloud",
    "ViewFusion",
    "VoxelGrid",
    "build_fuser",
    "check_consistency",
    "dynamic_levels",
    "fuse_to_ply",
    "remap_bilinear",
    "voxel_downsample",
]
