"""Test rig: the real RuntimeApp against a mock LMS111 over TCP and a mock drive on a private
virtual CAN channel, all in this process on 127.0.0.1."""

from __future__ import annotations

import asyncio
import json
import uuid
from pathlib import Path

import can

from agv_runtime.config import load_config
from agv_runtime.devtools.loopback import free_port
from agv_runtime.devtools.mock_drive import MockDrive
from agv_runtime.devtools.mock_lidar import MockLms111, room_profile
from agv_runtime.runtime.app import RuntimeApp
from tests import waiting

REPO = Path(__file__).resolve().parents[1]

# Quick drive bring-up and fault handling (see tests/drive_rig.py).
FAST_DRIVES = [
    "drives.heartbeat_ms=100", "drives.startup_timeout=3.0", "drives.sdo_timeout=1.0",
    "drives.state_timeout=2.0", "drives.recovery_interval=0.2", "drives.command_timeout=0.3",
    "drives.comm_loss_ms=1000", "drives.master_heartbeat_ms=50", "drives.stop_timeout=0.3",
]


def drain(sub) -> list[dict]:
    out = []
    while True:
        s = sub.try_recv()
        if s is None:
            return out
        out.append(json.loads(s.payload.to_string()))


async def wait_for(pred, timeout: float = waiting.DEADLINE, step: float = 0.01):
    """``pred()``'s first truthy value, or None after ``timeout`` s (a deadline for a failing
    test only; tests/waiting.py)."""
    return await waiting.until(pred, timeout, step) or None


class AppRig:
    """``async with AppRig(tmp_path, *sets) as rig``: mocks up, the app running; ``rig.reports``
    holds every TickReport; ``rig.zenoh_port`` is the app's Zenoh endpoint."""

    def __init__(self, log_dir: Path, *sets: str, env: dict | None = None, source=None, can_bus=None):
        self.log_dir = Path(log_dir)
        self.can_bus = can_bus  # None, or channel -> the app's open python-can bus (e.g. a FlakyBus)
        self.sets = list(sets)
        self.env = env or {}
        # The mock's room moves with the robot, so a front wall inside planner.memory.mark_range
        # (8 m) would be remembered ever nearer the start and wall the goal off: replans then
        # fail or succeed by timing. Beyond that range it never marks; the side walls make a
        # corridor along the route to every test's goal (y = 8 m).
        self.source = source or room_profile(left=2.0, right=2.0, front=12.0, back=1.5)
        self.reports = []

    async def __aenter__(self) -> AppRig:
        self.lidar = MockLms111("127.0.0.1", 0, "cola-a", 50.0, 0.5, source=self.source)
        await self.lidar.start()
        self.channel = f"rt-{uuid.uuid4().hex[:10]}"
        self.zenoh_port = free_port()
        self.cfg = load_config(REPO / "config" / "sim.yaml", [
            "map.file=scenarios/maps/hall.yaml", "mission.initial_pose=[2.0, 8.0, 0.0]",
            f"lidar.port={self.lidar.port}", f"can.channel={self.channel}",
            f"telemetry.zenoh.listen=[tcp/127.0.0.1:{self.zenoh_port}]", f"recorder.dir={self.log_dir}",
            "recorder.fsync=false", "telemetry.robot_id=t1", *FAST_DRIVES, *self.sets])
        self.mock_bus = can.Bus(interface="virtual", channel=self.channel)
        self.drive = MockDrive.from_config(self.mock_bus, self.cfg.drives, own_bus=True).start()
        self.app_bus = None if self.can_bus is None else self.can_bus(self.channel)
        self.app = RuntimeApp(self.cfg, observer=self.reports.append, install_signals=False, env=self.env,
                              can_bus=self.app_bus)
        self.task = asyncio.get_running_loop().create_task(self.app.run())
        return self

    async def __aexit__(self, *exc) -> None:
        self.app.request_stop("test done")
        try:
            await asyncio.wait_for(self.task, 5.0)
        finally:
            await self.lidar.stop()
            self.drive.stop()
            if self.app_bus is not None:
                self.app_bus.shutdown()

    async def until(self, pred, timeout: float = 20.0):
        """Wait for a tick report satisfying ``pred``; returns it (or None)."""
        start = len(self.reports)

        def check():
            for r in self.reports[start:]:
                if pred(r):
                    return r
            return None

        return await wait_for(check, timeout)

    async def driving(self, timeout: float = 45.0):
        return await self.until(lambda r: r.output.command.v > 0.2, timeout)
