"""The live runtime (RuntimeApp, the `agv run` code path) against the mock LMS111 over TCP and
the mock drive on a virtual CAN bus: safety triggers stop the wheels at the first tick that can
see them, Zenoh state and commands, sd_notify, and the MCAP log."""

from __future__ import annotations

import asyncio
import json
import os
import socket
import tempfile

import pytest
import zenoh

from agv_runtime.control.safety import StopReason
from agv_runtime.devtools.loopback import zenoh_loopback_client as client_session
from agv_runtime.devtools.mock_lidar import room_profile
from agv_runtime.runtime.core import EStop, GoalRequest
from tests.runtime_rig import AppRig, drain, wait_for

GOAL = ["mission.goal=[14.0, 8.0]"]


def left_target(rig) -> int:
    return rig.drive.node(rig.cfg.drives.left_node_id).get(0x60FF, 0)


async def _drive_then(rig, inject, sees, reason: StopReason, turn_ok: bool = False):
    """The robot drives; ``inject()``; the first tick for which ``sees(report)`` holds already
    commands v = 0 (omega too unless ``turn_ok``) with ``reason``, and the drive gets zero."""
    assert await rig.driving(), "the robot never started driving"
    assert await wait_for(lambda: left_target(rig) != 0), "the drive never got a non-zero target"
    inject()
    first = await rig.until(sees)
    assert first is not None, "the runtime never saw the trigger"
    out = first.output
    assert out.command.v == 0.0, (out.command, out.safety.reason_names())
    if not turn_ok:
        assert out.command.omega == 0.0 and out.wheels == (0.0, 0.0)
    assert reason in out.safety.reasons
    if not turn_ok:
        assert await wait_for(lambda: left_target(rig) == 0), "the drive still has a non-zero target"
    return first


def test_stale_scan_stops_the_wheels(tmp_path):
    async def body():
        async with AppRig(tmp_path, *GOAL) as rig:
            def inject():
                rig.lidar.faults.stall_stream = True

            limit = rig.cfg.safety.stale_scan_periods / rig.cfg.lidar.frequency
            await _drive_then(rig, inject, lambda r: r.scan_age is not None and r.scan_age > limit, StopReason.STALE_SCAN)
            rig.lidar.faults.stall_stream = False
            assert await rig.driving(), "driving resumes once scans are fresh again"
    asyncio.run(body())


def test_drive_fault_stops_and_recovers(tmp_path):
    async def body():
        async with AppRig(tmp_path, *GOAL) as rig:
            await _drive_then(rig, lambda: rig.drive.inject_fault(node=rig.cfg.drives.right_node_id),
                              lambda r: r.inputs.drive_fault, StopReason.DRIVE_FAULT)
            assert await rig.driving(), "the drive is re-initialised and driving resumes"
            assert rig.app.drives.healthy
    asyncio.run(body())


def test_lidar_link_lost_stops_and_reconnects(tmp_path):
    async def body():
        async with AppRig(tmp_path, *GOAL, "lidar.backoff_initial=0.2") as rig:
            await _drive_then(rig, rig.lidar.drop_connections, lambda r: not r.inputs.lidar_connected,
                              StopReason.LIDAR_LINK_LOST)
            assert await rig.driving(), "the client reconnects and driving resumes"
            assert rig.app.lidar.stats.connections >= 2
    asyncio.run(body())


def test_obstacle_ahead_stops_forward_motion(tmp_path):
    async def body():
        async with AppRig(tmp_path, *GOAL) as rig:
            near = room_profile(left=2.0, right=2.0, front=0.33, back=1.5)  # gap 0.08 m < stop_distance

            def inject():
                rig.lidar.source = near
                rig.switched_at = rig.app.clock()

            await _drive_then(rig, inject, lambda r: r.inputs.scan is not None and r.inputs.scan.stamp > rig.switched_at,
                              StopReason.OBSTACLE, turn_ok=True)
    asyncio.run(body())


def test_estop_over_zenoh_holds_until_release(tmp_path):
    async def body():
        async with AppRig(tmp_path, *GOAL, "telemetry.accept_commands=true") as rig:
            client = client_session(rig.zenoh_port)
            try:
                states = client.declare_subscriber("agv/t1/state", zenoh.handlers.FifoChannel(512))
                assert await wait_for(lambda: drain(states)), "no state messages"
                key = "agv/t1/cmd/stop"
                first = await _drive_then(rig, lambda: client.put(key, json.dumps({"reason": "test"})),
                                          lambda r: any(isinstance(c, EStop) for c in r.inputs.commands),
                                          StopReason.ESTOP)
                assert first.output.safety.estop_latched
                n = len(rig.reports)
                assert await wait_for(lambda: len(rig.reports) >= n + 20)  # a second of ticks at 20 Hz
                assert all(r.output.command.v == 0.0 for r in rig.reports[n:]), "e-stop is latched"
                client.put("agv/t1/cmd/release", b"{}")
                assert await rig.driving(), "driving resumes after release"
            finally:
                client.close()
    asyncio.run(body())


def test_zenoh_state_goal_and_refusal(tmp_path):
    async def run(accept: bool):
        async with AppRig(tmp_path / str(accept), f"telemetry.accept_commands={str(accept).lower()}") as rig:
            client = client_session(rig.zenoh_port)
            try:
                states = client.declare_subscriber("agv/t1/state", zenoh.handlers.FifoChannel(512))
                rejected = client.declare_subscriber("agv/t1/cmd/rejected", zenoh.handlers.FifoChannel(16))
                got = await wait_for(lambda: drain(states))
                assert got, "a Zenoh subscriber sees state messages"
                s = got[-1]
                for k in ("robot_id", "stamp", "pose", "velocity", "mode", "health", "subgoal", "goal", "confidence",
                          "planner_status", "loop", "tracks", "fields"):
                    assert k in s
                assert s["robot_id"] == "t1" and "compute_ms" in s["loop"] and isinstance(s["tracks"], list)
                # The safety fields' reading (issue 12): standing still, the creep range.
                assert s["fields"]["range_index"] == 0 and s["fields"]["protective_violated"] is False
                await rig.until(lambda r: r.output.pose is not None)
                client.put("agv/t1/cmd/goal", json.dumps({"x": 14.0, "y": 8.0}))
                if accept:
                    rep = await rig.until(lambda r: any(isinstance(c, GoalRequest) for c in r.inputs.commands))
                    assert rep is not None and rep.output.plan_job is not None
                    assert await rig.driving(), "the goal from Zenoh is driven to"
                    # The state of a tick is published just after it (the observer may see the
                    # tick first): wait for a driving state that shows the robot under way.
                    seen: list = []

                    def moving():
                        seen.extend(x for x in drain(states) if x["mode"] == "driving")
                        return [x for x in seen if x["pose"]["x"] > 2.0]

                    st = await wait_for(moving)
                    assert seen and seen[-1]["goal"] == {"x": 14.0, "y": 8.0, "theta": None}
                    assert st, f"no driving state with pose x > 2.0 (last: {seen[-1]['pose'] if seen else None})"
                    paths = rig.app.telemetry.published  # the path went out too
                    assert paths > 0
                else:
                    rej = await wait_for(lambda: drain(rejected))
                    assert rej and "accept_commands is false" in rej[0]["reason"]
                    n = len(rig.reports)
                    assert await wait_for(lambda: len(rig.reports) >= n + 10)  # ticks after the refusal
                    assert not any(isinstance(c, GoalRequest) for r in rig.reports for c in r.inputs.commands)
                    assert all(r.output.command.v == 0.0 for r in rig.reports)
                replies = list(client.get("agv/t1/info", timeout=2.0))
                info = json.loads(replies[0].ok.payload.to_string())
                assert info["robot_id"] == "t1" and info["map_id"] and info["config"]["control_period"] == 0.05
            finally:
                client.close()

    asyncio.run(run(False))
    asyncio.run(run(True))


def test_sd_notify_ready_watchdog_status_stopping(tmp_path):
    sock_path = os.path.join(tempfile.mkdtemp(dir="/tmp"), "notify.sock")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(sock_path)
    srv.setblocking(False)
    msgs: list[str] = []

    def pump():
        while True:
            try:
                msgs.append(srv.recv(4096).decode())
            except BlockingIOError:
                return

    async def body():
        env = {"NOTIFY_SOCKET": sock_path, "WATCHDOG_USEC": "400000"}
        async with AppRig(tmp_path, env=env):
            assert await wait_for(lambda: (pump(), sum(m == "WATCHDOG=1" for m in msgs) >= 3)[1])
        pump()

    try:
        asyncio.run(body())
    finally:
        srv.close()
    ready = [m for m in msgs if "READY=1" in m]
    assert len(ready) == 1 and "STATUS=running" in ready[0]
    assert msgs.index(ready[0]) < next(k for k, m in enumerate(msgs) if m == "WATCHDOG=1"), "READY before WATCHDOG"
    assert sum(m == "WATCHDOG=1" for m in msgs) >= 3
    assert any(m.startswith("STATUS=starting") for m in msgs)
    assert "STOPPING=1" in msgs[-1].splitlines()[0]


@pytest.mark.parametrize("freeze", [True, False])
def test_start_up_heap_is_frozen_out_of_the_collector_while_running(tmp_path, freeze):
    import gc

    async def body():
        assert gc.get_freeze_count() == 0
        async with AppRig(tmp_path, f"control.gc_freeze={str(freeze).lower()}") as rig:
            assert await rig.until(lambda r: r.index >= 2), "the loop never ticked"
            frozen = gc.get_freeze_count()
            if freeze:
                # Everything alive after start-up (tens of thousands of objects: modules, the
                # planner, the map, Zenoh) is out of the collector's reach while the loop runs.
                assert frozen > 10_000
            else:
                assert frozen == 0
        assert gc.get_freeze_count() == 0, "shutdown hands the objects back to the collector"
    asyncio.run(body())
