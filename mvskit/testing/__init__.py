"""Reusable test tools: hypothesis strategies and the component conformance suite.

Third-party plugins run the same checks on their components as mvskit does on its own
(see :mod:`mvskit.testing.conformance`).
"""

from mvskit.testing import batches, conformance, strategies

__all__ = ["batches", "conformance", "strategies"]
