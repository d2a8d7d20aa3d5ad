"""Returning the C heap's free memory to the system (mvskit.utils.heap)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from mvskit.utils import heap

pytestmark = pytest.mark.skipif(not heap.available(), reason="needs glibc >= 2.33")

# In a fresh interpreter: free a 16 MiB block served by mmap (glibc then serves blocks up
# to that size from the heap), touch 65 blocks of 1 MiB from the heap and free all but the
# last, which keeps the heap's top in place, so nothing is returned on its own.
PROBE = r"""
import ctypes, ctypes.util, sys
from mvskit.utils import heap
libc = ctypes.CDLL(ctypes.util.find_library("c"))
libc.malloc.restype = ctypes.c_void_p
libc.malloc.argtypes = [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
libc.memset.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t]
def rss():
    return int(open("/proc/self/statm").read().split()[1]) * 4096
MiB = 1 << 20
libc.free(libc.malloc(16 * MiB))
blocks = [libc.malloc(MiB) for _ in range(65)]
for b in blocks:
    libc.memset(b, 1, MiB)
for b in blocks[:-1]:  # the last block, above the others, keeps the heap's top in place
    libc.free(b)
free, before = heap.free_bytes(), rss()
refused = heap.release(min_free=1 << 40)
unchanged = rss()
done = heap.release(min_free=32 * MiB)
after = rss()
print(free // MiB, before // MiB, unchanged // MiB, after // MiB, refused, done)
"""


def test_release_returns_the_free_heap_and_respects_its_threshold() -> None:
    out = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, check=True
    ).stdout.split()
    free, before, unchanged, after = map(int, out[:4])
    refused, done = out[4:]
    assert free >= 64
    assert refused == "False" and unchanged >= before - 2  # below its threshold: nothing
    assert done == "True"
    assert after <= before - 48, (before, after)  # the 64 MiB freed left the process


def test_free_bytes_and_release_in_this_process() -> None:
    assert heap.free_bytes() >= 0
    assert heap.release(min_free=1 << 50) is False
