"""How the app's process hands memory back: it keeps what it frees for its next arrays.

A threshold move on a 10M-frame run makes several fresh 40–80 MB arrays (flags, a baseline's
scores, their sorts). glibc's malloc maps each one anew and unmaps it when freed; on a virtual
machine that reports freed pages to its host (as this project's machines do, a few seconds
after the free), touching such an array again costs ~100 ms per 80 MB, against ~7 ms for memory
the process kept (docs/benchmarks.md, "Memory handed back"). So the app's server keeps its freed
memory, as long-running servers commonly do: its resident size stays at its high-water mark.
A threshold's new scores and their sort come from ``drivefail_core.buffers``, which also keeps a
few such arrays touched ahead: the first move to a new threshold grows the heap too.
"""
from __future__ import annotations

import ctypes

from drivefail_core import buffers

_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4  # glibc's mallopt parameters (malloc.h)
_TRIM_BYTES = 2**31 - 1   # give memory back only when 2 GiB lie free at the top of the heap


def keep_freed_memory() -> bool:
    """Ask glibc's malloc to serve large arrays from its heap and keep freed memory there
    (True), instead of a fresh mapping per array; False where there is no glibc. Either way,
    spares of the large arrays asked for lately are touched ahead (``buffers.Pool.keep_spares``)."""
    buffers.POOL.keep_spares()
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc (macOS, Windows)
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_BYTES))
