"""Keep freed memory in the process instead of returning it to the OS (glibc only).

A training step allocates and frees the same few hundred MB-sized activations every step. glibc
serves allocations above 32 MB with fresh ``mmap`` pages and unmaps them on free, so each step
pays a page fault (and a kernel zeroing) per 4 KB of activation: on 2 CPU cores that is about a
third of a PointNet++ or DGCNN training step (perf/points.py --return-memory).
Disabling ``mmap`` for large blocks and heap trimming makes the second and later steps reuse
the pages the first step faulted in; ``MALLOC_MMAP_MAX_=0`` with a huge ``MALLOC_TRIM_THRESHOLD_``
in the environment, or jemalloc/tcmalloc, do the same. The cost: the process keeps its peak
memory until it exits. Call it once at start-up, before the first step.
"""
from __future__ import annotations

import ctypes
import ctypes.util

_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4


def retain_freed_memory() -> bool:
    """Apply the setting to this process; False where the C library is not glibc."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    # -1: never trim the heap top (a positive threshold fits an int: at most 2 GB, below a step's peak)
    return bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, -1))
