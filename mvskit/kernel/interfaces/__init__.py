"""The abstract interfaces every component implements."""

from mvskit.kernel.interfaces.component import (
    ALWAYS_PROVIDED,
    PREVIOUS_CONFIDENCE,
    PREVIOUS_COST,
    PREVIOUS_DEPTH,
    PREVIOUS_HYPOTHESES,
    PREVIOUS_LOGITS,
    PREVIOUS_PROB,
    Component,
    ComponentKind,
    ContextKey,
)
from mvskit.kernel.interfaces.cost_aggregator import AggregatedCost, CostAggregator, WarpedSources
from mvskit.kernel.interfaces.depth_sampler import DepthSampler
from mvskit.kernel.interfaces.feature_extractor import FeatureExtractor
from mvskit.kernel.interfaces.fuser import Fuser, FusionView, PointCloud, ViewFusion
from mvskit.kernel.interfaces.loss import Loss, LossOutput
from mvskit.kernel.interfaces.regularizer import Regularizer

__all__ = [
    "ALWAYS_PROVIDED",
    "PREVIOUS_CONFIDENCE",
    "PREVIOUS_COST",
    "PREVIOUS_DEPTH",
    "PREVIOUS_HYPOTHESES",
    "PREVIOUS_LOGITS",
    "PREVIOUS_PROB",
    "AggregatedCost",
    "Component",
    "ComponentKind",
    "ContextKey",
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
    "WarpedSources",
]
