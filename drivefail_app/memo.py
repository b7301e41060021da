"""A small thread-safe LRU for the per-run caches (one analysis is shared by every app session)."""
from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Callable, Hashable, TypeVar

V = TypeVar("V")


class Memo:
    """``memo(key, make)``: the value cached for ``key``, else ``make()`` cached (``size`` kept)."""

    def __init__(self, size: int):
        self.size = size
        self._items: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def __call__(self, key: Hashable, make: Callable[[], V]) -> V:
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
        value = make()  # outside the lock: two sessions may both make it, one wins
        with self._lock:
            self._items[key] = value
            while len(self._items) > self.size:
                self._items.popitem(last=False)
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
