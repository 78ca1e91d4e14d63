"""The lock of a C handle used by one thread at a time (the bindings release the GIL during C calls).

A plain threading.Lock deadlocks when the thread holding it asks again, which is what a progress callback does
when it calls back into the object whose call is running (``d.deform_sequence(H, progress=lambda f:
d.deform(P))``). HandleLock raises cgp.errors.StateError there instead, naming the object; other threads wait as
with a Lock.
"""
from __future__ import annotations

import threading

from .errors import StateError


class HandleLock:
    __slots__ = ("_lock", "_owner", "_what")

    def __init__(self, what: str):
        self._lock = threading.Lock()
        self._owner = None  # the thread ident inside, else None (only that thread can see its own ident here)
        self._what = what

    def __enter__(self):
        me = threading.get_ident()
        if self._owner == me:
            raise StateError(f"{self._what}: called from inside one of its own running calls (its progress "
                             f"callback?); use another {self._what} there")
        self._lock.acquire()
        self._owner = me
        return self

    def __exit__(self, *exc):
        self._owner = None
        self._lock.release()
        return False
