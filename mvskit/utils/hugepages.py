"""Large CPU tensors on transparent huge pages.

torch reads the environment variable ``THP_MEM_ALLOC_ENABLE`` once, at its first CPU
allocation (during ``import torch``). When it is ``1``, every CPU allocation of 2 MiB or
more is aligned to 2 MiB and advised for transparent huge pages
(``madvise(MADV_HUGEPAGE)``). The feature maps and cost volumes of a cascade forward are
such allocations: with huge pages, the kernel maps them in 2 MiB steps instead of 4 KiB
ones, which takes most of the page-fault and TLB-miss cost off a CPU forward or training
step (measured in ``docs/benchmarks.md``). Results are unchanged: only where the memory
comes from changes.

The ``mvskit`` command line turns it on (:func:`enable`) before it imports torch, unless
the variable is already set (``THP_MEM_ALLOC_ENABLE=0 mvskit ...`` keeps torch's
default). Code that imports torch itself sets the variable before that import to get the
same. It has an effect on Linux where ``/sys/kernel/mm/transparent_hugepage/enabled`` is
``always`` or ``madvise`` (:func:`kernel_mode`); elsewhere it is ignored.

This module imports nothing heavy, so it can run before torch is imported.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

#: the variable torch reads at its first CPU allocation
VARIABLE = "THP_MEM_ALLOC_ENABLE"
#: where Linux says whether transparent huge pages are available
KERNEL_SETTING = Path("/sys/kernel/mm/transparent_hugepage/enabled")


def enable(environ: MutableMapping[str, str] | None = None) -> bool:
    """Sets :data:`VARIABLE` to ``1`` in ``environ`` (default ``os.environ``) unless it is
    set already; returns whether it is on. Effective only before torch is imported in
    this process, and for the child processes that inherit ``environ``."""
    env = os.environ if environ is None else environ
    env.setdefault(VARIABLE, "1")
    return enabled(env)


def enabled(environ: MutableMapping[str, str] | None = None) -> bool:
    """Whether :data:`VARIABLE` asks torch for huge pages in ``environ`` (default
    ``os.environ``): torch takes ``1`` as on, ``0`` as off and ignores any other value."""
    return (os.environ if environ is None else environ).get(VARIABLE) == "1"


def environment(on: bool) -> dict[str, str]:
    """The variables that turn torch's huge-page allocations on or off in a child
    process started with them (``{VARIABLE: "1"}`` or ``{VARIABLE: "0"}``)."""
    return {VARIABLE: "1" if on else "0"}


def kernel_mode(setting: Path = KERNEL_SETTING) -> str | None:
    """The kernel's transparent-huge-page mode (``always``, ``madvise`` or ``never``), or
    ``None`` where the system does not say (not Linux, or no such setting)."""
    try:
        text = setting.read_text(encoding="ascii")
    except OSError:
        return None
    for word in text.split():
        if word.startswith("[") and word.endswith("]"):
            return word[1:-1]
    return None


__all__ = ["KERNEL_SETTING", "VARIABLE", "enable", "enabled", "environment", "kernel_mode"]
