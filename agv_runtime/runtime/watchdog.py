"""The service-manager part: systemd's sd_notify (READY, WATCHDOG, STATUS, STOPPING).

READY=1 once the drives are enabled and scans stream; WATCHDOG=1 is sent by the tick itself
while the loop runs on time (overrun streak below ``safety.overrun_streak_limit``) and the device
supervision tasks are alive, at half the ``$WATCHDOG_USEC`` interval, so a stalled loop gets
the service restarted; STATUS= lines follow the mode and health (at most one a second);
STOPPING=1 first thing at shutdown. Without ``$NOTIFY_SOCKET`` every call is a no-op.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from typing import Optional

from agv_runtime.config import Config
from agv_runtime.runtime.core import TickOutput
from agv_runtime.runtime.parts import RuntimeCounters, TickFacts
from agv_runtime.runtime.sdnotify import SdNotifier, watchdog_interval

log = logging.getLogger("agv.runtime")


class Watchdog:
    def __init__(self, cfg: Config, env: Mapping[str, str], counters: RuntimeCounters):
        self._cfg = cfg
        self._counters = counters
        self.notifier = SdNotifier(env)
        self._every = watchdog_interval(env)
        self.ready_sent = False
        self._stopping_sent = False
        self._last_ping: Optional[float] = None
        self._last_status: Optional[str] = None
        self._last_status_at = -math.inf

    async def __aenter__(self) -> Watchdog:
        self.status("starting: loading planner, opening recorder and telemetry")
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.stopping("shutdown")
        self.notifier.close()

    def status(self, text: str) -> None:
        self._last_status = text
        self.notifier.status(text)

    def stopping(self, reason: str) -> None:
        """STOPPING=1 with the reason (once)."""
        if not self._stopping_sent:
            self._stopping_sent = True
            self.notifier.stopping(f"stopping: {reason}")

    def on_tick(self, tick: TickFacts) -> None:
        cfg, out, now = self._cfg, tick.output, tick.now
        n = self.notifier
        devices_up = not tick.inputs.drive_fault and tick.inputs.lidar_connected
        if not self.ready_sent and devices_up:
            self.ready_sent = True
            log.info("devices up: LiDAR %s:%d streaming, drives enabled; READY", cfg.lidar.host, cfg.lidar.port)
            n.ready(status_text(out))
        if self._every is not None and self.ready_sent:
            healthy = tick.overrun_streak < cfg.safety.overrun_streak_limit and tick.devices_alive
            if healthy and (self._last_ping is None or now - self._last_ping >= self._every * 0.5):
                self._last_ping = now
                self._counters.watchdog_pings += 1
                n.watchdog()
        if self.ready_sent:
            text = status_text(out)
            if text != self._last_status and now - self._last_status_at >= 1.0:
                self.status(text)
                self._last_status_at = now

    def between_ticks(self) -> None:
        pass


def status_text(out: TickOutput) -> str:
    health = out.safety.health.value
    reasons = ",".join(out.safety.reason_names())
    goal = "" if out.goal is None else f" goal=({out.goal[0]:.2f},{out.goal[1]:.2f})"
    return f"running: mode={out.mode} health={health}{' (' + reasons + ')' if reasons else ''}{goal}"
