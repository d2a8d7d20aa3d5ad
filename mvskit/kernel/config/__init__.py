"""Validated configs: component schemas, presets, YAML loading and overrides."""

from mvskit.kernel.config.choice import ComponentChoice
from mvskit.kernel.config.loading import (
    apply_overrides,
    config_differences,
    config_from_dict,
    config_to_yaml,
    dump_config,
    load_config,
    merge,
    read_config_dict,
)
from mvskit.kernel.config.schema import Config, ModelConfig
from mvskit.kernel.errors import ConfigError
from mvskit.kernel.settings import ComponentConfig

__all__ = [
    "ComponentChoice",
    "ComponentConfig",
    "Config",
    "ConfigError",
    "ModelConfig",
    "apply_overrides",
    "config_differences",
    "config_from_dict",
    "config_to_yaml",
    "dump_config",
    "load_config",
    "merge",
    "read_config_dict",
]
