"""mvskit: a modular plugin framework for learning-based cascade multi-view stereo.

The public API: records (:class:`MVSBatch`, :class:`StageContext`, :class:`StageOutput`,
:class:`MVSOutput`), the component interfaces (:mod:`mvskit.kernel.interfaces`), configs
(:func:`load_config`), assembly (:func:`build_network`) and checkpoints
(:func:`load_network`).
"""

from mvskit.kernel.config import Config, ConfigError, ModelConfig, load_config
from mvskit.kernel.records import (
    AggregatorSpec,
    CostSpec,
    FeatureInfo,
    MVSBatch,
    MVSOutput,
    RegularizerSpec,
    StageContext,
    StageOutput,
    StageSpec,
)
from mvskit.kernel.registry import get_registry
from mvskit.network import AssemblyError, CascadeMVSNet, build_network
from mvskit.network.checkpoint import (
    CheckpointError,
    convert_checkpoint,
    load_network,
    save_network,
)

__version__ = "0.1.0"

__all__ = [
    "AggregatorSpec",
    "AssemblyError",
    "CascadeMVSNet",
    "CheckpointError",
    "Config",
    "ConfigError",
    "CostSpec",
    "FeatureInfo",
    "MVSBatch",
    "MVSOutput",
    "ModelConfig",
    "RegularizerSpec",
    "StageContext",
    "StageOutput",
    "StageSpec",
    "__version__",
    "build_network",
    "convert_checkpoint",
    "get_registry",
    "load_config",
    "load_network",
    "save_network",
]
