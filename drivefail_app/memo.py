"""A small thread-safe LRU for the per-run caches (one analysis is shared by every app session),
and :class:`Later`, which makes a cache's slow values off the page's rerun."""
from __future__ import annotations

import threading
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Hashable, TypeVar

from drivefail_core.background import lowest_priority

V = TypeVar("V")


class _Making:
    """A value one thread is making: the others wait for it instead of making their own."""

    def __init__(self):
        self.owner = threading.get_ident()
        self.done = threading.Event()
        self.ok = False
        self.value = None


class Memo:
    """``memo(key, make)``: the value cached for ``key``, else ``make()`` cached (``size`` kept).

    One ``make()`` per key at a time: a thread asking for a key another thread is making waits
    for that value. Making it twice would cost the work twice on a machine's few cores (a 10M-frame
    run's condition codes: 14 s), and the later copy would replace the first and every cache
    hung on it (the sorted values of the causes page). When the maker fails, a waiter makes it."""

    def __init__(self, size: int):
        self.size = size
        self._items: OrderedDict = OrderedDict()
        self._making: dict = {}
        self._lock = threading.Lock()

    def __call__(self, key: Hashable, make: Callable[[], V]) -> V:
        while True:
            with self._lock:
                if key in self._items:
                    self._items.move_to_end(key)
                    return self._items[key]
                making = self._making.get(key)
                if making is None:
                    making = self._making[key] = _Making()
                    break
                if making.owner == threading.get_ident():  # make() asked for its own key
                    return make()
            making.done.wait()
            if making.ok:
                return making.value
        try:
            value = make()
        except BaseException:
            with self._lock:
                del self._making[key]
            making.done.set()
            raise
        with self._lock:
            self._items[key] = value
            while len(self._items) > self.size:
                self._items.popitem(last=False)
            del self._making[key]
        making.value, making.ok = value, True
        making.done.set()
        return value

    def peek(self, key: Hashable):
        """The value cached for ``key``, or None (nothing is made)."""
        with self._lock:
            return self._items.get(key)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()

    def __len__(self) -> int:
        return len(self._items)


class Drawing:
    """How many page scripts are running now (every session's): :class:`Later` starts its next
    value only when none is, or after ``max_wait_s`` — its thread runs at the lowest CPU
    priority, but Python's lock is shared, and at 10M frames a value being made beside a page
    slowed that page's own rerun by ~150 ms of pandas and plotly waiting for it."""

    def __init__(self, max_wait_s: float = 2.0):
        self.max_wait_s = max_wait_s
        self._n = 0
        self._quiet = threading.Condition()

    def __enter__(self):
        with self._quiet:
            self._n += 1
        return self

    def __exit__(self, *exc):
        with self._quiet:
            self._n -= 1
            if not self._n:
                self._quiet.notify_all()

    def wait_quiet(self, max_wait_s: float | None = None) -> None:
        """Until no page script runs, at most ``max_wait_s`` (default: the instance's; pages in
        a row never starve it)."""
        with self._quiet:
            self._quiet.wait_for(lambda: not self._n,
                                 timeout=self.max_wait_s if max_wait_s is None else max_wait_s)


DRAWING = Drawing()  # app.py holds it around each page's script


class Later:
    """Values too slow for a page's rerun (seconds on a 10M-frame run), made into their
    :class:`Memo` on one background thread while the page shows the rest.

    ``later(memo, key, make)``: the value when ``memo`` holds it, else None — and ``make`` is
    queued unless it is already queued or being made. One is made at a time (the other core
    serves the pages), the newest request first; of the requests not started only the
    :attr:`keep` newest are kept, so a slider dragged across ten thresholds costs the last
    ones, not all ten. A ``make`` starts once no page script runs (:class:`Drawing`). A ``make``
    that failed raises its error to the next caller of that key (which may queue it again)."""

    def __init__(self, keep: int = 2, drawing: Drawing = DRAWING):
        self.keep = keep
        self.drawing = drawing
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="drivefail-later",
                                        initializer=lowest_priority)
        self._lock = threading.Lock()
        self._wanted: OrderedDict = OrderedDict()  # not started, oldest first: job → (memo, make)
        self._busy: set = set()                     # queued or being made
        self._failed: dict = {}

    def __call__(self, memo: Memo, key: Hashable, make: Callable[[], V]) -> V | None:
        value = memo.peek(key)
        if value is not None:
            return value
        job = (id(memo), key)
        with self._lock:
            error = self._failed.pop(job, None)
            if error is not None:
                raise error
            if job in self._wanted:
                self._wanted.move_to_end(job)  # asked again: the newest
            if job in self._busy:
                return None
            self._busy.add(job)
            self._wanted[job] = (memo, make)
            while len(self._wanted) > self.keep:  # the oldest request waiting is dropped
                self._busy.discard(self._wanted.popitem(last=False)[0])
        self._pool.submit(self._make_newest)  # one task per request: a dropped one finds none
        return None

    def _make_newest(self) -> None:
        self.drawing.wait_quiet()  # the page that asked draws the rest first
        with self._lock:
            if not self._wanted:
                return
            job, (memo, make) = self._wanted.popitem(last=True)
        try:
            memo(job[1], make)
        except Exception as exc:  # kept for the page that asks next
            with self._lock:
                self._failed[job] = exc
        finally:
            with self._lock:
                self._busy.discard(job)

    def idle(self) -> bool:
        """Nothing queued or being made."""
        with self._lock:
            return not self._busy


def mask_key(mask) -> int | None:
    """A cache key for a drive selection mask (None: all frames)."""
    return None if mask is None else hash(mask.tobytes())
