"""Device supervision: the LiDAR link and the wheel drives, as one part of the runtime.

* :class:`LidarDevice`: the :class:`~agv_runtime.drivers.lms111.client.Lms111Client` task
  (reconnects forever with backoff); every raw telegram is numbered and recorded
  (``/lidar/telegram``), the newest decoded ScanFrame is kept for the tick.
* :class:`DriveDevice`: brings the drives up, retried every ``control.device_retry`` s with a
  one-line message, then supervises them (:meth:`DriveController.run`: faults, recovery); every
  CAN frame is numbered and recorded (``/can/rx`` with the receipt stamp the feedback decoder
  used, ``/can/tx``); its feedback becomes :class:`WheelOdometry` through ``drives.wheel_radius``.
* :class:`Devices`: the async context manager the runtime enters; on exit the wheels are
  zeroed at once, then the drives are stopped (standstill, disable voltage) while the LiDAR
  client stops its stream, concurrently, within 70 % of the stop budget.

The config is mapped onto the drivers' own settings here (device_settings); the drivers know
nothing of it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from typing import Any, Optional, Protocol

from agv_runtime.config import Config
from agv_runtime.drivers.cia402 import DriveController, DriveError, DriveEvent, WheelFeedback
from agv_runtime.drivers.lms111.client import LidarEvent, Lms111Client
from agv_runtime.drivers.lms111.convert import ScanFrame
from agv_runtime.runtime.device_settings import bus_settings, drive_settings, lidar_settings
from agv_runtime.runtime.parts import RuntimeCounters, StopBudget
from agv_runtime.types import WheelOdometry
from agv_runtime.wheels import wheel_odometry

log = logging.getLogger("agv.runtime")

SHARE_FOR_DEVICES = 0.7  # of the stop budget; the recorder and Zenoh get the rest


class DeviceRecording(Protocol):
    """Where raw device traffic goes (the MCAP recorder)."""

    def record_lidar_telegram(self, raw: bytes, stamp: float, dialect: str = ..., seq: Optional[int] = ...) -> bool: ...

    def record_can_frame(self, direction: str, msg: Any, stamp: float, seq: Optional[int] = ...) -> bool: ...


class LidarDevice:
    def __init__(self, cfg: Config, recording: DeviceRecording, counters: RuntimeCounters, clock: Callable[[], float]):
        self._cfg = cfg
        self._recording = recording
        self._counters = counters
        self.client = Lms111Client(lidar_settings(cfg.lidar), self._on_scan, self._on_event, clock=clock)
        self.frame: Optional[ScanFrame] = None
        self.seq = -1  # /lidar/telegram seq of ``frame``
        self.arrivals = 0

    @property
    def connected(self) -> bool:
        return self.client.connected

    def _on_scan(self, frame: ScanFrame) -> None:
        seq = self._counters.telegrams
        self._counters.telegrams += 1
        self._recording.record_lidar_telegram(frame.raw, frame.received_at, self._cfg.lidar.dialect, seq=seq)
        self.frame = frame
        self.seq = seq
        self.arrivals += 1

    def _on_event(self, event: LidarEvent) -> None:
        li = self._cfg.lidar
        if event.kind in ("disconnected", "stale"):
            log.warning("LiDAR %s:%d: %s", li.host, li.port, event.message)
        elif event.kind in ("started", "resumed"):
            log.info("LiDAR: %s", event.message)
        elif event.kind == "callback_error":
            log.error("LiDAR: %s", event.message)


class DriveDevice:
    """``can_bus``: an open bus to use instead of ``can.*`` (HIL, tests); ``status(text)``: a
    one-line status for the service manager."""

    def __init__(self, cfg: Config, recording: DeviceRecording, counters: RuntimeCounters, clock: Callable[[], float],
                 status: Callable[[str], None], can_bus: Any = None):
        self._cfg = cfg
        self._recording = recording
        self._counters = counters
        self._clock = clock
        self._status = status
        self._can_bus = can_bus
        self.controller: Optional[DriveController] = None
        self.started = False  # a bring-up succeeded
        self.rx_seq = -1  # the last /can/rx seq recorded
        self._tx_seq = -1
        self._odom_seq = -1
        self._odom_stamp: Optional[float] = None
        self._fault_seen: Any = None
        self._fault_dict: Optional[dict] = None

    @property
    def healthy(self) -> bool:
        return self.controller is not None and self.controller.healthy

    async def run(self) -> None:
        """Bring the drives up (retrying with a clear message), then supervise them forever."""
        cfg = self._cfg
        while True:
            self._counters.drive_start_attempts += 1
            ctl = DriveController(bus_settings(cfg.can), drive_settings(cfg.drives), bus=self._can_bus, clock=self._clock,
                                  on_frame=self._on_frame, on_event=self._on_event)
            self.controller = ctl
            try:
                await ctl.start()
                self.started = True
                break
            except DriveError as exc:
                log.warning("drives: %s; retrying in %g s", exc, cfg.control.device_retry)
                self._status(f"starting: drives not up ({exc}); retrying")
                ctl.close()
                await asyncio.sleep(cfg.control.device_retry)
        log.info("drives enabled (%s on %s:%s)", cfg.drives.profile, cfg.can.interface, cfg.can.channel)
        await ctl.run()

    def feedback(self) -> Optional[WheelFeedback]:
        return None if self.controller is None else self.controller.feedback()

    def fault_summary(self) -> Optional[dict]:
        """The latched drive fault as ``{"kind", "node", "message"}`` (None when there is none):
        the detail behind the ``drive_fault`` stop reason in /health and the Zenoh state. The
        dict is rebuilt only when the fault changes (it is handed out every tick)."""
        ctl = self.controller
        fault = None if ctl is None else ctl.fault
        if fault is not self._fault_seen:
            self._fault_seen = fault
            self._fault_dict = None if fault is None else {"kind": fault.kind.value, "node": fault.node_id,
                                                           "message": fault.message}
        return self._fault_dict

    def odometry(self, fb: Optional[WheelFeedback]) -> tuple[Optional[WheelOdometry], int]:
        """Cumulative wheel travel from feedback ``fb`` and its seq (one per new TPDO stamp)."""
        if fb is None or not fb.stamp > 0.0:  # no TPDO yet
            return None, -1
        if fb.stamp != self._odom_stamp:
            self._odom_stamp = fb.stamp
            self._odom_seq += 1
        return wheel_odometry(fb.stamp, fb.left_pos_rad, fb.right_pos_rad, self._cfg.drives.wheel_radius), self._odom_seq

    def command_wheels(self, left: float, right: float) -> None:
        if self.controller is not None:
            self.controller.command_wheels(left, right)

    async def stop(self) -> None:
        ctl = self.controller
        if ctl is None or not self.started:
            return
        try:
            await ctl.stop()
        except DriveError as exc:  # a drive did not confirm; it stops itself on comm loss
            log.warning("drives: %s", exc)

    def close(self) -> None:
        if self.controller is not None:
            with contextlib.suppress(Exception):
                self.controller.close()

    def _on_frame(self, direction: str, msg: Any, stamp: float) -> None:
        # rx frames carry the controller's own receipt stamp, the one its feedback carries, so
        # replay re-decodes every frame with exactly the stamp the live decoder used.
        if direction == "rx":
            self.rx_seq += 1
            seq = self.rx_seq
            self._counters.can_rx += 1
        else:
            self._tx_seq += 1
            seq = self._tx_seq
            self._counters.can_tx += 1
        self._recording.record_can_frame(direction, msg, stamp, seq=seq)

    def _on_event(self, event: DriveEvent) -> None:
        kind = event.kind.value
        if kind in ("recovered", "enabled"):
            log.info("drives: %s", event.message)
        elif kind not in ("fault", "recovery_failed"):  # those the controller logs itself
            log.debug("drives: %s", event.message)


class Devices:
    """The LiDAR and the drives with their supervision tasks (one lifecycle, see the module
    docstring). ``alive`` is False once a supervision task ended (the watchdog then stops
    pinging and systemd restarts the service)."""

    def __init__(self, cfg: Config, recording: DeviceRecording, counters: RuntimeCounters, clock: Callable[[], float],
                 budget: StopBudget, status: Callable[[str], None], can_bus: Any = None):
        self.lidar = LidarDevice(cfg, recording, counters, clock)
        self.drives = DriveDevice(cfg, recording, counters, clock, status, can_bus)
        self._budget = budget
        self._lidar_task: Optional[asyncio.Task] = None
        self._drive_task: Optional[asyncio.Task] = None

    @property
    def alive(self) -> bool:
        return all(t is not None and not t.done() for t in (self._lidar_task, self._drive_task))

    async def __aenter__(self) -> Devices:
        loop = asyncio.get_running_loop()
        self._lidar_task = loop.create_task(self.lidar.client.run(), name="agv-lidar")
        self._drive_task = loop.create_task(self.drives.run(), name="agv-drives")
        return self

    async def __aexit__(self, *exc: object) -> None:
        # Wheels first: zero at once, then stop() waits for standstill and disables voltage,
        # while the LiDAR client sends sEN LMDscandata 0 and LMCstopmeas.
        stops: list[asyncio.Future] = []
        if self.drives.controller is not None and self.drives.started:
            with contextlib.suppress(Exception):
                self.drives.command_wheels(0.0, 0.0)
            stops.append(asyncio.ensure_future(self.drives.stop()))
        if self._lidar_task is not None:
            self._lidar_task.cancel()
            stops.append(self._lidar_task)
        remaining = self._budget.left(SHARE_FOR_DEVICES, floor=0.1)
        if stops:
            _, pending = await asyncio.wait(stops, timeout=remaining)
            for p in pending:
                p.cancel()
            if pending:
                log.warning("shutdown: %d device task(s) did not finish within %.2f s", len(pending), remaining)
        tasks = [t for t in (self._lidar_task, self._drive_task) if t is not None]
        for t in tasks:
            t.cancel()
        with contextlib.suppress(BaseException):
            await asyncio.wait_for(asyncio.gather(*tasks, return_exceptions=True), 0.3)
        self.drives.close()
