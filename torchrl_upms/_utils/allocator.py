"""keep_freed_memory: stop glibc from handing every freed activation back to the kernel.

glibc's ``malloc`` serves a large block (above its mmap threshold, which adapts up to 32 MiB)
with a fresh ``mmap`` and returns it to the kernel on ``free``; a heap that grows past the trim
threshold is also shrunk on ``free``. A training step of the camera learner allocates and
frees ~5 MB activations dozens of times, so every step page-faults its memory in again
(about two thousand faults per 8 MB block). Raising both thresholds keeps freed blocks in the
process for reuse (what that saves per training step: ``benchmarks/train_step.py``, results in
``benchmarks/RESULTS.md``). The arithmetic is untouched (same results, bit for bit); the
process keeps up to ``trim_mib`` of freed memory instead of returning it.

The examples and benchmarks call it first; call it once at the start of your own script.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)


def keep_freed_memory(mmap_mib: int = 32, trim_mib: int = 1024) -> bool:
    """Raises glibc's mmap and trim thresholds; True if applied, False where there is no glibc.

    Args:
        mmap_mib: blocks below this size come from the heap, not from a fresh ``mmap``
            (32 MiB is glibc's upper limit on 64-bit).
        trim_mib: freed memory the heap keeps before giving some back to the kernel.

    Examples:
        >>> keep_freed_memory() in (True, False)
        True
    """
    if not sys.platform.startswith("linux"):
        return False
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and others have no mallopt
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    ok = mallopt(M_MMAP_THRESHOLD, mmap_mib << 20) == 1
    return mallopt(M_TRIM_THRESHOLD, trim_mib << 20) == 1 and ok
