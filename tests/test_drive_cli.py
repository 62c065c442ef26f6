"""`agv drive-jog` (in-process against the mock on a virtual bus) and its failure lines."""

import json
import threading
import time
import uuid

import can
import pytest

from agv_runtime.cli import main
from agv_runtime.config import load_config
from agv_runtime.devtools.mock_drive import MockDrive

FAST = ["--set", "drives.heartbeat_ms=100", "--set", "drives.sdo_timeout=1.0", "--set", "drives.startup_timeout=3.0"]


def _with_mock(profile, argv, inject=None):
    """Run drive-jog against a mock; ``inject(mock)`` once the jog is under way (the wheels
    turn), so a fault lands in the jog and never in the bring-up, however slow the machine."""
    channel = f"cli-{uuid.uuid4().hex[:8]}"
    cfg = load_config(None, [f"drives.profile={profile}"])
    bus = can.Bus(interface="virtual", channel=channel)
    mock = MockDrive.from_config(bus, cfg.drives).start()
    done = threading.Event()

    def when_jogging():
        end = time.monotonic() + 30.0
        while not done.is_set() and time.monotonic() < end:
            if abs(mock.rpm(axis=0)) > 5:
                inject(mock)
                return
            time.sleep(0.005)

    watcher = threading.Thread(target=when_jogging, daemon=True) if inject else None
    if watcher:
        watcher.start()
    try:
        return main(["drive-jog", "--set", f"can.channel={channel}", "--set", f"drives.profile={profile}", *FAST, *argv]), mock
    finally:
        done.set()
        if watcher:
            watcher.join(5.0)
        mock.stop()
        bus.shutdown()


def test_drive_jog_json_lines_then_stop_and_disable(capsys):
    rc, mock = _with_mock("cia402", ["--left", "30", "--right", "-30", "--seconds", "0.6", "--json"])
    assert rc == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) >= 2
    assert all(set(r) == {"t", "left_rpm", "right_rpm", "left_pos", "right_pos", "state"} for r in rows)
    ts = [r["t"] for r in rows]
    # One line per 100 ms on schedule, never early (at 0, 0.1, ..., 0.5 s; a stall of this
    # process delays lines, it cannot add any), then the line at the end.
    assert all(t >= 0.1 * k - 1e-6 for k, t in enumerate(ts[:-1])) and ts == sorted(ts)
    assert 1 <= len(ts) - 1 <= 6 and ts[-1] >= 0.6
    last = rows[-1]
    assert last["left_rpm"] == pytest.approx(30, abs=1.5)  # + = forward
    assert last["right_rpm"] == pytest.approx(-30, abs=1.5)  # turning in place to the right
    assert last["left_pos"] > 0 > last["right_pos"]
    assert mock.state(1).value == "SWITCH ON DISABLED" and mock.state(2).value == "SWITCH ON DISABLED"
    # The right motor is mirrored (right_polarity -1): wheel -30 rpm forward-sense = motor +30 rpm.
    assert mock.node(2).get(0x6064) > 0 and mock.node(1).get(0x6064) > 0


def test_drive_jog_text_output_zlac(capsys):
    import logging

    drivers = logging.getLogger("agv_runtime.drivers.cia402")
    before = (drivers.level, logging.getLogger("canopen").level)
    rc, _ = _with_mock("zlac8015d", ["--left", "20", "--right", "20", "--seconds", "0.3"])
    assert rc == 0
    # The command silences the library logs while it runs and puts their levels back.
    assert (drivers.level, logging.getLogger("canopen").level) == before
    out = capsys.readouterr().out
    assert "left" in out and "rpm" in out and "enabled" in out


def test_drive_jog_no_drive_is_one_line_exit_2(capsys):
    rc = main(["drive-jog", "--set", f"can.channel=nobody-{uuid.uuid4().hex[:6]}", *FAST,
               "--left", "10", "--right", "10", "--seconds", "1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert err.startswith("agv drive-jog: drive node 1 does not answer")


def test_drive_jog_fault_while_running_exit_2(capsys):
    rc, mock = _with_mock("zlac8015d", ["--left", "20", "--right", "20", "--seconds", "3", "--json"],
                          inject=lambda m: m.inject_emcy(0x4310, 0x09))
    captured = capsys.readouterr()
    assert rc == 2
    assert captured.err.strip().splitlines() == [captured.err.strip()]
    assert "drive fault" in captured.err and "EMCY 0x4310" in captured.err
    assert mock.state() in (mock.state().FAULT, mock.state().SWITCH_ON_DISABLED)


def test_drive_jog_rejects_speeds_over_the_limit(capsys):
    rc = main(["drive-jog", "--left", "5000", "--right", "0", "--seconds", "1"])
    assert rc == 2 and "exceeds the wheel limit" in capsys.readouterr().err
