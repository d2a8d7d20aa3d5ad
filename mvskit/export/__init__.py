"""Exporting assembled networks for runtimes outside this package (ONNX), and running
the exported files with onnxruntime where the PyTorch network would run.

See ``docs/deploy.md``.
"""

from mvskit.export.graph import (
    INPUTS,
    ExportableNetwork,
    ExportRewrites,
    output_names,
    small_inverse,
)
from mvskit.export.onnx import (
    DEFAULT_OPSET,
    ExportError,
    ExportReport,
    example_inputs,
    export_onnx,
    read_onnx_card,
    read_onnx_metadata,
)
from mvskit.export.runtime import OnnxRuntimeNetwork, load_onnx_network

__all__ = [
    "DEFAULT_OPSET",
    "INPUTS",
    "ExportError",
    "ExportReport",
    "ExportRewrites",
    "ExportableNetwork",
    "OnnxRuntimeNetwork",
    "example_inputs",
    "export_onnx",
    "load_onnx_network",
    "output_names",
    "read_onnx_card",
    "read_onnx_metadata",
    "small_inverse",
]
