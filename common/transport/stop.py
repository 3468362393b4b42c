"""A stop flag that a signal handler may set: `threading.Event`'s `set`/`is_set`/`wait` without its lock.

`threading.Event.set()` takes the event's lock, and `Event.wait()` holds that same lock around its check of
the flag. A SIGTERM handler runs in the main thread between two bytecodes, so when it calls `set()` while the
main thread is inside `wait()` holding the lock, the handler waits for a lock its own thread holds: the process
hangs for ever and only SIGKILL ends it. Measured here: a child looping on `Event.wait(0)` hung on 59 of 100
SIGTERMs; a rollout worker paused at `max_unacked` loops on `wait(0.01)` and hung once in CI's soak
(tests/test_stop_event.py reproduces both sides).

`StopEvent.set()` takes no lock: it sets a bool and writes one byte to a pipe (non-blocking; a full pipe means
already woken). `wait()` polls the pipe's read end, so any number of threads can wait at once and all wake, and
the byte is never read, so the pipe stays readable once set.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import weakref
from typing import Protocol


class StopFlag(Protocol):
    """What domain classes use of a transport's stop flag (StopEvent or threading.Event)."""

    def is_set(self) -> bool: ...
    def set(self) -> None: ...
    def wait(self, timeout: float | None = None) -> bool: ...


class StopEvent:
    """`set()` is safe from a signal handler; `wait(timeout)` returns True once set (module docstring)."""

    def __init__(self) -> None:
        self._read, self._write = os.pipe()
        os.set_blocking(self._write, False)
        self._flag = False
        weakref.finalize(self, _close_pair, self._read, self._write)  # a waiting thread holds `self`

    def is_set(self) -> bool:
        return self._flag

    def set(self) -> None:
        if self._flag:
            return
        self._flag = True  # before the byte: a waiter woken by the byte always sees the flag
        with contextlib.suppress(BlockingIOError):
            os.write(self._write, b"x")

    def wait(self, timeout: float | None = None) -> bool:
        if self._flag:
            return True
        poller = select.poll()  # one per call: a poll object refuses concurrent poll() from two threads
        poller.register(self._read, select.POLLIN)
        ms = -1 if timeout is None else max(0, math.ceil(timeout * 1000))
        poller.poll(ms)  # PEP 475: a signal handler runs, then poll resumes (and sees the byte it wrote)
        return self._flag


def _close_pair(read: int, write: int) -> None:
    for fd in (read, write):
        with contextlib.suppress(OSError):
            os.close(fd)


__all__ = ["StopEvent", "StopFlag"]
