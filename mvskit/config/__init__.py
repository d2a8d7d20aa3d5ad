"""Validated configs: component schemas, presets, YAML loading and overrides."""

from mvskit.config.choice import ComponentChoice
from mvskit.config.component import ComponentConfig
from mvskit.config.errors import ConfigError
from mvskit.config.loading import (
    apply_overrides,
    config_from_dict,
    config_to_yaml,
    dump_config,
    load_config,
    merge,
    read_config_dict,
)
from mvskit.config.schema import Config, ModelConfig

__all__ = [
    "ComponentChoice",
    "ComponentConfig",
    "Config",
    "ConfigError",
    "ModelConfig",
    "apply_overrides",
    "config_from_dict",
    "config_to_yaml",
    "dump_config",
    "load_config",
    "merge",
    "read_config_dict",
]
