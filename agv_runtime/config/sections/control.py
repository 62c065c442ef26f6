"""`control.*`: the control loop's timing."""

from __future__ import annotations

from dataclasses import dataclass

from agv_runtime.config.loader import ConfigError, spec


@dataclass(frozen=True)
class ControlConfig:
    period: float = spec(0.05, gt=0.0, le=1.0, doc="control period T (s); paper sim 0.05, real AGV 0.08")
    phase_lock: bool = spec(
        False, doc="nudge the tick grid so each tick runs phase_lag after a scan arrives (needs period = k x scan period)"
    )
    phase_lag: float = spec(0.002, ge=0.0, doc="phase lock: tick this long after the scan's arrival (s)")
    precise_wakeup: float = spec(
        0.001, ge=0.0, le=0.005,
        doc="the loop sleeps on asyncio until this long before a deadline and the rest with a nanosecond "
            "sleep (asyncio timers fire up to 1 ms late: epoll's millisecond timeout is rounded up); 0 = asyncio only (s)",
    )
    gil_switch_interval: float = spec(
        0.0005, ge=0.0, le=0.1,
        doc="sys.setswitchinterval while the runtime runs: a thread holding the GIL (recorder, telemetry) "
            "gives it to the loop within this (s); 0 keeps Python's default (0.005)",
    )
    gc_freeze: bool = spec(
        True,
        doc="after start-up, move every object alive then (modules, compiled planner, map, Zenoh) out of "
            "the garbage collector's reach (gc.freeze): a full collection, which holds the GIL, then takes "
            "~1 ms instead of ~30-40 ms; undone at shutdown",
    )
    device_retry: float = spec(2.0, gt=0.0, le=60.0, doc="seconds between attempts to bring the drives up at start")
    stop_timeout: float = spec(
        1.5, gt=0.0, le=10.0, doc="SIGTERM/SIGINT: time allowed for wheels zero+disabled, LiDAR stop, MCAP finish (s)"
    )
    wall_clock_step_threshold: float = spec(
        1.0, gt=0.0, le=3600.0,
        doc="a change of wall clock minus monotonic clock beyond this between two ticks (an NTP step, "
            "date -s) is logged and counted in /health (s); ticks and timeouts never use the wall clock",
    )

    def validate(self) -> None:
        if self.phase_lag >= self.period:
            raise ConfigError("phase_lag", f"must be below control.period ({self.period:g} s)")
