"""mvskit: a modular plugin framework for learning-based cascade multi-view stereo.

The public API: records (:class:`MVSBatch`, :class:`StageContext`, :class:`StageOutput`,
:class:`MVSOutput`), the component interfaces (:mod:`mvskit.kernel.interfaces`), configs
(:func:`load_config`), assembly (:func:`build_network`) and checkpoints
(:func:`load_network`).
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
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

#: where each public name lives; imported on first use, so ``import mvskit`` (and the
#: command line's start, ``mvskit --help``) loads neither torch nor pydantic
_EXPORTS = {
    "mvskit.kernel.config": ("Config", "ConfigError", "ModelConfig", "load_config"),
    "mvskit.kernel.records": (
        "AggregatorSpec",
        "CostSpec",
        "FeatureInfo",
        "MVSBatch",
        "MVSOutput",
        "RegularizerSpec",
        "StageContext",
        "StageOutput",
        "StageSpec",
    ),
    "mvskit.kernel.registry": ("get_registry",),
    "mvskit.network": ("AssemblyError", "CascadeMVSNet", "build_network"),
    "mvskit.network.checkpoint": (
        "CheckpointError",
        "convert_checkpoint",
        "load_network",
        "save_network",
    ),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is not None:
        value = getattr(importlib.import_module(module), name)
    elif not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        value = importlib.import_module(f"{__name__}.{name}")  # a subpackage, e.g. mvskit.nn
    else:
        raise AttributeError(f"module 'mvskit' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_MODULE_OF))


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
