"""`app.allocator.keep_freed_memory`: glibc keeps freed heap memory mapped for reuse."""

from __future__ import annotations

import subprocess
import sys

import pytest

# In a child process: the settings are process-wide and cannot be taken back.
_PROBE = r"""
import ctypes, sys
import numpy as np

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in (
        "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = MallInfo2
if sys.argv[1] == "tuned":
    from app.allocator import keep_freed_memory
    assert keep_freed_memory()
for _ in range(5):  # three temporaries of 2 MB at once, freed together, as numpy makes them
    a, b = np.ones(2**18), np.ones(2**18)
    c = a * b
    del a, b, c
print(libc.mallinfo2().keepcost)
"""


def _releasable_top_bytes(side: str) -> int:
    result = subprocess.run([sys.executable, "-c", _PROBE, side], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    return int(result.stdout.strip())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_freed_temporaries_stay_in_the_heap_for_the_next_passage() -> None:
    from app.allocator import TOP_PAD_BYTES

    default, tuned = _releasable_top_bytes("default"), _releasable_top_bytes("tuned")
    # glibc by default hands the freed top back to the kernel (the next allocation faults its
    # pages in again); with the settings it keeps at least the top padding.
    assert tuned >= TOP_PAD_BYTES > default
