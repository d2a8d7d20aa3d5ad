"""The abstract interfaces every component implements."""

from mvskit.kernel.interfaces.component import Component, ComponentKind
from mvskit.kernel.interfaces.cost_aggregator import AggregatedCost, CostAggregator
from mvskit.kernel.interfaces.depth_sampler import DepthSampler
from mvskit.kernel.interfaces.feature_extractor import FeatureExtractor
from mvskit.kernel.interfaces.fuser import Fuser, FusionView, PointCloud, ViewFusion
from mvskit.kernel.interfaces.loss import Loss, LossOutput
from mvskit.kernel.interfaces.regularizer import Regularizer

__all__ = [
    "AggregatedCost",
    "Component",
    "ComponentKind",
    "CostAggregator",
    "DepthSampler",
    "FeatureExtractor",
    "Fuser",
    "FusionView",
    "Loss",
    "LossOutput",
    "PointCloud",
    "Regularizer",
    "ViewFusion",
]
