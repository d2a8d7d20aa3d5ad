"""Running one measurement in a fresh interpreter and reading back its JSON result."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


def run_json_worker(
    args: Sequence[str],
    *,
    threads: int,
    label: str,
    pythonpath: Sequence[str | Path] = (),
    cwd: str | Path | None = None,
    env: Mapping[str, str] | None = None,
) -> Any:
    """Runs ``python ARGS`` with ``OMP_NUM_THREADS=threads``; returns the JSON value on
    the last line of its standard output.

    A fresh process per measurement keeps one run's allocator state, thread pool and
    imports out of the next one's figures. ``pythonpath`` is prepended to ``PYTHONPATH``
    (for builders that live outside the installed packages, such as the reference
    structures under ``benchmarks/``). ``env`` sets further variables (for example
    ``THP_MEM_ALLOC_ENABLE``, which torch reads when it starts).

    Raises:
        RuntimeError: the worker failed; the message holds the end of its standard error.
    """
    variables = dict(os.environ, **(env or {}), OMP_NUM_THREADS=str(threads))
    extra = [str(p) for p in pythonpath]
    if extra:
        variables["PYTHONPATH"] = os.pathsep.join([*extra, variables.get("PYTHONPATH", "")]).rstrip(
            os.pathsep
        )
    proc = subprocess.run(
        [sys.executable, *args],
        capture_output=True,
        text=True,
        env=variables,
        cwd=cwd,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"benchmark of {label} failed:\n{proc.stderr[-4000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])
