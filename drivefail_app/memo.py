"""A small thread-safe LRU for the per-run caches (one analysis is shared by every app session)."""
from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Callable, Hashable, TypeVar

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


def mask_key(mask) -> int | None:
    """A cache key for a drive selection mask (None: all frames)."""
    return None if mask is None else hash(mask.tobytes())
