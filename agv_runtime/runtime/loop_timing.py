"""Control-loop timing: drift-free deadlines, overruns, jitter statistics, phase lock to scans.

All times are seconds on one monotonic clock, passed in by the caller; nothing here reads a
clock except :func:`sleep_until`, which takes the clock as a parameter. Deadlines are
``origin + k * period`` (never "previous wake-up + period"), so a late wake-up does not push
every later tick back: the schedule does not drift.

Typical use in the loop::

    sched = TickScheduler(period, start=clock())
    while True:
        await sleep_until(sched.deadline, clock)
        woke = clock()
        ...one tick...
        timing = sched.complete(woke, clock())   # TickTiming; sched.deadline is now the next one
        stats.add(timing, scan_age)
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass(frozen=True)
class TickTiming:
    """How one tick went (s). ``jitter`` = wake-up minus deadline (>= 0 in practice);
    ``overrun`` means the tick finished after the next deadline; ``skipped`` deadlines were
    dropped (the schedule stays on its grid); ``overrun_streak`` counts consecutive overruns."""

    index: int
    deadline: float
    woke: float
    done: float
    jitter: float
    compute: float
    overrun: bool
    skipped: int
    overrun_streak: int


class TickScheduler:
    """Deadlines on a fixed grid ``origin + k * period``.

    ``complete(woke, done)`` records the tick that ran for :attr:`deadline` and moves to the next
    deadline; after an overrun the next tick is due at once (for the latest grid point already
    passed, so its jitter shows how late it is) and older missed grid points are skipped
    (counted), not run late in a burst. ``phase_lock`` nudges the grid so ticks land a fixed lag after scan
    arrivals (see its docstring).
    """

    def __init__(self, period: float, start: float):
        if not (period > 0.0 and math.isfinite(period)):
            raise ValueError(f"period must be a positive number of seconds, got {period!r}")
        self.period = float(period)
        self.origin = float(start)
        self.index = 0
        self.overrun_streak = 0
        self.overruns = 0
        self.skipped = 0

    @property
    def deadline(self) -> float:
        """When the next tick is due (s)."""
        return self.origin + self.index * self.period

    def complete(self, woke: float, done: float) -> TickTiming:
        deadline = self.deadline
        index = self.index
        nxt = index + 1
        # After an overrun the next tick runs at once, for the latest grid point already due;
        # older missed grid points are skipped rather than run late in a burst.
        latest_due = math.floor((done - self.origin) / self.period)
        skipped = max(0, latest_due - nxt)
        overrun = done > self.origin + nxt * self.period
        self.index = max(nxt, latest_due)
        if overrun:
            self.overruns += 1
            self.overrun_streak += 1
        else:
            self.overrun_streak = 0
        self.skipped += skipped
        return TickTiming(index, deadline, woke, done, woke - deadline, done - woke, overrun, skipped,
                          self.overrun_streak)

    def phase_lock(self, scan_arrival: float, scan_period: float, lag: float,
                   gain: float = 0.5, max_step: float = 0.001) -> float:
        """Shift the grid so the next deadline falls ``lag`` seconds after a scan arrival.

        ``scan_arrival`` is when the newest scan was received (s, same clock). The phase error is
        the next deadline's offset from ``arrival + lag`` modulo the scan period, mapped to
        [-scan_period/2, scan_period/2); the grid moves by ``-gain * error``, at most ``max_step``
        per call so a jittery arrival cannot jerk the loop. Only meaningful when the control
        period is a whole multiple of the scan period (0.08 s = 4 x 0.02 s); otherwise the error
        wanders and the shifts stay bounded. Returns the shift applied (s).
        """
        if not (scan_period > 0.0):
            return 0.0
        err = (self.deadline - scan_arrival - lag) % scan_period
        if err >= scan_period / 2.0:
            err -= scan_period
        shift = max(-max_step, min(max_step, -gain * err))
        self.origin += shift
        return shift


class TimingStats:
    """Rolling tick statistics over the last ``capacity`` ticks plus lifetime counters."""

    def __init__(self, capacity: int = 2048):
        self.capacity = int(capacity)
        self._jitter = np.zeros(self.capacity)
        self._compute = np.zeros(self.capacity)
        self._scan_age = np.full(self.capacity, np.nan)
        self._n = 0
        self.ticks = 0
        self.overruns = 0
        self.skipped = 0
        self.max_overrun_streak = 0

    def add(self, timing: TickTiming, scan_age: Optional[float] = None) -> None:
        k = self._n % self.capacity
        self._jitter[k] = timing.jitter
        self._compute[k] = timing.compute
        self._scan_age[k] = np.nan if scan_age is None else scan_age
        self._n += 1
        self.ticks += 1
        self.overruns += int(timing.overrun)
        self.skipped += timing.skipped
        self.max_overrun_streak = max(self.max_overrun_streak, timing.overrun_streak)

    def snapshot(self) -> TimingStats:
        """A copy (for building a :meth:`summary` on another thread)."""
        c = TimingStats.__new__(TimingStats)
        c.__dict__.update(self.__dict__)
        c._jitter, c._compute, c._scan_age = self._jitter.copy(), self._compute.copy(), self._scan_age.copy()
        return c

    def summary(self) -> dict:
        """Figures in milliseconds (p50/p99/max over the window) and counters; JSON-ready."""
        n = min(self._n, self.capacity)
        out: dict = {"ticks": self.ticks, "overruns": self.overruns, "skipped": self.skipped,
                     "max_overrun_streak": self.max_overrun_streak}
        for name, arr in (("jitter_ms", self._jitter), ("compute_ms", self._compute), ("scan_age_ms", self._scan_age)):
            window = arr[:n]
            window = window[np.isfinite(window)]
            if window.size == 0:
                out[name] = {"p50": None, "p99": None, "max": None}
            else:
                p50, p99 = np.percentile(window, [50, 99]) * 1e3
                out[name] = {"p50": float(p50), "p99": float(p99), "max": float(window.max() * 1e3)}
        return out


async def sleep_until(deadline: float, clock: Callable[[], float] = time.monotonic, precise: float = 0.0) -> None:
    """Sleep until ``clock() >= deadline`` (returns at once if it already passed).

    asyncio's timer runs on ``time.monotonic``; with another clock the sleep is ``deadline -
    clock()`` seconds of loop time, which is what a simulated clock wants.

    asyncio timers fire up to 1 ms late (the selector's timeout is whole milliseconds, rounded
    up). With ``precise`` > 0 (s) the asyncio sleep ends ``precise`` before the deadline and the
    rest is a ``time.sleep`` (nanosecond timer, GIL released), which blocks the event loop for at
    most ``precise`` s; pending I/O is handled right after the tick."""
    delay = deadline - clock()
    if delay > precise:
        await asyncio.sleep(delay - precise)
    if precise > 0.0:
        rest = deadline - clock()
        if rest > 0.0:
            time.sleep(min(rest, precise))
