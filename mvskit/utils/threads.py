"""Running a compiled loop over the parts of a range on torch's thread count."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import torch


def split_range(fn: Callable[[int, int], object], total: int, threads: int | None = None) -> None:
    """Calls ``fn(start, stop)`` on ``threads`` (default: torch's intra-op thread count,
    at most ``total``) consecutive parts of ``range(total)`` that cover it, of sizes
    differing by at most one; with one thread, once, ``fn(0, total)``, on this thread.

    ``fn`` must release the GIL while it works (a numba ``nogil`` function does) for the
    parts to run at once, and must write only the part of its output it is given."""
    if total <= 0:
        return
    n = max(1, min(torch.get_num_threads() if threads is None else threads, total))
    if n == 1:
        fn(0, total)
        return
    edges = [total * i // n for i in range(n + 1)]
    with ThreadPoolExecutor(n) as pool:
        # list(): an exception in a part is raised here
        list(pool.map(lambda ab: fn(*ab), itertools.pairwise(edges)))
