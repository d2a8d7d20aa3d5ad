"""Pinning the BLAS / OpenMP thread pools of a benchmark to its ``--threads``.

NumPy's matmul and scikit-learn size their pools from the environment when they load, so
:func:`pin_from_argv` must run before NumPy is imported; this module imports the standard
library only.
"""

from __future__ import annotations

import os
import sys

#: the environment variables the pools of NumPy (OpenBLAS / MKL) and OpenMP read
POOL_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def pin_from_argv(argv: list[str] | None = None, default: str = "1") -> str:
    """Sets every pool variable not set yet to the value of ``--threads N`` (or
    ``--threads=N``) in ``argv`` (default ``sys.argv[1:]``), else ``default``; returns it."""
    args = sys.argv[1:] if argv is None else argv
    value = default
    for i, arg in enumerate(args):
        if arg.startswith("--threads="):
            value = arg.split("=", 1)[1]
        elif arg == "--threads" and i + 1 < len(args):
            value = args[i + 1]
    for name in POOL_VARIABLES:
        os.environ.setdefault(name, value)
    return value
