"""glibc's heap kept for the decoder's batch-sized temporaries (process-wide, once).

A batch's measurement stacks are (regions x lines x columns) arrays of 0.3-3 MB each. glibc
serves a block above its mmap threshold (128 kB, raised dynamically to the largest block freed)
with a fresh mapping, and returns the top of the heap to the system once more than the trim
threshold (twice the mmap threshold) is free: each batch's temporaries then page-fault again,
~4 us per 4 kB page on this machine (``datasets/default`` 139 faults per frame, ~0.5 ms of
1.5 ms of measurement; docs/performance.md, round 8). :func:`keep_heap` fixes the mmap threshold
at 32 MB and the trim threshold at 64 MB (``mallopt``; freed memory stays reusable in the
process, up to 64 MB of it is not returned to the system).

It acts once per process, on Linux with glibc only, and not where the user set glibc's own
``MALLOC_MMAP_THRESHOLD_`` / ``MALLOC_TRIM_THRESHOLD_`` or ``OCCJAX_KEEP_HEAP=0``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
MMAP_THRESHOLD = 32 << 20  # (glibc's largest dynamic mmap threshold on 64-bit)
TRIM_THRESHOLD = 64 << 20

_done: bool | None = None  # None: not tried; True: set; False: left as it was


def keep_heap() -> bool:
    """Set the thresholds (first call only); True when they are set by this process."""
    global _done
    if _done is None:
        _done = False
        env = os.environ
        if (
            sys.platform.startswith("linux")
            and env.get("OCCJAX_KEEP_HEAP", "1") != "0"
            and "MALLOC_MMAP_THRESHOLD_" not in env
            and "MALLOC_TRIM_THRESHOLD_" not in env
        ):
            try:
                libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
                mallopt = libc.mallopt
            except (OSError, AttributeError):  # not glibc (musl has no mallopt)
                return False
            mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
            _done = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _done
