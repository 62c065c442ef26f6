"""sd_notify datagrams arrive on a test socket (path and abstract); WATCHDOG_USEC parsing."""

from __future__ import annotations

import os
import socket
import uuid
from pathlib import Path

import pytest

from agv_runtime.runtime.sdnotify import SdNotifier, notify, watchdog_interval


def _server(address: str) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(address)
    s.settimeout(2.0)
    return s


def test_messages_on_a_path_socket(tmp_path: Path):
    path = str(tmp_path / "notify.sock")
    srv = _server(path)
    try:
        n = SdNotifier({"NOTIFY_SOCKET": path})
        assert n.enabled
        assert n.ready(status="devices up")
        assert srv.recv(4096) == b"READY=1\nSTATUS=devices up"
        assert n.watchdog()
        assert srv.recv(4096) == b"WATCHDOG=1"
        assert n.status("tracking\nsubgoal 3")
        assert srv.recv(4096) == b"STATUS=tracking subgoal 3"
        assert n.stopping()
        assert srv.recv(4096) == b"STOPPING=1"
        assert n.sent == 4 and n.errors == 0
        n.close()
    finally:
        srv.close()


def test_messages_on_an_abstract_socket():
    name = f"agv-test-{uuid.uuid4().hex}"
    srv = _server("\0" + name)
    try:
        assert notify("READY=1", env={"NOTIFY_SOCKET": "@" + name})
        assert srv.recv(4096) == b"READY=1"
    finally:
        srv.close()


def test_no_socket_is_a_noop():
    n = SdNotifier({})
    assert not n.enabled
    assert not n.ready() and not n.watchdog()
    assert not notify("READY=1", env={"NOTIFY_SOCKET": "relative/path"})


def test_missing_listener_is_counted_not_raised(tmp_path: Path):
    n = SdNotifier({"NOTIFY_SOCKET": str(tmp_path / "nobody.sock")})
    assert n.watchdog() is False
    assert n.errors == 1


def test_reconnects_after_the_listener_comes_back(tmp_path: Path):
    path = str(tmp_path / "n.sock")
    n = SdNotifier({"NOTIFY_SOCKET": path})
    assert not n.watchdog()
    srv = _server(path)
    try:
        assert n.watchdog()
        assert srv.recv(64) == b"WATCHDOG=1"
    finally:
        srv.close()


@pytest.mark.parametrize(
    "env, expected",
    [
        ({"WATCHDOG_USEC": "2000000"}, 1.0),
        ({"WATCHDOG_USEC": "500000", "WATCHDOG_PID": str(os.getpid())}, 0.25),
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"}, None),
        ({"WATCHDOG_USEC": "0"}, None),
        ({"WATCHDOG_USEC": "two"}, None),
        ({}, None),
    ],
)
def test_watchdog_interval(env, expected):
    assert watchdog_interval(env) == expected


def test_unit_file_has_the_systemd_essentials(repo_root: Path):
    text = (repo_root / "config" / "systemd" / "agv-runtime.service").read_text()
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    keys = dict(ln.split("=", 1) for ln in lines if "=" in ln)
    assert keys["Type"] == "notify"
    assert keys["Restart"] == "on-failure"
    assert keys["WatchdogSec"] == "2s"
    assert keys["NotifyAccess"] == "main"
    # The first start compiles the planner kernels before READY, into a cache the service user
    # can write (its StateDirectory), so later starts only load them.
    assert int(keys["TimeoutStartSec"].removesuffix("s")) >= 120
    cache = keys["Environment"].removeprefix("NUMBA_CACHE_DIR=")
    assert cache.startswith("/var/lib/" + keys["StateDirectory"] + "/")
    # systemd takes a trailing "# ..." as part of the value: no inline comments allowed.
    assert not any("#" in ln for ln in lines)
