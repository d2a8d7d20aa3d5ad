"""Handing the C heap's free memory back to the operating system between stages.

torch allocates CPU tensors with the C library's ``malloc``. glibc's ``malloc`` serves
large blocks with ``mmap`` at first, but freeing such a block raises the size from which
it does so to that block's size (up to 32 MiB), so that after the first few stages of a
cascade forward most feature maps and cost volumes come from the heap. Freed heap memory
stays resident in the process until ``malloc`` is asked to return it (``malloc_trim``): it
is reused for later blocks where they fit, and otherwise counts in the process's resident
memory, on top of the tensors alive. In a 512x640 GeoMVSNet forward that was 100-400 MiB
above the tensors alive.

:func:`release` asks glibc to return the free memory when the heap holds at least
``min_free`` bytes of it (``mallinfo2``'s ``fordblks``; default :data:`MIN_FREE`). The call
itself takes a few milliseconds; what it costs is that the memory returned faults in
again, page by page, when it is next used: returning 80-120 MiB before every stage of a
512x640 MVSTER forward (8 calls) tripled its minor page faults and took 5-10 % longer.
So the default threshold is high: a cascade forward without autograd asks before each
stage's aggregation and regularizer, and memory is returned only where a large amount has
built up. In a 512x640 GeoMVSNet forward that happens twice: after the last stage's
geometry fusion network (GeoMVSNet's aggregator asks there too) and before its
regularizer, which took the resident memory down by about 370 and 130 MiB. Results are
unchanged: only where the memory comes from changes. On other C libraries (musl, macOS,
Windows) it does nothing.

This module imports nothing heavy.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

#: the free heap memory below which :func:`release` does not ask glibc to trim
MIN_FREE = 256 << 20


class _MallInfo2(ctypes.Structure):
    # glibc >= 2.33, every field a size_t
    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena",
            "ordblks",
            "smblks",
            "hblks",
            "hblkhd",
            "usmblks",
            "fsmblks",
            "uordblks",
            "fordblks",
            "keepcost",
        )
    ]


@functools.cache
def _libc() -> ctypes.CDLL | None:
    """glibc with ``malloc_trim`` and ``mallinfo2``, or None on other C libraries."""
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name)
    except OSError:
        return None
    if not (hasattr(libc, "malloc_trim") and hasattr(libc, "mallinfo2")):
        return None
    libc.mallinfo2.restype = _MallInfo2
    libc.malloc_trim.argtypes = [ctypes.c_size_t]
    libc.malloc_trim.restype = ctypes.c_int
    return libc


def available() -> bool:
    """Whether this process's C library can return free heap memory (glibc >= 2.33)."""
    return _libc() is not None


def free_bytes() -> int:
    """Free bytes held in the C heap's arenas (``mallinfo2().fordblks``); 0 where
    :func:`available` is False."""
    libc = _libc()
    return 0 if libc is None else int(libc.mallinfo2().fordblks)


def release(min_free: int = MIN_FREE) -> bool:
    """Returns the heap's free memory to the operating system when it holds at least
    ``min_free`` bytes of it; whether it did. Memory in use is not touched."""
    libc = _libc()
    if libc is None or libc.mallinfo2().fordblks < min_free:
        return False
    libc.malloc_trim(0)
    return True


__all__ = ["MIN_FREE", "available", "free_bytes", "release"]
