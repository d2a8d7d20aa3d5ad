"""Exporting assembled networks for runtimes outside this package (ONNX)."""
