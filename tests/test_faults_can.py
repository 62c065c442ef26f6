"""Faults of the CAN side a robot meets in a week (issue 15 §3), against the live runtime
(RuntimeApp) with the mock drive on a private python-can virtual channel: a drive that reboots
mid-run, error-passive and bus-off with the controller's restart. Each asserts the observable
reaction: the wheels held at zero from the first tick that sees it, the reason in /health
(``drive_fault`` and its detail), the /log lines, the drives re-initialised and driving again."""

from __future__ import annotations

import asyncio

import can
import pytest

from agv_runtime.control.safety import StopReason
from agv_runtime.drivers.cia402 import EventKind, FaultKind
from agv_runtime.drivers.cia402.codec import CTRL_TX_PASSIVE, ERR_BUS_OFF, ERR_CONTROLLER, ERR_RESTARTED
from agv_runtime.drivers.cia402.state_machine import State402
from tests.drive_rig import FlakyBus
from tests.faults_rig import GOAL, SampledReports, driver_logs, log_lines, moving, topic  # noqa: F401 (fixture)
from tests.runtime_rig import AppRig, wait_for

pytestmark = pytest.mark.usefixtures("driver_logs")


def _target(rig, nid: int) -> int:
    return rig.drive.node(nid).get(0x60FF, 0)


def _error_frame(flags: int, ctrl: int = 0) -> can.Message:
    """An error frame as SocketCAN delivers it (linux/can/error.h: class bits in the id,
    controller status in data[1])."""
    return can.Message(is_error_frame=True, arbitration_id=flags, data=bytes((0, ctrl, 0, 0, 0, 0, 0, 0)),
                       is_extended_id=False)


def test_drive_reboot_mid_run_holds_the_wheels_until_reinitialised(tmp_path):
    async def body():
        rig = AppRig(tmp_path, *GOAL)
        rig.reports = SampledReports(lambda: rig.drive.state(rig.cfg.drives.right_node_id))
        async with rig:
            nid, left = rig.cfg.drives.right_node_id, rig.cfg.drives.left_node_id
            assert await rig.driving(), "the robot never started driving"
            boots = rig.drive.node(nid).boots
            mark = len(rig.reports)
            rig.drive.reboot(nid, boot_time=0.6)  # longer than the heartbeat timeout (0.25 s)
            first = await rig.until(lambda r: r.inputs.drive_fault, 5.0)
            assert first is not None, "the reboot was never noticed"
            assert first.output.wheels == (0.0, 0.0) and StopReason.DRIVE_FAULT in first.output.safety.reasons
            assert await wait_for(lambda: _target(rig, left) == 0, 1.0), "the surviving drive keeps a target"
            assert await wait_for(lambda: rig.drive.node(nid).boots > boots, 5.0), "the mock never booted"
            assert await wait_for(lambda: rig.app.drives.healthy, 10.0), "the drive was never re-initialised"
            assert await rig.driving(10.0), "driving never resumed"
            # Re-initialised with our settings, not left on the factory defaults it booted with.
            node = rig.drive.node(nid)
            assert node.get(0x1017) == rig.cfg.drives.heartbeat_ms and node.state is State402.OPERATION_ENABLED
            ctl = rig.app.drives
            faults = [e for e in ctl.events if e.kind is EventKind.FAULT and e.node_id == nid]
            assert faults and faults[0].fault.kind in (FaultKind.HEARTBEAT_LOST, FaultKind.REBOOTED)
            assert any(e.kind is EventKind.RECOVERED for e in ctl.events)
            # No motion until the drive is back in Operation enabled and every check passed.
            after = list(zip(rig.reports[mark:], rig.reports.samples[mark:]))
            fault_ticks = [i for i, (r, _) in enumerate(after) if r.inputs.drive_fault]
            for r, state in after[fault_ticks[0]:]:
                if moving(r):
                    assert state is State402.OPERATION_ENABLED, (r.index, state)
                    assert not r.inputs.drive_fault and r.output.safety.allowed
            resumed = next(r for r, _ in after[fault_ticks[-1]:] if moving(r))
            healthy_from = after[fault_ticks[-1] + 1][0].inputs.now
            assert resumed.inputs.now - healthy_from >= rig.cfg.safety.resume_delay - 1e-6
        health = [h for h in topic(tmp_path, "/health") if "drive_fault" in h["reasons"]]
        details = [h["drive_fault"] for h in health if h.get("drive_fault")]
        assert details and details[0]["node"] == nid and details[0]["kind"] in ("heartbeat_lost", "rebooted")
        lines = log_lines(tmp_path)
        assert any(f"drive node {nid}" in m and ("heartbeat" in m or "boot-up" in m) for m in lines), lines[-20:]
        assert any("re-initialised" in m for m in lines)
    asyncio.run(body())


def test_error_passive_then_bus_off_and_controller_restart(tmp_path):
    async def body():
        # recovery_interval 5 s: a recovery within it can only come from the restart frame.
        async with AppRig(tmp_path, *GOAL, "drives.recovery_interval=5.0",
                          can_bus=lambda ch: FlakyBus(channel=ch)) as rig:
            side = can.Bus(interface="virtual", channel=rig.channel)  # where the error frames come from
            try:
                left = rig.cfg.drives.left_node_id
                assert await rig.driving(), "the robot never started driving"
                # Error passive (TX error counter > 127): the wheels stop, the reason says why.
                side.send(_error_frame(ERR_CONTROLLER, CTRL_TX_PASSIVE))
                first = await rig.until(lambda r: r.inputs.drive_fault, 5.0)
                assert first is not None and first.output.wheels == (0.0, 0.0)
                assert StopReason.DRIVE_FAULT in first.output.safety.reasons
                f = rig.app.drives.fault
                assert f.kind is FaultKind.BUS_ERROR and "error passive" in f.message and f.node_id is None
                assert await wait_for(lambda: _target(rig, left) == 0, 1.0)
                assert await wait_for(lambda: rig.app.drives.healthy, 10.0), "no recovery after error passive"
                assert await rig.driving(10.0)

                # Bus-off: our controller is off the bus, every send fails (ENOBUFS) ...
                side.send(_error_frame(ERR_BUS_OFF))
                rig.app_bus.failing = True
                first = await rig.until(lambda r: r.inputs.drive_fault, 5.0)
                assert first is not None and first.output.wheels == (0.0, 0.0)
                # (sends may fail before the error frame is read: the bus-off then replaces it)
                assert await wait_for(lambda: rig.app.drives.fault.kind is FaultKind.BUS_OFF, 2.0)
                # ... so the drives hear no master heartbeat and stop by themselves (0x1016/0x6007).
                nid = rig.cfg.drives.right_node_id
                assert await wait_for(lambda: rig.drive.node(nid).comm_loss_trips >= 1, 3.0)
                assert await wait_for(lambda: abs(rig.drive.rpm(nid)) < 1.0, 3.0)
                await asyncio.sleep(0.5)
                assert not rig.app.drives.healthy, "recovered while the bus was still off"
                # restart-ms: the kernel restarts the controller and says so with an error frame.
                rig.app_bus.failing = False
                ctl = rig.app.drives
                seen = len(ctl.events)
                restarted_at = rig.app.clock()
                side.send(_error_frame(ERR_RESTARTED))
                ends = (EventKind.RECOVERED, EventKind.RECOVERY_FAILED)
                assert await wait_for(lambda: any(e.kind in ends for e in ctl.events[seen:]), 4.0)
                attempt = next(e for e in ctl.events[seen:] if e.kind in ends)
                # The restart frame started it (the next periodic attempt is 5 s away); a loaded
                # machine may still see it fail on an SDO timeout and succeed on the next one.
                assert attempt.stamp - restarted_at < rig.cfg.drives.recovery_interval
                assert await wait_for(lambda: rig.app.drives.healthy, 15.0), "not re-initialised after the restart"
                assert await rig.driving(10.0), "driving never resumed after bus-off"
                assert rig.drive.state(nid) is State402.OPERATION_ENABLED
            finally:
                side.shutdown()
        health = topic(tmp_path, "/health")
        kinds = {h["drive_fault"]["kind"] for h in health if h.get("drive_fault")}
        assert {"bus_error", "bus_off"} <= kinds
        lines = log_lines(tmp_path)
        assert any("CAN error passive" in m for m in lines) and any("CAN bus-off" in m for m in lines)
        assert any("CAN controller restarted" in m for m in lines)
    asyncio.run(body())
