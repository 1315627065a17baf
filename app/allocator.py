"""Keep freed heap memory in the process: numpy's temporaries otherwise cost page faults.

A passage is a few arrays of 100 KB to 1 MB (15 x 2,000 float64 is 240 KB), and every numpy
step allocates its result anew. glibc's malloc gives a freed block at the top of the main heap
back to the kernel once more than ``M_TRIM_THRESHOLD`` is free there (128 KB to start with),
so the next allocation of the same size faults its pages in again, one 4 KB page at a time.
On this machine (a VM) that made one zigzag step of the trace encoder on 15 x 2,000 int64
values take 0.19-0.25 ms instead of 0.03-0.04 ms, and the worker's analysis of a stored passage
about twice its cost (``bench/bench_f1.py``, run with and without these settings).

`keep_freed_memory` raises the trim threshold and the top padding, so memory once used stays
mapped for reuse, and serves blocks under `MMAP_THRESHOLD_BYTES` from the heap. Blocks above it
(a 16 MiB body) are still mapped on their own and returned at once, so the memory kept is
bounded by `TRIM_THRESHOLD_BYTES` per heap. The same can be set from outside with glibc's
``MALLOC_TRIM_THRESHOLD_``, ``MALLOC_TOP_PAD_`` and ``MALLOC_MMAP_THRESHOLD_`` variables; the
process entry points (`app.cli`, `app.main.create_app`, the embedded worker) call this instead,
so ``uvicorn --factory`` and ``shm`` behave alike. Elsewhere than glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

#: Free memory kept at the top of a heap before any is returned to the kernel, bytes.
TRIM_THRESHOLD_BYTES = 128 * 2**20
#: Extra memory obtained whenever a heap grows, bytes (untouched pages cost no RSS).
TOP_PAD_BYTES = 16 * 2**20
#: Allocations at or above this are mapped on their own and unmapped when freed, bytes.
MMAP_THRESHOLD_BYTES = 4 * 2**20

# mallopt(3) parameter numbers (glibc's malloc.h).
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3

logger = logging.getLogger(__name__)
_applied = False


def keep_freed_memory() -> bool:
    """Apply the settings above to this process's malloc (once); True if glibc took them."""
    global _applied
    if _applied:
        return True
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):  # not glibc (musl, macOS, Windows)
        return False
    settings = (
        (_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES),
        (_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES),
        (_M_TOP_PAD, TOP_PAD_BYTES),
    )
    _applied = all(mallopt(parameter, value) == 1 for parameter, value in settings)
    if not _applied:
        logger.warning("mallopt refused the allocator settings; numpy temporaries may fault pages in")
    return _applied
