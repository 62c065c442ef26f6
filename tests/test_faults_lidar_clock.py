"""Faults a robot meets in a week (issue 15 §3), continued: the LMS111 power-cycles (link
drops, the port refuses, STlms answers "initialisation", then it streams) and the wall clock
steps by minutes (NTP). The live RuntimeApp against the mock LMS111 over TCP and the mock
drive; observable reactions asserted, with generous deadlines (the machine is shared)."""

from __future__ import annotations

import asyncio
import json
import time

from agv_runtime.cli import main
from agv_runtime.control.safety import StopReason
from tests.faults_rig import GOAL, log_lines, moving, topic
from tests.runtime_rig import AppRig, wait_for

# What a timeout on the wall clock would trip (the drives' command, heartbeat and SDO timeouts,
# the LiDAR's stream timeout). Stale scan/odometry are left out: a loaded machine can cause them.
DEVICE_FAULTS = {StopReason.DRIVE_FAULT, StopReason.LIDAR_LINK_LOST}


def test_lms111_restart_reconnects_and_scans_again_without_a_service_restart(tmp_path):
    async def body():
        async with AppRig(tmp_path, *GOAL, "lidar.backoff_initial=0.2", "lidar.backoff_max=0.5",
                          "lidar.status_poll_interval=0.2") as rig:
            assert await rig.driving(), "the robot never started driving"
            client = rig.app.lidar
            connections = client.stats.connections
            app_task = rig.task
            rig.lidar.restart(offline=1.5, not_ready=2.5)
            first = await rig.until(lambda r: not r.inputs.lidar_connected, 10.0)
            assert first is not None, "the link loss was never seen"
            assert first.output.wheels == (0.0, 0.0) and StopReason.LIDAR_LINK_LOST in first.output.safety.reasons
            assert await wait_for(lambda: rig.lidar.stats.restarts == 1, 10.0), "the mock never powered on again"
            assert await wait_for(lambda: client.stats.connections > connections, 30.0), "never reconnected"
            # It connected while the device was still initialising, and waited for STlms 7.
            assert rig.lidar.stats.not_ready_answers >= 1
            assert await rig.driving(20.0), "driving never resumed"
            assert not app_task.done() and rig.app.lidar is client, "the service (or its client) was restarted"
            seq = rig.app._devices.lidar.seq
            assert await wait_for(lambda: rig.app._devices.lidar.seq > seq + 5, 10.0), "no new scans"
            # No motion while the scans were missing.
            for r in rig.reports:
                if not r.inputs.lidar_connected:
                    assert not moving(r), r.index
        lines = log_lines(tmp_path)
        assert any(m.startswith("LiDAR") and "cannot reach" in m for m in lines), lines[-20:]
        assert sum(m.startswith("LiDAR: streaming") for m in lines) >= 2
    asyncio.run(body())


def test_wall_clock_steps_do_not_disturb_ticks_timeouts_or_replay(tmp_path, monkeypatch):
    async def body():
        async with AppRig(tmp_path, *GOAL, "telemetry.enabled=false") as rig:
            assert await rig.driving(), "the robot never started driving"
            real = time.time
            period = rig.cfg.control.period
            for step in (+300.0, -300.0):  # NTP forward by five minutes, then back
                mark = len(rig.reports)
                t0 = time.monotonic()
                offset = step if step > 0 else 0.0
                monkeypatch.setattr(time, "time", lambda o=offset: real() + o)
                # The loop goes on at its period on the monotonic clock: ~2 s of ticks.
                assert await wait_for(lambda t0=t0: time.monotonic() - t0 >= 2.0, 10.0)
                ticks = rig.reports[mark:]
                span = ticks[-1].inputs.now - ticks[0].inputs.now
                assert len(ticks) >= 0.5 * span / period and span >= 1.5, (len(ticks), span)
                gaps = [b.inputs.now - a.inputs.now for a, b in zip(ticks, ticks[1:])]
                assert max(gaps) < 2.0, "a tick waited on the wall clock"
                # No timeout fired: drives, odometry and scans stay fresh, the robot drives.
                for r in ticks:
                    assert not (r.output.safety.reasons & DEVICE_FAULTS), (r.index, r.output.safety.reason_names())
                assert await rig.driving(10.0), "the robot stopped driving after the step"
                assert rig.app.drives.healthy and rig.app.lidar.stats.connections == 1
            monkeypatch.setattr(time, "time", real)
        lines = log_lines(tmp_path)
        steps = [m for m in lines if m.startswith("wall clock stepped by")]
        assert len(steps) == 2 and steps[0].startswith("wall clock stepped by +300.") and "-300." in steps[1], steps
        wall = [h["wall_clock"] for h in topic(tmp_path, "/health") if h.get("wall_clock")]
        assert wall[0]["steps"] == 0 and wall[-1]["steps"] == 2 and abs(wall[-1]["total_step_s"]) < 1.0
        assert any(w["steps"] == 1 and abs(w["last_step_s"] - 300.0) < 1.0 for w in wall)
        # Log times keep the start-up mapping: they never jump with the wall clock.
        stamps = [(h["timestamp"]["sec"] + h["timestamp"]["nsec"] * 1e-9, h["stamp"]) for h in topic(tmp_path, "/health")]
        offsets = [t - s for t, s in stamps]
        assert max(offsets) - min(offsets) < 1e-3
        return sorted(tmp_path.glob("*.mcap"))

    files = asyncio.run(body())
    # Replay reproduces every command bit for bit across both steps.
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(["replay", *map(str, files), "--json", "--no-progress"])
    summary = json.loads(out.getvalue())
    assert rc == 0 and summary["ticks_differing"] == 0 and summary["commands_differing"] == 0, summary
    assert summary["replayed"] > 50
