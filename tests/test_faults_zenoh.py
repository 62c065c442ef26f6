"""Faults of the Zenoh side (issue 15 §3): a command flood from one peer, and the router the
robot connects to restarting. The live RuntimeApp with the mock devices; Zenoh only on
tcp/127.0.0.1 with scouting off; the flooding peer and the router are separate processes (a
flood from this process would compete for our GIL, which is not what a robot meets)."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from agv_runtime.devtools.loopback import free_port, wait_port, zenoh_loopback_client
from agv_runtime.runtime.core import EStop
from tests.faults_rig import GOAL, log_lines, moving
from tests.runtime_rig import AppRig, drain, wait_for

_SESSION = """
import json, sys, time, zenoh
def session(mode, listen, connect):
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("connect/endpoints", json.dumps(connect))
    return zenoh.open(c)
"""

# One peer: goals (valid and outside the map) and e-stops, as fast as it can, bounded in count
# and time; prints how many it sent.
_FLOOD = _SESSION + """
port, seconds, limit = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
s = session("peer", [], [f"tcp/127.0.0.1:{port}"])
time.sleep(0.5)
good, bad, stop = (json.dumps({"x": 14.0, "y": 8.0}), json.dumps({"x": 900.0, "y": 8.0}),
                   json.dumps({"reason": "flood"}))
n, end = 0, time.monotonic() + seconds
while n < limit and time.monotonic() < end:
    s.put("agv/t1/cmd/goal", good)
    s.put("agv/t1/cmd/goal", bad)
    s.put("agv/t1/cmd/stop", stop)
    n += 3
    if n % 300 == 0:
        time.sleep(0.05)  # ~ several thousand a second, not a busy loop of one core
print(n, flush=True)
s.close()
"""

# A peer of the robot (a monitor, a fleet bridge): connects, sees state and the token, says so.
_PEER = _SESSION + """
port = int(sys.argv[1])
s = session("peer", [], [f"tcp/127.0.0.1:{port}"])
sub = s.declare_subscriber("agv/t1/state", zenoh.handlers.FifoChannel(256))
n, end = 0, time.monotonic() + 30.0
while n < 5 and time.monotonic() < end:
    n += sub.recv() is not None
alive = any(r.ok is not None for r in s.liveliness().get("agv/t1/alive", timeout=2.0))
print("ok" if n >= 5 and alive else f"missing {n} {alive}", flush=True)
sys.stdin.read()
"""

_ROUTER = _SESSION + """
s = session("router", [f"tcp/127.0.0.1:{int(sys.argv[1])}"], [])
print("up", flush=True)
sys.stdin.read()
"""


def close_session(session: zenoh.Session) -> None:
    """Close a test's own Zenoh session; on a starved machine the close can time out, which
    says nothing about the robot (and must not hide the assertion that failed before it)."""
    try:
        session.close()
    except zenoh.ZError as e:
        print(f"test session close: {e}")


@pytest.mark.timeout(300)  # its deadlines are for a starved machine; quiet it takes ~15 s
def test_command_flood_keeps_the_period_bounds_the_queues_and_the_log(tmp_path):
    async def body():
        async with AppRig(tmp_path, *GOAL, "telemetry.accept_commands=true") as rig:
            assert await rig.driving(), "the robot never started driving"
            tel = rig.app.telemetry
            qmax = rig.cfg.telemetry.command_queue_size
            period = rig.cfg.control.period
            worker = rig.app._loop._executor._work_queue  # the planning thread's backlog
            watcher = zenoh_loopback_client(rig.zenoh_port)
            states = watcher.declare_subscriber("agv/t1/state", zenoh.handlers.FifoChannel(4096))
            assert await wait_for(lambda: drain(states), 5.0), "no state before the flood"
            # What this machine's load alone costs the loop: the overruns of ticks just before
            # the flood, against which the flood's are judged (a shared machine can be starved
            # with no flood at all).
            calm = len(rig.reports)
            assert await wait_for(lambda: len(rig.reports) >= calm + 25, 30.0), "the loop stalled before the flood"
            before = rig.reports[calm:]
            calm_overruns = sum(r.timing.overrun for r in before) / len(before)
            calm_skipped = sum(r.timing.skipped for r in before) / len(before)
            threads = threading.active_count()
            flood = await asyncio.create_subprocess_exec(
                sys.executable, "-c", _FLOOD, str(rig.zenoh_port), "3.0", "12000",
                stdout=asyncio.subprocess.PIPE)
            mark = len(rig.reports)
            queued, in_flight, backlog = [], [], []
            while flood.returncode is None:
                queued.append(tel.commands.qsize())
                in_flight.append(tel.commands_in_flight)
                backlog.append(worker.qsize())
                try:
                    await asyncio.wait_for(flood.wait(), 0.02)
                except TimeoutError:
                    pass
            sent = int((await flood.stdout.read()).decode().strip() or 0)
            assert sent >= 3000, f"the flood sent only {sent} commands"
            ticks = rig.reports[mark:]
            # The state kept flowing to a watcher (replies did not crowd it out of the outbox).
            seen = len(drain(states))
            close_session(watcher)
            assert seen >= 0.5 * len(ticks), (seen, len(ticks))
            assert threading.active_count() <= threads + 1, "threads grew with the flood"
            span = ticks[-1].inputs.now - ticks[0].inputs.now
            # The loop kept its period (load-tolerant: most ticks happened, none waited long).
            assert len(ticks) >= 0.6 * span / period, (len(ticks), span)
            assert max(b.inputs.now - a.inputs.now for a, b in zip(ticks, ticks[1:])) < 2.0
            # The loop's own figures: the flood adds few overruns, and no deadline skipped in bulk,
            # to what the same loop had just before it.
            overruns = sum(r.timing.overrun for r in ticks)
            skipped = sum(r.timing.skipped for r in ticks)
            assert overruns <= (calm_overruns + 0.3) * len(ticks), (overruns, len(ticks), calm_overruns)
            assert skipped <= (calm_skipped + 0.3) * len(ticks), (skipped, len(ticks), calm_skipped)
            # Bounds held: the queue, the hand-over to the loop, a tick's commands, the planner.
            assert max(queued) <= qmax and max(in_flight) <= qmax
            assert max(len(r.inputs.commands) for r in ticks) <= qmax
            assert max(backlog) <= 1, "plan jobs piled up on the planning thread"
            assert any(isinstance(c, EStop) for r in ticks for c in r.inputs.commands), "no e-stop got through"
            assert tel.rejected >= sent // 3, (tel.rejected, sent)  # at least every goal outside the map
            assert all(not moving(r) for r in ticks[len(ticks) // 2:]), "e-stops in the flood must hold the robot"
            # The peer is done: a release and the robot drives again (to the flood's valid goal).
            client = zenoh_loopback_client(rig.zenoh_port)
            try:
                states = client.declare_subscriber("agv/t1/state", zenoh.handlers.FifoChannel(64))
                assert await wait_for(lambda: drain(states), 5.0), "no state after the flood"
                await asyncio.sleep(0.2)
                client.put("agv/t1/cmd/release", b"{}")
                # Generous: on a starved machine the flood can have cost the drives their
                # heartbeat (EMCY 0x8130), so they recover before the wheels may turn.
                assert await rig.driving(30.0), "driving never resumed after the flood"
            finally:
                close_session(client)
            diag = rig.app.diagnostics()
            assert diag["telemetry"]["refusals_held_back"] > 0 and diag["telemetry"]["answers_held_back"] > 0
            assert rig.app.recorder.dropped == 0, "the recorder dropped messages under the flood"
            print("flood figures:", json.dumps({  # shown with -s: what the README quotes
                "sent": sent, "span_s": round(span, 2), "ticks": len(ticks), "expected_ticks": round(span / period),
                "overruns": overruns, "calm_overrun_share": round(calm_overruns, 3),
                "max_queued": max(queued), "max_in_flight": max(in_flight),
                "max_plan_backlog": max(backlog), "states_seen": seen, **diag["telemetry"]}))
            return sent
    sent = asyncio.run(body())
    lines = log_lines(tmp_path)
    refused = [m for m in lines if m.startswith("refused goal command")]
    assert 1 <= len(refused) <= 10, f"{len(refused)} refusal lines for {sent} commands"
    assert any(m.startswith("refused") and "more goal command(s)" in m for m in lines)
    assert len([m for m in lines if m.startswith("e-stop")]) <= 5


def _client(port: int) -> zenoh.Session:
    """A Zenoh client of the router on 127.0.0.1:``port`` (a monitor, a fleet manager)."""
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    return zenoh.open(c)


def test_router_restart_telemetry_and_liveliness_return_by_themselves(tmp_path):
    router_port = free_port()

    def router() -> subprocess.Popen:
        p = subprocess.Popen([sys.executable, "-c", _ROUTER, str(router_port)], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE)
        assert wait_port(router_port, 15.0), "the router did not come up"
        return p

    async def body(proc):
        async with AppRig(tmp_path, *GOAL, "telemetry.zenoh.listen=[]",
                          f"telemetry.zenoh.connect=[tcp/127.0.0.1:{router_port}]") as rig:
            monitor = _client(router_port)
            try:
                states = monitor.declare_subscriber("agv/t1/state", zenoh.handlers.FifoChannel(2048))
                assert await wait_for(lambda: drain(states), 10.0), "no state through the router"

                def alive() -> bool:
                    return any(r.ok is not None for r in monitor.liveliness().get("agv/t1/alive", timeout=0.5))

                assert await asyncio.to_thread(alive), "no liveliness token through the router"
                ticks = rig.app.tick_index
                proc.kill()
                proc.wait()
                assert await wait_for(lambda: rig.app.telemetry.links == (0, 0), 10.0), "the loss was not noticed"
                assert rig.app.tick_index > ticks and rig.reports[-1].inputs is not None
                drain(states)
                proc = router()
                got = await wait_for(lambda: drain(states), 30.0)
                assert got, "state never came back after the router restart"
                assert got[-1]["robot_id"] == "t1"
                assert await wait_for(lambda: rig.app.telemetry.links == (1, 0), 10.0)
                deadline = time.monotonic() + 20.0
                back = False
                while not back and time.monotonic() < deadline:
                    back = await asyncio.to_thread(alive)
                assert back, "the liveliness token did not return"
                assert not rig.task.done(), "the service stopped"
            finally:
                monitor.close()
        return proc

    proc = router()
    try:
        proc = asyncio.run(body(proc))
    finally:
        proc.kill()
        proc.wait()
    lines = log_lines(tmp_path)
    assert any(m.startswith("Zenoh: connected to 0 router(s)") for m in lines), [m for m in lines if "Zenoh" in m]
    assert any(m.startswith("Zenoh: connected to 1 router(s)") and "(was 0, 0)" in m for m in lines)


def test_peer_restart_the_robot_serves_the_new_peer(tmp_path):
    async def peer():
        p = await asyncio.create_subprocess_exec(sys.executable, "-c", _PEER, str(rig_port[0]),
                                                 stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE)
        line = (await asyncio.wait_for(p.stdout.readline(), 40.0)).decode().strip()
        return p, line

    rig_port = [0]

    async def body():
        async with AppRig(tmp_path, *GOAL) as rig:
            rig_port[0] = rig.zenoh_port
            assert await rig.driving(), "the robot never started driving"
            tel = rig.app.telemetry
            first, line = await peer()
            try:
                assert line == "ok", line
                assert await wait_for(lambda: tel.links == (0, 1), 10.0), tel.links
            finally:
                first.kill()  # no goodbye: the robot notices by the link lease
                await first.wait()
            assert await wait_for(lambda: tel.links == (0, 0), 15.0), "the dead peer was never dropped"
            ticks = rig.app.tick_index
            second, line = await peer()
            try:
                assert line == "ok", f"the new peer was not served: {line}"
                assert await wait_for(lambda: tel.links == (0, 1), 10.0)
            finally:
                second.kill()
                await second.wait()
            assert rig.app.tick_index > ticks and not rig.task.done()
    asyncio.run(body())
    lines = log_lines(tmp_path)
    assert any(m.startswith("Zenoh: connected to 0 router(s), 0 peer(s) (was 0, 1)") for m in lines)
