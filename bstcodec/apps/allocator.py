"""Keep freed memory for reuse instead of returning it to the system after every array.

glibc serves each allocation above its mmap threshold (128 KiB at first, rising
with what is freed) with fresh pages that the kernel maps one fault at a time,
and returns them when the array is freed. An encode or decode of a
5000-frame recording makes hundreds of such temporaries, thousands of page
faults per call (``python tools/bench.py --speed`` counts them, and
``--system-allocator`` measures without this setting). Raising the thresholds
keeps those pages in the process for the next array.

The setting is process-wide, so the library never changes it by itself: the
``bstc`` command, its batch workers and the benchmark tool call
:func:`keep_freed_memory`; an application embedding the library may do the same.
"""

from __future__ import annotations

import functools

#: glibc's mallopt parameters (malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: Allocations below this come from the heap (32 MiB: glibc's largest accepted value on 64-bit).
MMAP_THRESHOLD_BYTES = 32 << 20
#: Freed heap memory beyond this much is returned to the system.
TRIM_THRESHOLD_BYTES = 128 << 20


@functools.cache
def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds; return whether the allocator accepted them.

    A no-op returning False where there is no glibc ``mallopt`` (macOS, Windows, musl's stub).
    """
    import ctypes  # here, not at import: bstc --help should not pay for it

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    )
