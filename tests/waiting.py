"""Waiting on conditions in real-time tests, never on fixed sleeps.

A real-time test waits until what it checks holds, with a generous deadline: the deadline only
bounds a failing test, a passing one returns as soon as the condition is true, so a loaded
machine (2 cores shared by several suites) makes the test slower, never red. Where a
deterministic clock exists (the mock drive's ``advance(now)``, :class:`ManualClock`, the
recorder's injected clock) tests use that instead.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from typing import Optional, TypeVar

T = TypeVar("T")

# Seconds. Generous on purpose: a condition that holds in 50 ms on a quiet machine may take
# seconds beside four busy loops; only a failing test ever waits this long.
DEADLINE = 10.0


def wait_until(pred: Callable[[], T], timeout: float = DEADLINE, step: float = 0.01) -> Optional[T]:
    """Poll ``pred`` every ``step`` s until it returns something truthy; return that value, or
    the last (falsy) value after ``timeout`` s."""
    end = time.monotonic() + timeout
    while True:
        value = pred()
        if value or time.monotonic() >= end:
            return value
        time.sleep(step)


async def until(pred: Callable[[], T], timeout: float = DEADLINE, step: float = 0.005) -> Optional[T]:
    """:func:`wait_until` on the event loop (other tasks run while it waits)."""
    end = time.monotonic() + timeout
    while True:
        value = pred()
        if value or time.monotonic() >= end:
            return value
        await asyncio.sleep(step)


class ManualClock:
    """A monotonic clock (s) that moves only when the test says so; thread-safe, for the mock
    drive's and the recorder's ``clock=``."""

    def __init__(self, start: float = 1000.0):
        self._t = start
        self._lock = threading.Lock()

    def __call__(self) -> float:
        with self._lock:
            return self._t

    def advance(self, dt: float) -> float:
        with self._lock:
            self._t += dt
            return self._t
