"""Test rig: a MockDrive, a DriveController and a sniffer on one private virtual CAN channel."""

from __future__ import annotations

import asyncio
import threading
import time
import uuid

import can
from can.interfaces.virtual import VirtualBus

from agv_runtime.config import load_config
from agv_runtime.devtools.mock_drive import MockDrive
from agv_runtime.drivers.cia402 import DriveController
from agv_runtime.runtime.device_settings import bus_settings, drive_settings
from tests import waiting

# Short heartbeat, recovery and command timeouts so every fault path runs in about a second
# (heartbeat loss after 250 ms). The reply timeouts (SDO, start-up, CiA 402 state steps) and the
# drive's own master-silence watchdog are generous: the mock drive answers from a thread of this
# process, which a loaded CI machine may not schedule for several hundred ms (the controller's
# supervision forgives its own stalls, see test_a_stalled_supervisor_..., a reply timeout cannot).
FAST = [
    "drives.heartbeat_ms=100", "drives.startup_timeout=3.0", "drives.sdo_timeout=1.0",
    "drives.state_timeout=2.0", "drives.recovery_interval=0.2", "drives.command_timeout=0.3",
    "drives.comm_loss_ms=1000", "drives.master_heartbeat_ms=50", "drives.stop_timeout=0.5",
]


class Collector(can.Listener):
    def __init__(self):
        self.frames: list[tuple[float, can.Message]] = []
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        with self.lock:
            self.frames.append((time.monotonic(), msg))


class FlakyBus(VirtualBus):
    """A virtual bus whose send fails like SocketCAN during bus-off (ENOBUFS) while ``failing``."""

    failing = False

    def send(self, msg, timeout=None):
        if self.failing:
            raise can.CanOperationError("Failed to transmit: No buffer space available [Error Code 105]")
        super().send(msg, timeout)


class Rig:
    def __init__(self, profile: str = "cia402", *sets: str, mock_kw: dict | None = None, flaky: bool = False, start_mock: bool = True):
        self.channel = f"test-{uuid.uuid4().hex[:10]}"
        self.cfg = load_config(None, [f"can.channel={self.channel}", f"drives.profile={profile}", *FAST, *sets])
        self.mock_kw = mock_kw or {}
        self.flaky = flaky
        self.start_mock = start_mock
        self.events = []
        self.run_task = None

    async def __aenter__(self) -> Rig:
        self.sniffer_bus = can.Bus(interface="virtual", channel=self.channel)
        self.sniff = Collector()
        self.sniffer = can.Notifier(self.sniffer_bus, [self.sniff], timeout=0.05)
        self.mock_bus = can.Bus(interface="virtual", channel=self.channel)
        self.mock = MockDrive.from_config(self.mock_bus, self.cfg.drives, **self.mock_kw)
        if self.start_mock:
            self.mock.start()
        self.bus = FlakyBus(channel=self.channel) if self.flaky else None
        self.ctl = self.controller(bus=self.bus, on_event=self.events.append)
        return self

    def controller(self, **kw) -> DriveController:
        """A DriveController on this rig's bus settings and drive settings."""
        return DriveController(bus_settings(self.cfg.can), drive_settings(self.cfg.drives), **kw)

    async def __aexit__(self, *exc) -> None:
        if self.run_task is not None:
            self.run_task.cancel()
            try:
                await self.run_task
            except (asyncio.CancelledError, Exception):
                pass
        self.ctl.close()
        if self.bus is not None:
            self.bus.shutdown()
        self.mock.stop()
        self.sniffer.stop(1.0)
        self.sniffer_bus.shutdown()
        self.mock_bus.shutdown()

    async def start(self, run: bool = True) -> None:
        await self.ctl.start()
        if run:
            self.run_task = asyncio.get_running_loop().create_task(self.ctl.run())

    def frames(self, cob: int | None = None, since: float = 0.0) -> list[tuple[int, bytes]]:
        with self.sniff.lock:
            return [(m.arbitration_id, bytes(m.data)) for t, m in self.sniff.frames
                    if t >= since and not m.is_error_frame and (cob is None or m.arbitration_id == cob)]

    def kinds(self, event_kind) -> list:
        return [e for e in self.events if e.kind == event_kind]


async def until(pred, timeout: float = waiting.DEADLINE, step: float = 0.005) -> bool:
    """True once ``pred()`` holds (checked every ``step`` s), False after ``timeout`` s: a
    deadline for a failing test only, so generous by default (tests/waiting.py)."""
    return bool(await waiting.until(pred, timeout, step))


async def latest(rig: Rig, cob: int, want: bytes, timeout: float = waiting.DEADLINE) -> bytes:
    """Wait until the newest frame the sniffer saw on ``cob`` is ``want``; return the newest."""

    def newest():
        f = rig.frames(cob)
        return f[-1][1] if f else None

    await until(lambda: newest() == want, timeout)
    return newest()
