"""Large arrays made from memory this process has touched before.

A threshold move on a 10M-frame run makes a baseline's new scores and their sort, 40 MB each, on
its critical path. On a virtual machine that reports freed pages to its host (this project's
machines do), the first touch of memory the process has not held lately costs ~1.2 ms per MB:
~50 ms per such array, where memory the process touched before costs nothing more
(docs/benchmarks.md). :func:`empty` hands those arrays out of a pool instead: an array the pool
made is handed out again once nothing else holds it; and where the process asks for it (the
app's server: :meth:`Pool.keep_spares`), a few spares of the sizes asked for lately are touched
ahead in a background thread, off the critical path.

Whether anything still holds an array is read off its reference count: NumPy points every view
at the array that owns the memory, so a view held anywhere keeps its array out of the pool.
"""
from __future__ import annotations

import sys
import threading
import time

import numpy as np

from .background import lowest_priority

MIN_BYTES = 1 << 22           # smaller arrays come from malloc (their first touch is cheap)
SPARES = 3                    # per size and dtype asked for lately: a threshold's score and sort, a head
MAX_SIZES = 2                 # the sizes and dtypes spares are kept for (the most recent)
MAX_FREE_BYTES = 1 << 28      # free arrays kept beyond the spares are handed back to malloc
REFILL_AFTER_S = 0.5          # spares are touched once the process has asked for none this long


class Pool:
    """Arrays of the sizes asked for, handed out again when free; see the module's docstring."""

    def __init__(self, spares: int = 0, max_sizes: int = MAX_SIZES,
                 max_free_bytes: int = MAX_FREE_BYTES, refill_after_s: float = REFILL_AFTER_S):
        self.spares, self.max_sizes = spares, max_sizes
        self.max_free_bytes, self.refill_after_s = max_free_bytes, refill_after_s
        self._arrays: list[np.ndarray] = []   # every array the pool made and still keeps
        self._recent: list[tuple[int, np.dtype]] = []  # sizes spares are kept for, newest first
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._last_ask = 0.0
        self._thread: threading.Thread | None = None
        self.fresh = 0  # arrays made on demand (no free one of that size): for tests and benches

    def empty(self, n: int, dtype=np.float32) -> np.ndarray:
        """An uninitialised 1-D array of ``n`` ``dtype`` values; from the pool when it is large."""
        dtype = np.dtype(dtype)
        if n * dtype.itemsize < MIN_BYTES:
            return np.empty(n, dtype)
        with self._lock:
            self._last_ask = time.monotonic()
            self._note((n, dtype))
            out = next((a for a in self._free() if len(a) == n and a.dtype == dtype), None)
            self._trim()  # bounded without the refill thread too (a CLI process keeps no spares)
            if out is None:
                out = np.empty(n, dtype)
                self._arrays.append(out)
                self.fresh += 1
            out.flags.writeable = True  # its last holder may have made it read-only
            self._wake.notify()
            return out

    def keep_spares(self, spares: int = SPARES) -> None:
        """Touch ``spares`` arrays of each recent size ahead, in a background thread (0: none)."""
        with self._lock:
            self.spares = spares
            if self._recent:
                self._note(self._recent[0])
            self._wake.notify()

    def stock(self, n: int, dtype=np.float32) -> None:
        """Keep spares of this size ahead (touched in the background)."""
        dtype = np.dtype(dtype)
        if n * dtype.itemsize < MIN_BYTES:
            return
        with self._lock:
            self._note((n, dtype))
            self._wake.notify()

    def free_count(self, n: int, dtype=np.float32) -> int:
        """How many free arrays of this size the pool holds now."""
        dtype = np.dtype(dtype)
        with self._lock:
            return sum(1 for a in self._free() if len(a) == n and a.dtype == dtype)

    def wait_stocked(self, timeout_s: float = 10.0) -> bool:
        """Wait until every recent size has its spares (True), or ``timeout_s`` passed."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self._lock:
                if not self._missing():
                    return True
            time.sleep(0.01)
        return False

    # -- inside the lock ------------------------------------------------------------------------
    def _note(self, key) -> None:
        self._recent = ([key] + [k for k in self._recent if k != key])[:self.max_sizes]
        if self._thread is None and self.spares:
            self._thread = threading.Thread(target=self._refill, name="drivefail-buffers",
                                            daemon=True)
            self._thread.start()

    def _free(self) -> list[np.ndarray]:
        # held by: the list, this loop's variable and getrefcount's argument — nothing else
        return [a for a in self._arrays if sys.getrefcount(a) <= _OWN_REFS]

    def _missing(self) -> list[tuple[int, np.dtype]]:
        free = self._free()
        out = []
        for n, dtype in self._recent:
            have = sum(1 for a in free if len(a) == n and a.dtype == dtype)
            out += [(n, dtype)] * max(0, self.spares - have)
        return out

    def _trim(self) -> None:
        """Hand back free arrays of sizes not recent, and any beyond the byte budget."""
        spare = {k: self.spares for k in self._recent}
        left = self.max_free_bytes
        for a in self._free():
            key = (len(a), a.dtype)
            if spare.get(key, 0) > 0:
                spare[key] -= 1
            elif a.nbytes <= left:
                left -= a.nbytes
            else:
                self._arrays = [b for b in self._arrays if b is not a]

    def _refill(self) -> None:
        lowest_priority()  # the spares wait for any thread a page runs
        while True:
            with self._lock:
                while not self._missing() or time.monotonic() - self._last_ask < self.refill_after_s:
                    self._trim()
                    wait = self.refill_after_s - (time.monotonic() - self._last_ask)
                    self._wake.wait(timeout=max(wait, 0.01) if self._missing() else None)
                n, dtype = self._missing()[0]
            a = np.empty(n, dtype)
            a.fill(0)  # touched here, off the critical path
            with self._lock:
                self._arrays.append(a)


def _own_refs() -> int:
    """The reference count :meth:`Pool._free` reads for an array nothing else holds."""
    arrays = [np.empty(1)]
    return [sys.getrefcount(a) for a in arrays][0]


_OWN_REFS = _own_refs()
POOL = Pool()


def empty(n: int, dtype=np.float32) -> np.ndarray:
    """:meth:`Pool.empty` of the process's pool."""
    return POOL.empty(n, dtype)
