"""The pieces behind the fault reactions (issue 15 §3), one at a time: the refusal throttle,
the event-line throttle, the wall-clock watch (deterministic clocks), the mock drive's reboot
and the mock LMS111's power cycle, and the controller's reaction to both reboot kinds."""

from __future__ import annotations

import asyncio
import logging

import pytest

from agv_runtime.devtools.mock_lidar import MockLms111
from agv_runtime.drivers.cia402 import EventKind, FaultKind
from agv_runtime.drivers.cia402 import controller as controller_mod
from agv_runtime.drivers.cia402.state_machine import State402
from agv_runtime.runtime.control_loop import EventLog
from agv_runtime.runtime.wall_clock import WallClockWatch
from agv_runtime.telemetry.refusals import RefusalThrottle
from tests.drive_rig import Rig, until
from tests.test_mock_lidar import Raw


class Clock:
    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def _messages(caplog, name: str) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == name]


# ------------------------------------------------------------------ throttles, wall clock
def test_refusal_throttle_shows_a_burst_then_one_summary(caplog):
    lg = logging.getLogger("test.refusals")
    caplog.set_level(logging.INFO, logger="test.refusals")
    th = RefusalThrottle(lg, window=10.0, burst=3)
    shown = [th.note("goal", f"reason {k}", 1.0 + 0.001 * k) for k in range(1000)]
    assert shown[:3] == [True] * 3 and not any(shown[3:])
    assert th.note("stop", "queue full", 2.0), "each command name has its own window"
    th.flush(5.0)  # window not over: nothing yet
    assert len(_messages(caplog, "test.refusals")) == 4
    th.flush(11.5)
    lines = _messages(caplog, "test.refusals")
    assert lines[-1].startswith("refused 997 more goal command(s) in the last 10.5 s (last reason: reason 999)")
    assert th.suppressed_total == 997
    assert th.note("goal", "again", 12.0), "a new window shows again"
    th.flush(12.0, force=True)
    assert len(_messages(caplog, "test.refusals")) == 6  # no empty summary


def test_event_log_holds_back_repeats():
    records: list[str] = []

    class Sink(logging.Handler):
        def emit(self, record):
            records.append(record.getMessage())

    lg = logging.getLogger("test.events")
    lg.propagate = False
    lg.addHandler(Sink())
    lg.setLevel(logging.INFO)
    clock = Clock(0.0)
    ev = EventLog(lg, clock, window=5.0, kept=4)
    for k in range(200):
        clock.t = 0.01 * k
        ev.info("e-stop: flood")
    assert records == ["e-stop: flood"] and ev.held_back == 199
    clock.t = 6.0
    ev.info("e-stop: flood")
    assert records[-1] == "e-stop: flood (and 199 more like it in the last 6 s)"
    for k in range(10):  # distinct lines are all logged; only `kept` are remembered
        ev.info(f"plan {k} installed (goal)")
    assert len(records) == 12 and len(ev._seen) == 4


def test_wall_clock_watch_logs_a_step_not_jitter(caplog):
    caplog.set_level(logging.WARNING, logger="agv.runtime")
    mono, wall = Clock(10.0), Clock(1.7e9)
    watch = WallClockWatch(mono, wall, threshold=1.0)
    first = watch.check()
    assert first == {"steps": 0, "last_step_s": None, "total_step_s": 0.0}
    for k in range(50):  # NTP slewing, a late read: below the threshold
        mono.t += 0.08
        wall.t += 0.08 + (0.02 if k % 2 else -0.02)
        assert watch.check() is first
    mono.t += 0.08
    wall.t += 0.08 + 300.0
    fig = watch.check()
    assert fig == {"steps": 1, "last_step_s": 300.0, "total_step_s": 300.0}
    mono.t += 0.08
    wall.t += 0.08 - 120.0
    fig = watch.check()
    assert fig["steps"] == 2 and fig["last_step_s"] == -120.0 and fig["total_step_s"] == 180.0
    lines = _messages(caplog, "agv.runtime")
    assert len(lines) == 2 and lines[0].startswith("wall clock stepped by +300.000 s")
    assert lines[1].startswith("wall clock stepped by -120.000 s")


# ------------------------------------------------------------------ the mock drive's reboot
def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 30))


# 4 s of silence: longer than one recovery attempt (an SDO read and its retry at the rig's 1 s
# SDO timeout), so the heartbeat-lost case sees a failed attempt before the drive is back.
@pytest.mark.parametrize("boot_time, kind", [(0.05, FaultKind.REBOOTED), (4.0, FaultKind.HEARTBEAT_LOST)])
def test_drive_reboot_is_detected_and_reinitialised_only_after_boot(boot_time, kind):
    async def body():
        async with Rig("cia402") as rig:
            await rig.start()
            rig.ctl.command_wheels(5.0, 5.0)
            assert await until(lambda: abs(rig.mock.rpm(2)) > 20, 2.0)
            boots = rig.mock.node(2).boots
            rig.mock.reboot(2, boot_time=boot_time)
            assert rig.mock.node(2).silent and rig.mock.state(2) is State402.NOT_READY_TO_SWITCH_ON
            assert await until(lambda: rig.ctl.fault is not None, 2.0)
            assert rig.ctl.fault.kind is kind and rig.ctl.fault.node_id == 2
            assert not rig.ctl.command_wheels(5.0, 5.0), "commands accepted while a drive is down"
            assert await until(lambda: rig.mock.node(2).boots == boots + 1, boot_time + 5.0)
            # A real drive's boot: Pre-operational, factory 0x1017, boot-up frame 0x702 00 sent.
            assert (0x702, b"\x00") in rig.frames(0x702)
            assert await until(lambda: rig.ctl.healthy, 10.0), "not re-initialised"
            assert rig.mock.state(2) is State402.OPERATION_ENABLED and rig.mock.node(2).get(0x1017) == 100
            # Never the old target: both wheels wait for a new command.
            assert not any(rig.ctl._target.values())
            if kind is FaultKind.HEARTBEAT_LOST:  # it was silent longer than one recovery attempt
                assert rig.kinds(EventKind.RECOVERY_FAILED)
    run(body())


def test_repeated_recovery_failures_are_logged_once_per_period(caplog, monkeypatch):
    caplog.set_level(logging.INFO, logger=controller_mod.__name__)
    monkeypatch.setattr(controller_mod, "RECOVERY_LOG_PERIOD", 30.0)

    async def body():
        async with Rig("zlac8015d", flaky=True) as rig:
            await rig.start()
            rig.bus.failing = True  # bus-off without restart-ms: every send fails
            rig.ctl.command_wheels(1.0, 1.0)
            assert await until(lambda: len(rig.kinds(EventKind.RECOVERY_FAILED)) >= 5, 5.0)
            failed = [m for m in _messages(caplog, controller_mod.__name__) if m.startswith("recovery failed")]
            assert len(failed) == 1, failed
            rig.bus.failing = False
            assert await until(lambda: rig.ctl.healthy, 3.0)
    run(body())
    assert any(m.startswith("drives recovered after") and "failed attempt(s)" in m
               for m in _messages(caplog, controller_mod.__name__))


# ------------------------------------------------------------------ the mock LMS111's power cycle
def test_mock_lms111_restart_refuses_then_initialises_then_streams():
    async def body():
        async with MockLms111("127.0.0.1", 0, "cola-a", 50.0, 0.5) as m:
            raw = await Raw("cola-a").open(m.port)
            assert (await raw.call("sRN", "STlms")).params.startswith(b"7 ")
            task = m.restart(offline=0.5, not_ready=0.6)
            data = await asyncio.wait_for(raw.reader.read(65536), 2.0)
            assert data == b"", "the link did not drop"
            await asyncio.sleep(0.1)
            with pytest.raises(OSError):
                await asyncio.open_connection("127.0.0.1", m.port)
            await asyncio.wait_for(task, 3.0)
            raw = await Raw("cola-a").open(m.port)  # same port again
            assert (await raw.call("sRN", "STlms")).params.startswith(b"1 "), "not initialising"
            assert m.stats.not_ready_answers == 1 and m.stats.restarts == 1
            await asyncio.sleep(0.7)
            assert (await raw.call("sRN", "STlms")).params.startswith(b"7 ")
            raw.close()
    asyncio.run(asyncio.wait_for(body(), 20))
