"""Depth-map fusion: geometric-consistency fusers, voxel downsampling, scene I/O.

Registered fusers (kind ``fuser``): ``mvskit.dynamic_dtu``, ``mvskit.dynamic_tnt``,
``mvskit.pcd``. See ``docs/fusion.md``.
"""

from mvskit.fusion.base import ConsistencyFuser, FuserSettings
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
from mvskit.fusion.voxel import VoxelGrid, voxel_downsample
from mvskit.interfaces.fuser import Fuser, FusionView, PointCloud, ViewFusion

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
    "FusionView",
    "PaddedImages",
    "PairCameras",
    "PcdFuser",
    "PointCloud",
    "ViewFusion",
    "VoxelGrid",
    "check_consistency",
    "dynamic_levels",
    "remap_bilinear",
    "voxel_downsample",
]
