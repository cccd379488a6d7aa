"""Process-wide CPU settings that make the update faster without changing its numbers.

glibc's malloc returns large freed blocks (conv activations of tens of MB) to the OS and maps them
again on the next update; raising the mmap and trim thresholds keeps them in the heap. Measured in
``benchmarks/`` (see docs/performance.md); a no-op where the C library is not glibc.
"""
from __future__ import annotations

import ctypes
import ctypes.util

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD_MAX = 32 * 2**20  # glibc refuses larger values on 64-bit (HEAP_MAX_SIZE / 2)
_tuned: bool | None = None


def tune_allocator() -> bool:
    """Raise glibc's mmap threshold to its maximum and stop heap trimming; True if applied. Idempotent."""
    global _tuned
    if _tuned is None:
        _tuned = False
        name = ctypes.util.find_library("c")
        try:
            libc = ctypes.CDLL(name) if name else None
            mallopt = getattr(libc, "mallopt", None)
        except OSError:
            mallopt = None
        if mallopt is not None:
            _tuned = bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX)) and bool(mallopt(_M_TRIM_THRESHOLD, 2**30))
    return _tuned
