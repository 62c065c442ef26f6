"""systemd's notify protocol, inline (stdlib only; no libsystemd, no extra package).

One ``AF_UNIX``/``SOCK_DGRAM`` datagram of newline-separated ``KEY=VALUE`` lines to the socket
named by ``$NOTIFY_SOCKET``; a leading ``@`` names an abstract socket. Outside systemd the
variable is unset and every call is a cheap no-op returning False. Sending never raises: a
lost notification must not take the robot down (systemd's watchdog notices a silent service).

Use: ``ready()`` once the LiDAR, CAN and map are up; ``watchdog()`` from the control loop only
while it is healthy, at least every :func:`watchdog_interval`; ``status(text)`` for
``systemctl status``; ``stopping()`` on shutdown.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping
from typing import Optional


def _address(env: Mapping[str, str]) -> Optional[str]:
    path = env.get("NOTIFY_SOCKET")
    if not path:
        return None
    if path[0] == "@":
        return "\0" + path[1:]
    if path[0] != "/":
        return None  # systemd only hands out absolute paths or abstract names
    return path


def watchdog_interval(env: Mapping[str, str] = os.environ, pid: Optional[int] = None) -> Optional[float]:
    """Seconds between ``WATCHDOG=1`` pings (half of ``$WATCHDOG_USEC``), or None when no
    watchdog applies (unset, invalid, zero, or ``$WATCHDOG_PID`` names another process)."""
    usec = env.get("WATCHDOG_USEC")
    if not usec:
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    if value <= 0:
        return None
    wpid = env.get("WATCHDOG_PID")
    if wpid:
        try:
            if int(wpid) != (os.getpid() if pid is None else pid):
                return None
        except ValueError:
            return None
    return value / 2e6


class SdNotifier:
    """Keeps one datagram socket to ``$NOTIFY_SOCKET`` (read once, at construction)."""

    def __init__(self, env: Mapping[str, str] = os.environ):
        self._address = _address(env)
        self._sock: Optional[socket.socket] = None
        self.errors = 0
        self.sent = 0

    @property
    def enabled(self) -> bool:
        return self._address is not None

    def notify(self, *lines: str) -> bool:
        """Send ``lines`` as one datagram; True when it was handed to the socket."""
        if self._address is None:
            return False
        data = "\n".join(lines).encode("utf-8", "replace")
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.sendto(data, self._address)
        except OSError:
            self.errors += 1
            self._drop_socket()
            return False
        self.sent += 1
        return True

    def ready(self, status: Optional[str] = None) -> bool:
        return self.notify("READY=1", *([_status_line(status)] if status else []))

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def status(self, text: str) -> bool:
        return self.notify(_status_line(text))

    def stopping(self, status: Optional[str] = None) -> bool:
        return self.notify("STOPPING=1", *([_status_line(status)] if status else []))

    def close(self) -> None:
        self._drop_socket()

    def _drop_socket(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None


def _status_line(text: str) -> str:
    # A newline would start a new KEY=VALUE assignment.
    return "STATUS=" + " ".join(str(text).splitlines())


def notify(*lines: str, env: Mapping[str, str] = os.environ) -> bool:
    """One-shot ``sd_notify``: a new socket per call."""
    n = SdNotifier(env)
    try:
        return n.notify(*lines)
    finally:
        n.close()
