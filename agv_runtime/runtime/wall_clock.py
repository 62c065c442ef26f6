"""Noticing a step of the wall clock (NTP, ``date -s``, an RTC-less PC that syncs late).

The runtime never uses the wall clock for anything that influences a command: ticks, device
timeouts, supervision and replay run on the monotonic clock. Wall time appears only as a label
(the Zenoh ``time`` field, MCAP log times, file names, retention ages). A step is therefore
harmless to driving but confusing in a log, so it is noticed and recorded: :meth:`check`
compares ``wall() - monotonic`` with the previous tick's and, when it moved by more than
``threshold`` seconds, logs one warning line (``/log``) and counts it; the figures go into
``/health`` and the Zenoh state every tick.

MCAP log times are the wall clock read when the recorder started plus monotonic time since
(``wall_minus_monotonic_ns`` in each file's metadata), so a step never reorders a log; the
``wall_clock`` figures in ``/health`` say by how much the real wall clock differs by now.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Optional

log = logging.getLogger("agv.runtime")


class WallClockWatch:
    """``clock``: the loop's monotonic clock (s); ``wall``: Unix time (s); a jump of their
    difference beyond ``threshold`` (s) between two checks is a step."""

    def __init__(self, clock: Callable[[], float] = time.monotonic, wall: Optional[Callable[[], float]] = None,
                 threshold: float = 1.0):
        self._clock = clock
        # None: ``time.time`` looked up at each call, so a test that patches it sees the step.
        self._wall = wall if wall is not None else (lambda: time.time())
        self.threshold = threshold
        self._offset: Optional[float] = None
        self.total_step = 0.0
        self.steps = 0
        self.last_step: Optional[float] = None  # s, + = the wall clock jumped forward
        self._figures: Optional[dict] = None

    def check(self, now: Optional[float] = None) -> dict:
        """Once per tick. ``now``: the monotonic time read right next to the wall clock (None:
        read here, the default; a tick's wake-up time would count its compute time). Returns the
        figures ``{"steps", "last_step_s", "total_step_s"}``: steps seen, the newest step (s) and
        the sum of all steps (s: how far the wall clock is off the log times' mapping, slow NTP
        slewing aside). The same dict object comes back until something changes."""
        mono = self._clock() if now is None else now
        offset = self._wall() - mono
        if self._offset is None:
            self._offset = offset
        step = offset - self._offset
        self._offset = offset
        if abs(step) > self.threshold:
            self.steps += 1
            self.last_step = step
            self.total_step += step
            self._figures = None
            log.warning("wall clock stepped by %+.3f s (now %s UTC); ticks, timeouts and replay run on the "
                        "monotonic clock, log times keep the start-up mapping (wall clock %+.3f s off it)",
                        step, time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(mono + offset)), self.total_step)
        if self._figures is None:
            self._figures = {"steps": self.steps, "last_step_s": None if self.last_step is None else round(self.last_step, 3),
                             "total_step_s": round(self.total_step, 3)}
        return self._figures
