"""DriveController against the mock drive on python-can's virtual bus: exact frames, feedback,
every fault path and its recovery, the command timeout, the drive's own stop."""

import asyncio
import math
import time

import can
import pytest

from agv_runtime.drivers.cia402 import DriveError, DriveState, EventKind, FaultKind
from agv_runtime.drivers.cia402.state_machine import State402
from tests.drive_rig import Rig, latest, until
from tests.waiting import ManualClock

RPM = 2 * math.pi / 60  # rad/s per rpm


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 60))


async def command_until(rig: Rig, left: float, right: float, pred, period: float = 0.05) -> bool:
    """Command the wheels every ``period`` s, as the control loop does, until ``pred()`` holds
    (a generous deadline: a loaded machine makes this slower, never false)."""
    async def step():
        rig.ctl.command_wheels(left, right)
        await asyncio.sleep(period)  # the control period, not a wait for a result
        return pred()

    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        if await step():
            return True
    return bool(pred())


# Master -> drive frames of a cia402 node-1 bring-up with tests.drive_rig.FAST, written out by
# hand from can_drive.md §1.6/§1.7/§1.9 (not generated from the code under test).
CIA402_NODE1 = """
000 80 01
601 40 00 10 00 00 00 00 00
601 40 41 60 00 00 00 00 00
601 2B 17 10 00 64 00 00 00
601 23 16 10 01 E8 03 7F 00
601 2B 07 60 00 03 00 00 00
601 2F 60 60 00 03 00 00 00
601 40 61 60 00 00 00 00 00
601 23 83 60 00 D0 07 00 00
601 23 84 60 00 D0 07 00 00
601 23 FF 60 00 00 00 00 00
601 23 00 14 01 01 02 00 80
601 2F 00 16 00 00 00 00 00
601 23 00 16 01 20 00 FF 60
601 2F 00 16 00 01 00 00 00
601 2F 00 14 02 FF 00 00 00
601 23 00 14 01 01 02 00 00
601 23 01 14 01 01 03 00 80
601 23 02 14 01 01 04 00 80
601 23 03 14 01 01 05 00 80
601 23 00 18 01 81 01 00 80
601 2F 00 1A 00 00 00 00 00
601 23 00 1A 01 10 00 41 60
601 23 00 1A 02 20 00 6C 60
601 2F 00 1A 00 02 00 00 00
601 2F 00 18 02 FF 00 00 00
601 2B 00 18 05 14 00 00 00
601 23 00 18 01 81 01 00 00
601 23 01 18 01 81 02 00 80
601 2F 01 1A 00 00 00 00 00
601 23 01 1A 01 20 00 64 60
601 2F 01 1A 00 01 00 00 00
601 2F 01 18 02 FF 00 00 00
601 2B 01 18 05 14 00 00 00
601 23 01 18 01 81 02 00 00
601 23 02 18 01 81 03 00 80
601 23 03 18 01 81 04 00 80
000 01 01
601 2B 40 60 00 06 00 00 00
601 40 41 60 00 00 00 00 00
601 2B 40 60 00 07 00 00 00
601 40 41 60 00 00 00 00 00
601 2B 40 60 00 0F 00 00 00
601 40 41 60 00 00 00 00 00
"""

ZLAC = """
000 80 01
601 40 00 10 00 00 00 00 00
601 40 41 60 00 00 00 00 00
601 2B 17 10 00 64 00 00 00
601 2B 00 20 00 E8 03 00 00
601 2B 0F 20 00 00 00 00 00
601 2F 60 60 00 03 00 00 00
601 40 61 60 00 00 00 00 00
601 23 83 60 01 C8 00 00 00
601 23 83 60 02 C8 00 00 00
601 23 84 60 01 C8 00 00 00
601 23 84 60 02 C8 00 00 00
601 23 FF 60 01 00 00 00 00
601 23 FF 60 02 00 00 00 00
601 23 00 14 01 01 02 00 80
601 2F 00 16 00 00 00 00 00
601 23 00 16 01 20 01 FF 60
601 23 00 16 02 20 02 FF 60
601 2F 00 16 00 02 00 00 00
601 2F 00 14 02 FF 00 00 00
601 23 00 14 01 01 02 00 00
601 23 01 14 01 01 03 00 80
601 23 02 14 01 01 04 00 80
601 23 03 14 01 01 05 00 80
601 23 00 18 01 81 01 00 80
601 2F 00 1A 00 00 00 00 00
601 23 00 1A 01 20 01 6C 60
601 23 00 1A 02 20 02 6C 60
601 2F 00 1A 00 02 00 00 00
601 2F 00 18 02 FF 00 00 00
601 2B 00 18 05 28 00 00 00
601 23 00 18 01 81 01 00 00
601 23 01 18 01 81 02 00 80
601 2F 01 1A 00 00 00 00 00
601 23 01 1A 01 20 01 64 60
601 23 01 1A 02 20 02 64 60
601 2F 01 1A 00 02 00 00 00
601 2F 01 18 02 FF 00 00 00
601 2B 01 18 05 28 00 00 00
601 23 01 18 01 81 02 00 00
601 23 02 18 01 81 03 00 80
601 2F 02 1A 00 00 00 00 00
601 23 02 1A 01 10 00 41 60
601 2F 02 1A 00 01 00 00 00
601 2F 02 18 02 FF 00 00 00
601 2B 02 18 05 28 00 00 00
601 23 02 18 01 81 03 00 00
601 23 03 18 01 81 04 00 80
000 01 01
601 2B 40 60 00 06 00 00 00
601 40 41 60 00 00 00 00 00
601 2B 40 60 00 07 00 00 00
601 40 41 60 00 00 00 00 00
601 2B 40 60 00 0F 00 00 00
601 40 41 60 00 00 00 00 00
"""


def _expected(text: str) -> list[tuple[int, bytes]]:
    out = []
    for line in text.strip().splitlines():
        cob, _, data = line.partition(" ")
        out.append((int(cob, 16), h(data)))
    return out


@pytest.mark.parametrize("profile,expected,master", [("cia402", CIA402_NODE1, {0x000, 0x601}), ("zlac8015d", ZLAC, {0x000, 0x601})],
                         ids=["cia402", "zlac8015d"])
def test_bring_up_sends_exactly_these_frames(profile, expected, master):
    async def body():
        async with Rig(profile) as rig:
            await rig.start(run=False)
            want = _expected(expected)

            # The sniffer runs on its own thread: let it catch up with the last request first.
            def master_frames():
                return [f for f in rig.frames() if f[0] in master]

            await until(lambda: len(master_frames()) >= len(want))
            sent = master_frames()
            if profile == "cia402":
                sent = sent[: len(want)]  # node 2 follows with the same sequence on 0x602
            assert sent == want
            # The drive's answers confirm each step: write OK, and the statusword walks SOD 0x0640 ->
            # RTSO 0x0621 -> SO 0x0633 -> OE 0x1637 (bits: remote, target reached, voltage enabled, zero speed).
            # Likewise for the drive's last statusword reply.
            def statuswords():
                return [d for c, d in rig.frames(0x581) if d[:4] == h("4B 41 60 00")]

            await until(lambda: len(statuswords()) >= 4)
            replies = rig.frames(0x581)
            assert (0x581, h("60 17 10 00 00 00 00 00")) in replies
            sw = statuswords()
            assert [int.from_bytes(d[4:6], "little") for d in sw] == [0x0640, 0x0621, 0x0633, 0x1637]
            assert rig.ctl.healthy and rig.mock.state(1) is State402.OPERATION_ENABLED
            if profile == "cia402":
                assert await latest(rig, 0x582, h("4B 41 60 00 37 16 00 00")) == h("4B 41 60 00 37 16 00 00")
                assert rig.mock.state(2) is State402.OPERATION_ENABLED
            await rig.ctl.stop()
            assert rig.mock.state(1) is State402.SWITCH_ON_DISABLED
            assert await until(lambda: (0x601, h("2B 40 60 00 00 00 00 00")) in rig.frames(0x601))

    run(body())


def test_cia402_rpdo_bytes_signs_and_feedback():
    async def body():
        async with Rig("cia402") as rig:
            await rig.start()
            rig.ctl.command_wheels(100 * RPM, 100 * RPM)  # both wheels forward at 100 rpm
            assert await latest(rig, 0x201, h("64 00 00 00")) == h("64 00 00 00")
            assert await latest(rig, 0x202, h("9C FF FF FF")) == h("9C FF FF FF")  # mirrored right motor: -100 rpm
            def settled():
                fb = rig.ctl.feedback()
                return (fb.left_rad_s == pytest.approx(100 * RPM, rel=0.02) and fb.left_pos_rad > 0.3
                        and fb.right_rad_s == pytest.approx(100 * RPM, rel=0.02) and fb.right_pos_rad > 0.3)

            assert await command_until(rig, 100 * RPM, 100 * RPM, settled)
            fb = rig.ctl.feedback()
            assert fb.left_rad_s == pytest.approx(100 * RPM, rel=0.02)
            assert fb.right_rad_s == pytest.approx(100 * RPM, rel=0.02)
            assert fb.left_pos_rad > 0.3 and fb.right_pos_rad > 0.3  # both roll forward
            # Same speed on both sides: the angles differ only by when each node's position TPDO
            # (every 20 ms) was last taken, at most about two periods of travel.
            assert abs(fb.left_pos_rad - fb.right_pos_rad) <= 100 * RPM * 0.05
            assert fb.state is DriveState.ENABLED and fb.fault is None and fb.stamp > 0
            assert rig.mock.rpm(1) == pytest.approx(100, rel=0.02) and rig.mock.rpm(2) == pytest.approx(-100, rel=0.02)
            # The TPDOs the mock sent: statusword + velocity (6 bytes) and position (4 bytes).
            tp = rig.frames(0x181)[-1][1]
            assert len(tp) == 6 and int.from_bytes(tp[:2], "little") & 0x6F == 0x27
            assert len(rig.frames(0x281)[-1][1]) == 4

    run(body())


def test_zlac_saturation_keeps_ratio_and_position_wraps():
    async def body():
        start = 2**31 - 2000  # the counters wrap within the first few hundred ms
        async with Rig("zlac8015d", "drives.max_motor_rpm=200", "drives.encoder_cpr=16384",
                       mock_kw={"initial_position": start}) as rig:
            await rig.start()
            rig.ctl.command_wheels(400 * RPM, 200 * RPM)  # over the limit: scaled to 200 / 100 rpm
            assert await latest(rig, 0x201, h("C8 00 00 00 9C FF FF FF")) == h("C8 00 00 00 9C FF FF FF")
            positions = []

            def settled():
                fb = rig.ctl.feedback()
                positions.append(fb.left_pos_rad)
                return (len(positions) >= 10 and fb.left_rad_s == pytest.approx(200 * RPM, rel=0.03)
                        and fb.right_rad_s == pytest.approx(100 * RPM, rel=0.03))

            assert await command_until(rig, 400 * RPM, 200 * RPM, settled)
            assert all(b >= a for a, b in zip(positions, positions[1:]))  # no jump at the wrap
            fb = rig.ctl.feedback()
            assert fb.left_rad_s == pytest.approx(200 * RPM, rel=0.03)
            assert fb.right_rad_s == pytest.approx(100 * RPM, rel=0.03)
            # Let the command time out and the wheels stop, so feedback and drive agree exactly.
            assert await until(lambda: abs(rig.mock.rpm(axis=0)) < 0.01)

            def travelled() -> float:
                return ((rig.mock.node().get(0x6064, 1) - start) % 2**32) / 16384 * 2 * math.pi

            # The next TPDOs carry the standstill position.
            assert await until(lambda: abs(rig.ctl.feedback().left_pos_rad - travelled()) < 1e-3)
            assert rig.mock.node().get(0x6064, 1) < 0  # the drive's 32-bit counter did wrap

    run(body())


def test_command_timeout_zeroes_the_wheels():
    async def body():
        async with Rig("zlac8015d") as rig:
            await rig.start()
            rig.ctl.command_wheels(50 * RPM, 50 * RPM)
            assert await until(lambda: rig.mock.rpm(axis=0) > 40)
            assert await until(lambda: rig.kinds(EventKind.COMMAND_TIMEOUT))
            assert await latest(rig, 0x201, bytes(8)) == bytes(8)
            assert await until(lambda: abs(rig.mock.rpm(axis=0)) < 1)
            assert rig.ctl.healthy  # a timeout is not a fault

    run(body())


def test_heartbeat_loss_zeroes_survivor_quick_stops_and_recovers_on_return():
    async def body():
        async with Rig("cia402") as rig:
            await rig.start()
            rig.ctl.command_wheels(60 * RPM, 60 * RPM)
            assert await until(lambda: rig.mock.rpm(1) > 50)
            rig.mock.disconnect(2)  # right drive unplugged
            assert await until(lambda: rig.ctl.fault is not None)
            fault = rig.ctl.fault
            assert fault.kind is FaultKind.HEARTBEAT_LOST and fault.node_id == 2
            assert not rig.ctl.healthy and rig.ctl.feedback().fault is fault
            assert await latest(rig, 0x201, bytes(4)) == bytes(4)  # survivor commanded to zero
            mark = time.monotonic()
            assert rig.ctl.command_wheels(60 * RPM, 60 * RPM) is False  # motion refused while faulted
            assert await until(lambda: len(rig.frames(0x201, since=mark)) >= 3)  # 50 ms keep-alive
            after = rig.frames(0x201, since=mark)
            assert all(d == bytes(4) for _, d in after)  # keep-alive zeros only
            assert await until(lambda: abs(rig.mock.rpm(1)) < 1)
            assert await until(lambda: (0x602, h("2B 40 60 00 02 00 00 00")) in rig.frames(0x602))  # quick stop, best effort
            assert await until(lambda: rig.kinds(EventKind.RECOVERY_FAILED))
            assert not rig.ctl.healthy  # still gone: recovery attempts fail
            rig.mock.power_cycle(2)  # plugged back in: boots with factory defaults
            assert await until(lambda: rig.ctl.healthy)
            assert rig.kinds(EventKind.RECOVERED)
            assert rig.mock.node(2).get(0x1017) == 100  # fully re-initialised
            assert rig.mock.state(2) is State402.OPERATION_ENABLED
            assert rig.mock.node(2).get(0x60FF) == 0 and rig.mock.node(1).get(0x60FF) == 0  # no old target resumed
            rig.ctl.command_wheels(30 * RPM, 30 * RPM)
            assert await until(lambda: rig.mock.rpm(2) < -25 and rig.mock.rpm(1) > 25)

    run(body())


def test_emcy_fault_then_fault_reset_recovery_and_persistent_fault():
    async def body():
        async with Rig("zlac8015d") as rig:
            await rig.start()
            rig.ctl.command_wheels(40 * RPM, 40 * RPM)
            rig.mock.inject_emcy(0x2310, 0x03, persistent=True)  # continuous over-current
            assert await until(lambda: rig.ctl.fault is not None)
            f = rig.ctl.fault
            assert f.kind is FaultKind.EMCY and f.code == 0x2310 and f.node_id == 1 and "0x2310" in f.message
            assert await latest(rig, 0x201, bytes(8)) == bytes(8)
            # The fault cause persists: fault reset does not clear it, recovery keeps failing.
            assert await until(lambda: rig.kinds(EventKind.RECOVERY_FAILED))
            assert not rig.ctl.healthy
            rig.mock.clear_fault()
            assert await until(lambda: rig.ctl.healthy)
            writes = [d for c, d in rig.frames(0x601) if d[:4] == h("2B 40 60 00")]
            cws = [d[4] for d in writes]
            i = cws.index(0x80)
            assert cws[i - 1] == 0x00  # the rising edge of bit 7: 0x00 then 0x80
            assert rig.mock.state() is State402.OPERATION_ENABLED

    run(body())


def test_statusword_fault_without_emcy_and_left_operation_enabled():
    async def body():
        async with Rig("cia402") as rig:
            await rig.start()
            rig.mock.inject_fault(node=1)
            assert await until(lambda: rig.ctl.fault is not None)
            assert rig.ctl.fault.kind is FaultKind.STATUSWORD_FAULT and rig.ctl.fault.node_id == 1
            assert await latest(rig, 0x202, bytes(4)) == bytes(4)
            assert await until(lambda: rig.ctl.healthy)
            # A drive that drops to Switch on disabled by itself (e.g. local control) is caught too.
            with rig.mock._lock:
                rig.mock.node(2).state = State402.SWITCH_ON_DISABLED
            assert await until(lambda: rig.ctl.fault is not None)
            assert rig.ctl.fault.kind is FaultKind.STATE_LOST and rig.ctl.fault.node_id == 2
            assert await until(lambda: rig.ctl.healthy)

    run(body())


def test_drive_reboot_is_a_fault_and_is_reinitialised():
    async def body():
        async with Rig("zlac8015d") as rig:
            await rig.start()
            rig.mock.power_cycle()
            assert await until(lambda: rig.ctl.fault is not None)
            assert rig.ctl.fault.kind is FaultKind.REBOOTED
            assert await until(lambda: rig.ctl.healthy)
            assert rig.mock.node().get(0x2000) == 1000  # the rig's comm_loss_ms, re-written

    run(body())


def test_sdo_abort_at_start_names_node_object_and_code():
    async def body():
        async with Rig("cia402") as rig:
            rig.mock.abort_on(0x6083, 0, 0x06090031, node=2)
            with pytest.raises(DriveError) as err:
                await rig.start(run=False)
            msg = str(err.value)
            assert "node 2" in msg and "6083:00" in msg and "0x06090031" in msg
            assert err.value.fault.kind is FaultKind.SDO_ABORT and err.value.fault.code == 0x06090031
            # Node 1 was already enabled: it is disabled again, not left live.
            assert rig.mock.state(1) is State402.SWITCH_ON_DISABLED

    run(body())


def test_sdo_abort_during_recovery_is_a_typed_event_then_recovers():
    async def body():
        async with Rig("zlac8015d") as rig:
            await rig.start()
            rig.mock.abort_on(0x6060, 0, 0x08000022)
            rig.mock.inject_fault()
            assert await until(lambda: rig.kinds(EventKind.RECOVERY_FAILED))
            ev = rig.kinds(EventKind.RECOVERY_FAILED)[0]
            assert ev.fault.kind is FaultKind.SDO_ABORT and ev.fault.code == 0x08000022
            rig.mock.abort_on(0x6060, 0, 0)
            assert await until(lambda: rig.ctl.healthy)

    run(body())


def test_drive_that_never_answers_or_never_sends_heartbeat():
    async def body():
        async with Rig("cia402", start_mock=False) as rig:
            with pytest.raises(DriveError) as err:
                await rig.start(run=False)
            assert "does not answer" in str(err.value) and err.value.fault.kind is FaultKind.NO_ANSWER
        async with Rig("zlac8015d") as rig:
            rig.mock.set_ignore_sdo(True)
            with pytest.raises(DriveError, match="node 1 does not answer"):
                await rig.start(run=False)
        async with Rig("zlac8015d", "drives.startup_timeout=0.3") as rig:
            rig.mock.stop_heartbeat()
            with pytest.raises(DriveError) as err:
                await rig.start(run=False)
            assert err.value.fault.kind is FaultKind.NEVER_HEARD and "no Operational heartbeat" in str(err.value)

    run(body())


def test_bus_off_error_frame_stops_and_recovers_warning_only_counts():
    async def body():
        async with Rig("cia402") as rig:
            await rig.start()
            rig.ctl.command_wheels(40 * RPM, 40 * RPM)
            warn = can.Message(is_error_frame=True, arbitration_id=0x004, data=bytes((0, 0x08, 0, 0, 0, 0, 0, 0)), is_extended_id=False)
            rig.sniffer_bus.send(warn)
            assert await until(lambda: rig.kinds(EventKind.BUS_WARNING))
            assert rig.ctl.healthy and rig.ctl.error_frames == 1
            off = can.Message(is_error_frame=True, arbitration_id=0x040, data=bytes(8), is_extended_id=False)
            rig.sniffer_bus.send(off)
            assert await until(lambda: rig.ctl.fault is not None)
            assert rig.ctl.fault.kind is FaultKind.BUS_OFF and rig.ctl.fault.node_id is None
            assert await latest(rig, 0x201, bytes(4)) == bytes(4)
            assert await latest(rig, 0x202, bytes(4)) == bytes(4)
            assert await until(lambda: rig.ctl.healthy)

    run(body())


def test_send_failure_stops_and_recovers_when_the_bus_is_back():
    async def body():
        async with Rig("zlac8015d", flaky=True) as rig:
            await rig.start()
            rig.ctl.command_wheels(40 * RPM, 40 * RPM)
            assert await until(lambda: rig.mock.rpm(axis=0) > 30)
            rig.bus.failing = True
            rig.ctl.command_wheels(40 * RPM, 40 * RPM)
            assert rig.ctl.fault is not None and rig.ctl.fault.kind is FaultKind.SEND_FAILED
            assert "No buffer space" in rig.ctl.fault.message
            # Nothing gets through now; the drive's own 0x2000 watchdog stops the wheels.
            assert await until(lambda: rig.mock.node().comm_loss_trips == 1)
            assert await until(lambda: abs(rig.mock.rpm(axis=0)) < 1)
            rig.bus.failing = False
            assert await until(lambda: rig.ctl.healthy)
            assert rig.kinds(EventKind.RECOVERED)

    run(body())


def test_cia402_drive_stops_itself_when_the_master_heartbeat_stops():
    async def body():
        async with Rig("cia402") as rig:
            await rig.start()
            rig.ctl.command_wheels(60 * RPM, 60 * RPM)
            assert await until(lambda: rig.mock.rpm(1) > 50)
            assert await latest(rig, 0x77F, b"\x05") == b"\x05"  # this computer's heartbeat
            rig.ctl.close()  # the master "dies": no heartbeat, no RPDOs
            assert await until(lambda: rig.mock.state(1) is State402.QUICK_STOP_ACTIVE)  # 0x6007 = 3
            assert rig.mock.state(2) is State402.QUICK_STOP_ACTIVE
            assert await until(lambda: (0x081, h("30 81 11 00 00 00 00 00")) in rig.frames(0x081))
            assert await until(lambda: abs(rig.mock.rpm(1)) < 1 and abs(rig.mock.rpm(2)) < 1)

    run(body())


def test_frames_are_reported_for_recording():
    async def body():
        async with Rig("zlac8015d") as rig:
            seen = []
            rig.ctl = rig.controller(on_frame=lambda d, m, t: seen.append((d, m.arbitration_id)))
            await rig.start(run=False)
            want = {("tx", 0x000), ("tx", 0x601), ("rx", 0x581), ("rx", 0x701), ("rx", 0x181)}
            assert await until(lambda: want <= set(seen)), set(seen)  # the first TPDO may follow the bring-up

    run(body())


def test_a_stalled_supervisor_does_not_blame_the_drives_for_its_own_pause():
    # The controller on a clock that only the test moves: every heartbeat is stamped T0, and
    # supervise(now) is called at chosen times. After a gap of more than half the heartbeat
    # timeout (this process was stalled), the drives get one heartbeat period for the frames
    # queued during the stall before they are judged; a drive that stays silent is then lost.
    async def body():
        async with Rig("zlac8015d") as rig:
            clock = ManualClock()
            rig.ctl = rig.controller(clock=clock, on_event=rig.events.append)
            await rig.start(run=False)
            t0 = clock()  # heartbeat timeout 0.25 s: the rig's 100 ms heartbeat x 2.5
            rig.ctl.supervise(t0 + 0.02)
            rig.ctl.supervise(t0 + 0.40)  # 380 ms since the last step: a stall, not a silent drive
            assert rig.ctl.fault is None
            rig.ctl.supervise(t0 + 0.45)  # still within one heartbeat period of the stall
            assert rig.ctl.fault is None
            rig.ctl.supervise(t0 + 0.51)  # on time again, still no newer heartbeat: lost
            assert rig.ctl.fault is not None and rig.ctl.fault.kind is FaultKind.HEARTBEAT_LOST
        async with Rig("zlac8015d") as rig:
            clock = ManualClock()
            rig.ctl = rig.controller(clock=clock, on_event=rig.events.append)
            await rig.start(run=False)
            t0 = clock()
            timeout = rig.ctl.settings.heartbeat_timeout
            k = 1
            while rig.ctl.fault is None:  # steps on time: judged at the first step past the timeout
                rig.ctl.supervise(t0 + 0.02 * k)
                k += 1
            assert 0.02 * (k - 1) == pytest.approx(timeout + 0.01)
            assert rig.ctl.fault.kind is FaultKind.HEARTBEAT_LOST

    run(body())
