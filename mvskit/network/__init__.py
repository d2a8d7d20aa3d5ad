"""Network assembly from a validated config, and checkpoints of assembled networks."""

from mvskit.network.cascade import AssemblyError, CascadeMVSNet, build_network
from mvskit.network.checkpoint import (
    CheckpointError,
    ConvertedCheckpoint,
    KeyMap,
    OfficialOrigin,
    convert_checkpoint,
    converted_checkpoint,
    load_checkpoint,
    load_network,
    official_converter,
    official_state_dict,
    official_weights,
    read_torch_file,
    save_checkpoint,
    save_network,
)

__all__ = [
    "AssemblyError",
    "CascadeMVSNet",
    "CheckpointError",
    "ConvertedCheckpoint",
    "KeyMap",
    "OfficialOrigin",
    "build_network",
    "convert_checkpoint",
    "converted_checkpoint",
    "load_checkpoint",
    "load_network",
    "official_converter",
    "official_state_dict",
    "official_weights",
    "read_torch_file",
    "save_checkpoint",
    "save_network",
]
