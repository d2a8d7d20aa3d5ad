"""Neural building blocks shared by components of several plugins."""

from mvskit.nn.correlation import (
    group_correlation,
    softmax_view_weights,
    streamed_view_mean,
    weighted_view_mean,
)
from mvskit.nn.fpn import FPN4
from mvskit.nn.layers import (
    ConvBnReLU2d,
    DeconvBnReLU2d,
    PlaneConv3d,
    PlaneConvBnReLU3d,
    PlaneDeconvBnReLU3d,
    cat_channels,
    fold_batchnorm,
    from_plane_major,
    grouped_mean,
    to_plane_major,
)
from mvskit.nn.reg2d import Reg2d
from mvskit.nn.upsample import upsample2x

__all__ = [
    "FPN4",
    "ConvBnReLU2d",
    "DeconvBnReLU2d",
    "PlaneConv3d",
    "PlaneConvBnReLU3d",
    "PlaneDeconvBnReLU3d",
    "Reg2d",
    "cat_channels",
    "fold_batchnorm",
    "from_plane_major",
    "group_correlation",
    "grouped_mean",
    "softmax_view_weights",
    "streamed_view_mean",
    "to_plane_major",
    "upsample2x",
    "weighted_view_mean",
]
