"""The same bring-up and command path on a SocketCAN vcan0 interface, when the kernel has one."""

import asyncio
import math
import time
from pathlib import Path

import pytest

from agv_runtime.config import load_config
from agv_runtime.devtools.mock_drive import MockDrive
from agv_runtime.drivers.cia402 import DriveController
from agv_runtime.drivers.cia402.bus import open_bus
from agv_runtime.runtime.device_settings import bus_settings, drive_settings

pytestmark = [
    pytest.mark.vcan,
    pytest.mark.skipif(not Path("/sys/class/net/vcan0").exists(),
                       reason="no SocketCAN vcan0 here (sudo modprobe vcan; ip link add dev vcan0 type vcan; ip link set up vcan0)"),
]


@pytest.mark.parametrize("profile", ["cia402", "zlac8015d"])
def test_bring_up_and_jog_on_vcan0(profile):
    cfg = load_config(None, ["can.interface=socketcan", "can.channel=vcan0", f"drives.profile={profile}", "drives.heartbeat_ms=100"])
    mock_bus = open_bus(bus_settings(cfg.can))
    mock = MockDrive.from_config(mock_bus, cfg.drives).start()

    async def body():
        ctl = DriveController(bus_settings(cfg.can), drive_settings(cfg.drives))
        try:
            await ctl.start()
            sup = asyncio.create_task(ctl.run())
            w = 40 * 2 * math.pi / 60
            end = time.monotonic() + 15.0  # a deadline for a failing test
            while time.monotonic() < end and ctl.feedback().left_rad_s != pytest.approx(w, rel=0.05):
                ctl.command_wheels(w, w)
                await asyncio.sleep(0.05)  # the control period
            assert ctl.healthy
            assert ctl.feedback().left_rad_s == pytest.approx(40 * 2 * math.pi / 60, rel=0.05)
            sup.cancel()
            await ctl.stop()
        finally:
            ctl.close()

    try:
        asyncio.run(asyncio.wait_for(body(), 20))
    finally:
        mock.stop()
        mock_bus.shutdown()
