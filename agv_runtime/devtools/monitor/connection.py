"""The operator side of the Zenoh link: a *client* session with explicit endpoints.

ecosystem.md §5: multicast scouting and gossip are off, nothing listens, the endpoint is given
explicitly (default: the robot's loopback listener, ``tcp/127.0.0.1:7447`` as in
``config/zenoh/loopback.json5``). In client mode ``zenoh.open`` fails at once when nobody
listens there, which is turned into a one-line :class:`ConnectError`. The session must always
be closed (§5.3: an unclosed session can hang the interpreter at exit), hence
:func:`open_client` is a context manager.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Optional

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"

_ROBOT_ID = re.compile(r"^[A-Za-z0-9_\-]+$")


class ConnectError(Exception):
    """The Zenoh session could not be opened (nobody listening, bad endpoint, bad file)."""


def add_connection_arguments(parser: argparse.ArgumentParser) -> None:
    """``--connect ENDPOINT`` (repeatable) and ``--zenoh-config FILE``."""
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help=f"Zenoh endpoint of the robot or router (repeatable; default {DEFAULT_ENDPOINT})")
    parser.add_argument("--zenoh-config", metavar="FILE",
                        help="a complete Zenoh JSON5 client config (e.g. for TLS); replaces --connect")


def client_config(endpoints: Sequence[str] = (), config_file: Optional[str] = None) -> zenoh.Config:
    """A client-mode config connecting to ``endpoints`` (default :data:`DEFAULT_ENDPOINT`), or the
    JSON5 file as it is. Raises :class:`ConnectError` naming the bad endpoint or file."""
    if config_file is not None:
        if endpoints:
            raise ConnectError("give either --connect or --zenoh-config, not both")
        if not Path(config_file).is_file():
            raise ConnectError(f"no such Zenoh config file: {config_file}")
        from agv_runtime.textfile import TextFileError, read_text

        try:  # Zenoh's own message for a binary file names a Rust source line
            read_text(config_file, "Zenoh config file")
        except TextFileError as exc:
            raise ConnectError(f"{config_file}: {exc}") from None
        try:
            return zenoh.Config.from_file(config_file)
        except Exception as exc:
            raise ConnectError(f"{config_file}: {exc}") from None
    eps = list(endpoints) or [DEFAULT_ENDPOINT]
    for ep in eps:
        if "/" not in ep or not ep.split("/", 1)[1]:
            raise ConnectError(f"bad endpoint {ep!r}: expected PROTO/HOST:PORT, e.g. {DEFAULT_ENDPOINT}")
    c = zenoh.Config()
    items = [
        ("mode", "client"),
        ("connect/endpoints", eps),
        ("listen/endpoints", []),
        ("scouting/multicast/enabled", False),
        ("scouting/gossip/enabled", False),
    ]
    for key, value in items:
        try:
            c.insert_json5(key, json.dumps(value))
        except Exception as exc:
            raise ConnectError(f"Zenoh refused {key} = {value!r}: {_first_line(exc)}") from None
    return c


@contextlib.contextmanager
def open_client(endpoints: Sequence[str] = (), config_file: Optional[str] = None) -> Iterator[zenoh.Session]:
    """Open the client session; always closed on leaving the block."""
    conf = client_config(endpoints, config_file)
    where = config_file or ", ".join(endpoints or [DEFAULT_ENDPOINT])
    try:
        session = zenoh.open(conf)
    except Exception as exc:
        raise ConnectError(f"cannot reach a robot or Zenoh router at {where}: {_first_line(exc)}") from None
    try:
        yield session
    finally:
        session.close()


def describe(endpoints: Sequence[str] = (), config_file: Optional[str] = None) -> str:
    return config_file or ", ".join(endpoints or [DEFAULT_ENDPOINT])


def check_robot_id(robot_id: Optional[str]) -> Optional[str]:
    """The id, or ConnectError if it cannot be a key-expression chunk (telemetry.robot_id rule)."""
    if robot_id is not None and not _ROBOT_ID.match(robot_id):
        raise ConnectError(f"bad robot id {robot_id!r}: letters, digits, '_' or '-' only")
    return robot_id


def alive_robots(session: zenoh.Session, timeout: float = 1.0) -> list[str]:
    """Robot ids whose liveliness token ``agv/<id>/alive`` exists now (sorted)."""
    ids = set()
    for reply in session.liveliness().get("agv/*/alive", timeout=timeout):
        if reply.ok is not None:
            parts = str(reply.ok.key_expr).split("/")
            if len(parts) == 3:
                ids.add(parts[1])
    return sorted(ids)


def robot_of_key(key: str) -> Optional[str]:
    """``agv/<id>/...`` -> id."""
    parts = str(key).split("/")
    return parts[1] if len(parts) >= 3 and parts[0] == "agv" else None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    msg = text[0] if text else type(exc).__name__
    # Zenoh appends " at /root/.cargo/...rs:447." to its messages: not for the user.
    return re.sub(r"\s+at\s+\S+\.rs:\d+\.?$", "", msg)
