"""Background threads that yield the CPU to the ones a person waits on."""
from __future__ import annotations

import os
import threading


def lowest_priority() -> None:
    """The calling thread yields the CPU to the others (Linux sets niceness per thread); elsewhere
    it keeps the process's priority."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
    except (AttributeError, OSError):
        pass
