"""The abstract interfaces every component implements."""

from mvskit.interfaces.component import Component, ComponentKind
from mvskit.interfaces.cost_aggregator import AggregatedCost, CostAggregator
from mvskit.interfaces.depth_sampler import DepthSampler
from mvskit.interfaces.feature_extractor import FeatureExtractor
from mvskit.interfaces.fuser import Fuser, FusionView, PointCloud, ViewFusion
from mvskit.interfaces.loss import Loss, LossOutput
from mvskit.interfaces.regularizer import Regularizer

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
