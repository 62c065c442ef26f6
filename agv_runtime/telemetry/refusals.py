"""Refused remote commands: logged and answered at a bounded rate (a flooding peer must not
flood the log, the recorder's ``/log`` or the publisher's outbox, which also carries the state).

Per command name (goal, stop, ...), the first ``burst`` refusals of each ``window`` seconds are
logged (INFO, one line each), the rest of that window are counted only. The telemetry uses a
second throttle, without log, for the ``cmd/rejected`` answers (50 a second per command name).
The next refusal after the window, or :meth:`RefusalThrottle.flush` (the
telemetry calls it once per tick), logs one summary line: ``refused N more goal command(s) in
the last 10.0 s (last reason: command queue full)``. Thread-safe: refusals come from Zenoh's
threads and from the event loop.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Optional


@dataclass
class _Window:
    start: float
    shown: int = 0
    suppressed: int = 0
    last_reason: str = ""


class RefusalThrottle:
    """``window`` (s) and ``burst`` (refusals shown per window and command name); times are the
    caller's monotonic clock (s). ``log`` None: only counts (the rate limit of the answers)."""

    def __init__(self, log: Optional[logging.Logger], window: float = 10.0, burst: int = 5):
        self._log = log
        self.window = float(window)
        self.burst = int(burst)
        self._lock = threading.Lock()
        self._windows: dict[str, _Window] = {}
        self.suppressed_total = 0  # refusals neither logged nor answered (lifetime)
        self._pending = False  # some window holds suppressed refusals

    def note(self, name: str, reason: str, now: float) -> bool:
        """One refusal of command ``name`` at ``now``; True if it is shown (logged, answered)."""
        summary: Optional[tuple[str, _Window, float]] = None
        with self._lock:
            w = self._windows.get(name)
            if w is None or now - w.start >= self.window:
                if w is not None and w.suppressed:
                    summary = (name, w, now)
                w = self._windows[name] = _Window(now)
            if w.shown < self.burst:
                w.shown += 1
                shown = True
            else:
                w.suppressed += 1
                w.last_reason = reason
                self.suppressed_total += 1
                self._pending = True
                shown = False
        if summary is not None:
            self._summary(*summary)
        if shown and self._log is not None:
            self._log.info("refused %s command: %s", name, reason)
        return shown

    def flush(self, now: float, force: bool = False) -> None:
        """Log the summary of every window that is over (``force``: of every window, at close)
        and had suppressed refusals (cheap when there is none: one attribute read)."""
        if not self._pending:
            return
        done = []
        with self._lock:
            for name, w in list(self._windows.items()):
                if w.suppressed and (force or now - w.start >= self.window):
                    done.append((name, w))
                    del self._windows[name]
            self._pending = any(w.suppressed for w in self._windows.values())
        for name, w in done:
            self._summary(name, w, now)

    def _summary(self, name: str, w: _Window, now: float) -> None:
        if self._log is None:
            return
        self._log.warning("refused %d more %s command(s) in the last %.1f s (last reason: %s)",
                          w.suppressed, name, now - w.start, w.last_reason)
