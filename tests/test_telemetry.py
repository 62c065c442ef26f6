"""Zenoh telemetry on tcp/127.0.0.1 (unique ports, scouting off): state reaches a subscriber,
goals accepted or refused per accept_commands and the validator, info and liveliness."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
import socket
from pathlib import Path

import numpy as np
import pytest
import zenoh

from agv_runtime.config import ConfigError, load_config
from agv_runtime.config.sections.telemetry import TelemetryConfig, ZenohSessionConfig
from agv_runtime.devtools.loopback import free_port
from agv_runtime.devtools.loopback import zenoh_loopback_client as client_session
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.telemetry import (
    CommandRejected,
    GoalCommand,
    ReleaseCommand,
    StopCommand,
    Telemetry,
    TelemetryError,
    map_goal_validator,
    parse_goal,
    payloads,
    session_config,
)
from agv_runtime.types import Pose2D, Scan, VelocityCommand
from tests.runtime_rig import drain, wait_for

REPO = Path(__file__).resolve().parents[1]


def robot_cfg(port: int, **kw) -> TelemetryConfig:
    z = ZenohSessionConfig(listen=[f"tcp/127.0.0.1:{port}"], connect=[])
    return TelemetryConfig(robot_id="r1", zenoh=z, **kw)


def small_map() -> GridMap:
    occ = np.zeros((40, 40), dtype=np.int8)  # 4 m x 4 m at 0.1 m
    occ[20, 10:30] = 100  # a wall at y = 2.0..2.1
    return GridMap(occ, 0.1, 0.0, 0.0)


def state(k: int) -> dict:
    health = {"state": "ok", "allowed": True, "reasons": [], "estop_latched": False}
    return payloads.state_payload("r1", float(k), 1.7e9 + k, Pose2D(1.0, 2.0, 0.5), VelocityCommand(0.3, 0.1),
                                  "tracking", health, subgoal=2, goal=(3.0, 1.0, None))


async def subscribed(tel: Telemetry, *names: str) -> None:
    """Until the robot's publishers ``names`` see a matching subscriber (Zenoh's matching status):
    what is published from then on reaches the client's subscribers."""
    assert await wait_for(lambda: all(tel._pubs[n].matching_status.matching for n in names), 10.0), names


async def routed(session: zenoh.Session, *keys: str) -> None:
    """Until ``session`` knows a subscriber for each key, so a put there is not dropped."""
    pubs = [session.declare_publisher(k) for k in keys]
    try:
        assert await wait_for(lambda: all(p.matching_status.matching for p in pubs), 10.0), keys
    finally:
        for p in pubs:
            p.undeclare()


async def _connected(tel: Telemetry, client: zenoh.Session, key: str):
    """A pull subscriber on the client that has provably received one sample from the robot."""
    sub = client.declare_subscriber(key, zenoh.handlers.FifoChannel(256))
    k = 0

    def probe():
        nonlocal k
        k += 1
        tel.publish_state(state(k))
        return drain(sub)

    got = await wait_for(probe, timeout=8.0, step=0.05)
    assert got, "no state sample reached the subscriber"
    return sub, got


def test_state_scan_path_diagnostics_reach_a_subscriber():
    port = free_port()

    async def main():
        with Telemetry(robot_cfg(port, scan_decimation=3, scan_beam_step=10)) as tel:
            client = client_session(port)
            try:
                sub, got = await _connected(tel, client, "agv/r1/state")
                body = got[-1]
                assert body["robot_id"] == "r1" and body["pose"] == {"x": 1.0, "y": 2.0, "theta": 0.5}
                assert body["health"]["state"] == "ok" and body["goal"] == {"x": 3.0, "y": 1.0, "theta": None}
                scans = client.declare_subscriber("agv/r1/scan", zenoh.handlers.FifoChannel(64))
                paths = client.declare_subscriber("agv/r1/path", zenoh.handlers.FifoChannel(64))
                diags = client.declare_subscriber("agv/r1/diagnostics", zenoh.handlers.FifoChannel(64))
                await subscribed(tel, "scan", "path", "diagnostics")
                r = np.linspace(1.0, 5.0, 541)
                r[0] = np.nan
                scan = Scan.from_ranges(5.0, -2.356, np.deg2rad(0.5), r)
                sent = [tel.publish_scan(scan) for _ in range(9)]
                assert sent == [True, False, False] * 3
                path = np.array([[0.0, 0.0], [3.0, 4.0]])
                assert tel.publish_path(path, path, 1.0)
                assert not tel.publish_path(path.copy(), path.copy(), 2.0)  # unchanged
                assert tel.publish_path(path * 2, path, 3.0)
                assert tel.publish_diagnostics({"timing": {"p99": np.float64(1.5)}}, now=10.0)
                assert not tel.publish_diagnostics({"x": 1}, now=10.5)
                assert tel.publish_diagnostics({"x": 2}, now=11.0)
                got_scans, got_paths, got_diags = [], [], []

                def everything():
                    got_scans.extend(drain(scans))
                    got_paths.extend(drain(paths))
                    got_diags.extend(drain(diags))
                    return len(got_scans) >= 3 and len(got_paths) >= 2 and len(got_diags) >= 2

                await wait_for(everything, 10.0)
                assert len(got_scans) == 3
                s0 = got_scans[0]
                assert len(s0["ranges"]) == 55 and s0["ranges"][0] is None
                assert s0["angle_increment"] == pytest.approx(np.deg2rad(5.0))
                assert [p["length_m"] for p in got_paths] == [5.0, 10.0]
                assert [d.get("x") for d in got_diags] == [None, 2]
                assert got_diags[0]["timing"]["p99"] == 1.5
            finally:
                client.close()

    asyncio.run(main())


def _put_and_wait(client, key: str, payload: str, rejected_sub):
    client.put(key, payload)


def test_goals_validated_and_queued_when_commands_accepted():
    port = free_port()
    validator = map_goal_validator(small_map())

    async def main():
        with Telemetry(robot_cfg(port, accept_commands=True), goal_validator=validator) as tel:
            client = client_session(port)
            try:
                await _connected(tel, client, "agv/r1/state")
                rejected = client.declare_subscriber("agv/r1/cmd/rejected", zenoh.handlers.FifoChannel(64))
                accepted = client.declare_subscriber("agv/r1/cmd/accepted", zenoh.handlers.FifoChannel(64))
                await subscribed(tel, "cmd/rejected", "cmd/accepted")
                await routed(client, "agv/r1/cmd/goal", "agv/r1/cmd/stop", "agv/r1/cmd/release")
                client.put("agv/r1/cmd/goal", json.dumps({"x": 1.0, "y": 1.0, "theta": 0.5}))
                cmd = await asyncio.wait_for(tel.commands.get(), 10.0)
                assert isinstance(cmd, GoalCommand) and (cmd.x, cmd.y, cmd.theta) == (1.0, 1.0, 0.5)
                ack = await wait_for(lambda: drain(accepted) or None)
                assert ack[0]["command"] == "goal" and ack[0]["goal"]["x"] == 1.0
                bad = [
                    ({"x": 9.0, "y": 1.0}, "outside the map"),
                    ({"x": 1.5, "y": 2.05}, "obstacle"),
                    ('{"x": NaN, "y": 1}', "not a finite number"),
                    ({"x": "1", "y": 1}, "must be a number"),
                    ({"y": 1.0}, "missing field 'x'"),
                    ("not json", "not JSON"),
                ]
                for payload, _ in bad:
                    client.put("agv/r1/cmd/goal", payload if isinstance(payload, str) else json.dumps(payload))
                reasons = []
                await wait_for(lambda: reasons.extend(drain(rejected)) or len(reasons) >= len(bad))
                assert len(reasons) == len(bad)
                for (_payload, why), body in zip(bad, reasons):
                    assert why in body["reason"] and body["command"] == "goal"
                assert tel.commands.empty()
                client.put("agv/r1/cmd/stop", json.dumps({"reason": "operator"}))
                stop = await asyncio.wait_for(tel.commands.get(), 10.0)
                assert isinstance(stop, StopCommand) and stop.reason == "operator"
                client.put("agv/r1/cmd/release", "")
                assert isinstance(await asyncio.wait_for(tel.commands.get(), 10.0), ReleaseCommand)
                assert tel.accepted == 3 and tel.rejected == len(bad)
            finally:
                client.close()

    asyncio.run(main())


def test_commands_refused_while_accept_commands_is_false():
    port = free_port()

    async def main():
        with Telemetry(robot_cfg(port, accept_commands=False)) as tel:
            client = client_session(port)
            try:
                await _connected(tel, client, "agv/r1/state")
                rejected = client.declare_subscriber("agv/r1/cmd/rejected", zenoh.handlers.FifoChannel(64))
                await subscribed(tel, "cmd/rejected")
                await routed(client, "agv/r1/cmd/goal", "agv/r1/cmd/stop")
                client.put("agv/r1/cmd/goal", json.dumps({"x": 1.0, "y": 1.0}))
                client.put("agv/r1/cmd/stop", "{}")
                got = []
                await wait_for(lambda: got.extend(drain(rejected)) or len(got) >= 2)
                # Each command key has its own Zenoh callback thread: no order between them.
                assert sorted(g["command"] for g in got) == ["goal", "stop"]
                assert all("accept_commands is false" in g["reason"] for g in got)
                await asyncio.sleep(0.1)  # a negative check: nothing may be queued (load only weakens it)
                assert tel.commands.empty() and tel.accepted == 0
            finally:
                client.close()

    asyncio.run(main())


def test_full_command_queue_refuses_with_a_reason():
    port = free_port()

    async def main():
        with Telemetry(robot_cfg(port, accept_commands=True, command_queue_size=1)) as tel:
            client = client_session(port)
            try:
                await _connected(tel, client, "agv/r1/state")
                rejected = client.declare_subscriber("agv/r1/cmd/rejected", zenoh.handlers.FifoChannel(64))
                await subscribed(tel, "cmd/rejected")
                await routed(client, "agv/r1/cmd/release")
                client.put("agv/r1/cmd/release", "")
                client.put("agv/r1/cmd/release", "")
                got = await wait_for(lambda: drain(rejected) or None)
                assert got[0]["reason"] == "command queue full"
                # The first one was accepted: the refusal of the second can reach us before the
                # loop has run the first one's hand-over (it is "in flight" until then).
                assert await wait_for(lambda: tel.commands.qsize() == 1 or None), (tel.commands.qsize(),
                                                                                    tel.commands_in_flight)
                assert tel.commands_in_flight == 0 and tel.accepted == 1
            finally:
                client.close()

    asyncio.run(main())


def test_info_queryable_and_liveliness():
    port = free_port()

    async def main():
        cfg = load_config(None)
        info = payloads.info_payload("r1", "0.1.0", payloads.config_summary(cfg), "warehouse")
        with Telemetry(robot_cfg(port), info=info) as tel:
            client = client_session(port)
            try:
                await _connected(tel, client, "agv/r1/state")
                replies = await asyncio.to_thread(lambda: list(client.get("agv/r1/info", timeout=3.0)))
                bodies = [json.loads(r.ok.payload.to_string()) for r in replies if r.ok is not None]
                assert bodies and bodies[0]["map_id"] == "warehouse" and bodies[0]["robot_id"] == "r1"
                assert bodies[0]["config"]["control_period"] == cfg.control.period
                alive = await asyncio.to_thread(lambda: list(client.liveliness().get("agv/*/alive", timeout=3.0)))
                assert [str(r.ok.key_expr) for r in alive if r.ok is not None] == ["agv/r1/alive"]
                tel.close()
                assert not tel.publish_state(state(0))  # closed: a no-op, not an error
                gone = await wait_for(
                    lambda: not [r for r in client.liveliness().get("agv/*/alive", timeout=1.0) if r.ok is not None])
                assert gone
            finally:
                client.close()

    asyncio.run(main())


def test_port_in_use_is_a_one_line_error():
    port = free_port()
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))
        s.listen()
        tel = Telemetry(robot_cfg(port))
        with pytest.raises(TelemetryError) as info:
            tel.open()
        assert "\n" not in str(info.value)
        tel.close()


def test_parse_goal_and_validator():
    assert parse_goal(b'{"x": 1, "y": 2}') == (1.0, 2.0, None)
    assert parse_goal(b'{"x": 1, "y": 2, "theta": -1.5}') == (1.0, 2.0, -1.5)
    for bad, why in [(b"[1, 2]", "JSON object"), (b'{"x": 1, "y": 2, "z": 3}', "unknown field"),
                     (b'{"x": 1, "y": Infinity}', "finite"), (b'{"x": true, "y": 2}', "number"),
                     (b"\xff", "not JSON")]:
        with pytest.raises(CommandRejected) as info:
            parse_goal(bad)
        assert why in info.value.reason
    grid = small_map()
    v = map_goal_validator(grid)
    assert v(1.0, 1.0) is None
    assert "outside the map" in v(-0.01, 1.0)
    assert "obstacle" in v(1.05, 2.05)
    cspace = np.zeros((40, 40), dtype=bool)
    cspace[10, 10] = True
    vc = map_goal_validator(grid, cspace)
    assert "C-space" in vc(1.05, 1.05) and vc(1.05, 2.05) is None
    assert "finite" in v(math.nan, 1.0)


def test_session_config_from_keys_is_loopback_without_multicast():
    c = session_config(ZenohSessionConfig(listen=["tcp/127.0.0.1:17999"]))
    assert json.loads(c.get_json("listen/endpoints")) in (["tcp/127.0.0.1:17999"], {"peer": ["tcp/127.0.0.1:17999"]})
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("scouting/gossip/enabled")) is False
    with pytest.raises(ConfigError) as info:
        session_config(ZenohSessionConfig(listen=["nonsense"]))
    assert "telemetry.zenoh.listen" in str(info.value)


@pytest.mark.parametrize("name", ["loopback.json5", "loopback-client.json5", "robot-lan.json5", "mtls-acl.json5"])
def test_shipped_zenoh_examples_load(name):
    path = REPO / "config" / "zenoh" / name
    cfg = load_config(None, [f"telemetry.zenoh.config_file={path}"])
    c = session_config(cfg.telemetry.zenoh, REPO)
    if name == "loopback.json5":
        assert json.loads(c.get_json("scouting/multicast/enabled")) is False
        assert "127.0.0.1" in c.get_json("listen/endpoints")
    if name == "mtls-acl.json5":
        assert json.loads(c.get_json("access_control/enabled")) is True
        assert json.loads(c.get_json("transport/link/tls/enable_mtls")) is True


def test_config_file_excludes_inline_keys():
    with pytest.raises(ConfigError) as info:
        load_config(None, ["telemetry.zenoh.config_file=x.json5", "telemetry.zenoh.mode=client"])
    assert "telemetry.zenoh.mode" in str(info.value)


def _make_certs(d: Path, names: list[str]) -> None:
    """A throwaway CA and one EC certificate per CN (SAN localhost, 127.0.0.1)."""
    import subprocess

    def run(*args):
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=d, timeout=30)

    run("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", "ca.key")
    run("req", "-x509", "-new", "-key", "ca.key", "-subj", "/CN=agv-test-ca", "-days", "2", "-out", "ca.pem")
    (d / "san.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n"
                               "basicConstraints=CA:FALSE\nkeyUsage=digitalSignature\n"
                               "extendedKeyUsage=serverAuth,clientAuth\n")
    for n in names:
        run("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", f"{n}.key")
        run("req", "-new", "-key", f"{n}.key", "-subj", f"/CN={n}", "-out", f"{n}.csr")
        run("x509", "-req", "-in", f"{n}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
            "-days", "2", "-extfile", "san.ext", "-out", f"{n}.pem")


def _tls_client(d: Path, name: str, port: int) -> zenoh.Session:
    c = zenoh.Config()
    for key, value in [("mode", "peer"), ("scouting/multicast/enabled", False), ("scouting/gossip/enabled", False),
                       ("listen/endpoints", []), ("connect/endpoints", [f"tls/localhost:{port}"]),
                       ("transport/link/tls/root_ca_certificate", str(d / "ca.pem")),
                       ("transport/link/tls/connect_certificate", str(d / f"{name}.pem")),
                       ("transport/link/tls/connect_private_key", str(d / f"{name}.key")),
                       ("transport/link/tls/enable_mtls", True)]:
        c.insert_json5(key, json.dumps(value))
    return zenoh.open(c)


def _mtls_acl_robot(tmp_path: Path, port: int) -> TelemetryConfig:
    """robot1's telemetry config with the shipped mtls-acl.json5, its certificates from
    ``tmp_path`` (see _make_certs) and its TLS listener on localhost:``port``."""
    text = (REPO / "config" / "zenoh" / "mtls-acl.json5").read_text()
    text = (text.replace("tls/agv1.robots.example:7447", f"tls/localhost:{port}")
            .replace("/etc/agv/zenoh/robot.", str(tmp_path / "robot1") + ".")
            .replace("/etc/agv/zenoh/ca.pem", str(tmp_path / "ca.pem")))
    conf = tmp_path / "robot.json5"
    conf.write_text(text)
    return dataclasses.replace(TelemetryConfig(robot_id="robot1", accept_commands=True),
                               zenoh=ZenohSessionConfig(config_file=str(conf)))


@pytest.mark.skipif(__import__("shutil").which("openssl") is None, reason="needs the openssl CLI to make test certificates")
def test_mtls_acl_example_lets_only_the_dispatcher_send_goals(tmp_path: Path):
    """The shipped mtls-acl.json5 with test certificates and a loopback port: the dispatcher's
    goal arrives; the fleet monitor still sees state but its goal is dropped."""
    _make_certs(tmp_path, ["robot1", "dispatcher", "fleet-monitor"])
    port = free_port()
    cfg = _mtls_acl_robot(tmp_path, port)

    async def main():
        with Telemetry(cfg) as tel:
            dispatcher = _tls_client(tmp_path, "dispatcher", port)
            monitor = _tls_client(tmp_path, "fleet-monitor", port)
            try:
                await _connected(tel, dispatcher, "agv/robot1/state")
                await _connected(tel, monitor, "agv/robot1/state")  # observers do see state
                await routed(dispatcher, "agv/robot1/cmd/goal")
                monitor.put("agv/robot1/cmd/goal", json.dumps({"x": 9.0, "y": 9.0}))
                # Negative checks (the monitor's goal must never arrive): the grace periods give a
                # wrongly admitted goal time to show; a slow machine can only weaken them.
                await asyncio.sleep(0.5)
                dispatcher.put("agv/robot1/cmd/goal", json.dumps({"x": 1.0, "y": 2.0}))
                cmd = await asyncio.wait_for(tel.commands.get(), 10.0)
                assert (cmd.x, cmd.y) == (1.0, 2.0)
                await asyncio.sleep(0.3)
                assert tel.commands.empty()  # the monitor's goal never arrived
            finally:
                dispatcher.close()
                monitor.close()

    asyncio.run(main())


def test_process_exits_even_if_close_is_forgotten(tmp_path: Path):
    """ecosystem.md §5.3: an open callback subscriber hangs the interpreter at exit unless the
    session is closed; Telemetry registers close() with the pre-thread-join exit hook."""
    import subprocess
    import sys

    port = free_port()
    script = tmp_path / "forgetful.py"
    script.write_text(
        "import asyncio, sys\n"
        "from agv_runtime.config.sections.telemetry import TelemetryConfig, ZenohSessionConfig\n"
        "from agv_runtime.telemetry import Telemetry\n"
        f"z = ZenohSessionConfig(listen=['tcp/127.0.0.1:{port}'])\n"
        "async def main():\n"
        "    Telemetry(TelemetryConfig(robot_id='r1', zenoh=z, accept_commands=True)).open()\n"
        "asyncio.run(main())\n"
        "sys.exit(3)\n"
    )
    import os

    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, str(script)], cwd=REPO, env=env, timeout=20, capture_output=True)
    assert proc.returncode == 3, proc.stderr.decode()[-500:]
