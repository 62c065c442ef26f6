"""The MQTT side of the VDA 5050 interface (paho-mqtt 2.x): connection, last will, topics.

:class:`MqttTransport` runs entirely off the control loop:

* paho's network thread (``loop_start``) connects, reconnects with exponential backoff
  (``vda5050.reconnect_min`` .. ``reconnect_max``), keeps the session alive and receives
  ``order`` / ``instantActions`` into a bounded thread-safe queue (oldest kept; a message that
  does not fit is counted in ``dropped_in`` and logged);
* a publisher thread builds and encodes the bodies (:mod:`agv_runtime.fleet.vda5050.builders`)
  of what the loop queued (a bounded deque, oldest dropped) and hands them to paho, which sends
  them on its own thread. The loop only appends and sets an event: it never waits for MQTT.

Connection handling (§6.14): the last will is ``connection`` CONNECTIONBROKEN (QoS 1, retained),
set before every connect; on connect ``connection`` ONLINE (QoS 1, retained), the subscriptions
and the retained ``factsheet``; on a clean stop ``connection`` OFFLINE (waited for up to the stop
budget) and then an MQTT DISCONNECT, so the broker does not send the will. ``state`` and
``visualization`` go with QoS 0 (§6.2). Credentials come from ``vda5050.credentials_file``.

Use as ``async with MqttTransport(...) as t:`` (one lifecycle), or ``start()`` / ``close()``.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import queue
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any, Optional

import orjson

from agv_runtime.fleet.vda5050 import builders

log = logging.getLogger("agv.vda5050")

INBOUND = ("order", "instantActions")


class Vda5050Error(RuntimeError):
    """The interface cannot start (credentials file, TLS files, client set-up): one line."""


def read_credentials(path: Path) -> tuple[str, Optional[str]]:
    """(username, password) from a YAML file ``{username: ..., password: ...}``."""
    import yaml

    from agv_runtime.textfile import TextFileError, read_text, yaml_error_line

    try:
        data = yaml.safe_load(read_text(path, str(path)))
    except TextFileError as exc:
        raise Vda5050Error(f"vda5050.credentials_file: {exc}") from None
    except yaml.YAMLError as exc:
        raise Vda5050Error(f"vda5050.credentials_file: {path}: {yaml_error_line(exc)}") from None
    if not isinstance(data, dict) or not isinstance(data.get("username"), str) or not data["username"]:
        raise Vda5050Error(f"vda5050.credentials_file: {path} must be a mapping with a non-empty 'username' "
                           "(and optionally 'password')")
    pw = data.get("password")
    if pw is not None and not isinstance(pw, str):
        raise Vda5050Error(f"vda5050.credentials_file: {path}: 'password' must be a string")
    return data["username"], pw


class MqttTransport:
    """See the module docstring. ``cfg``: ``vda5050.*``; ``base_dir``: where relative paths in it
    are resolved; ``wall``: Unix time for the headers."""

    def __init__(self, cfg, ident: builders.Identity, facts: builders.VehicleFacts, base_dir: Path = Path("."),
                 wall: Callable[[], float] = time.time, client_id: Optional[str] = None):
        self.cfg = cfg
        self.ident = ident
        self.facts = facts
        self.base_dir = Path(base_dir)
        self.wall = wall
        self.client_id = client_id or f"{ident.manufacturer}-{ident.serial_number}-{uuid.uuid4().hex[:6]}"
        self.headers = builders.HeaderCounter()
        self._in: queue.Queue = queue.Queue(maxsize=cfg.inbound_queue)
        self._out: collections.deque = collections.deque(maxlen=cfg.outbound_queue)
        self._wake = threading.Event()
        self._closed = threading.Event()
        self._pub_thread: Optional[threading.Thread] = None
        self._client: Any = None
        self._connected = threading.Event()
        self._reconnected = False
        self._lock = threading.Lock()
        self.connects = 0
        self.dropped_in = 0
        self.dropped_out = 0
        self.published = 0
        self.received = 0
        self.publish_errors = 0

    # ------------------------------------------------------------------ lifecycle
    async def __aenter__(self) -> MqttTransport:
        self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        await asyncio.to_thread(self.close)

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    def start(self) -> MqttTransport:
        import paho.mqtt.client as mqtt

        c = self.cfg
        proto = mqtt.MQTTv5 if c.protocol == "5" else mqtt.MQTTv311
        kw: dict[str, Any] = {} if proto == mqtt.MQTTv5 else {"clean_session": True}
        client = mqtt.Client(callback_api_version=mqtt.CallbackAPIVersion.VERSION2, client_id=self.client_id,
                             protocol=proto, **kw)
        if c.credentials_file is not None:
            user, pw = read_credentials(self._path(c.credentials_file))
            client.username_pw_set(user, pw)
        if c.tls.enabled:
            try:
                client.tls_set(ca_certs=None if c.tls.ca_certificate is None else str(self._path(c.tls.ca_certificate)),
                               certfile=None if c.tls.certificate is None else str(self._path(c.tls.certificate)),
                               keyfile=None if c.tls.private_key is None else str(self._path(c.tls.private_key)))
            except (OSError, ValueError) as exc:
                raise Vda5050Error(f"vda5050.tls: {exc}") from None
            if c.tls.insecure:
                client.tls_insecure_set(True)
        client.reconnect_delay_set(c.reconnect_min, c.reconnect_max)
        client.on_connect = self._on_connect
        client.on_disconnect = self._on_disconnect
        client.on_message = self._on_message
        self._set_will(client)
        self._client = client
        client.connect_async(c.broker_host, c.broker_port, keepalive=c.keepalive)
        client.loop_start()
        self._pub_thread = threading.Thread(target=self._publisher, name="vda5050-publisher", daemon=True)
        self._pub_thread.start()
        return self

    def close(self, timeout: float = 1.0) -> None:
        """OFFLINE (waited for up to ``timeout`` s), DISCONNECT, threads stopped. Idempotent."""
        if self._closed.is_set():
            return
        self._closed.set()
        self._wake.set()
        if self._pub_thread is not None:
            self._pub_thread.join(0.5)
        client = self._client
        if client is None:
            return
        try:
            if self.connected:
                info = self._send("connection", "OFFLINE", qos=1, retain=True)
                if info is not None:
                    info.wait_for_publish(timeout)
            client.disconnect()
        except Exception as exc:  # the broker went away meanwhile: nothing more to say to it
            log.debug("vda5050: close: %s", exc)
        client.loop_stop()
        self._connected.clear()

    def _path(self, value: str) -> Path:
        p = Path(value)
        return p if p.is_absolute() else self.base_dir / p

    # ------------------------------------------------------------------ loop side
    def poll(self) -> list[tuple[str, bytes]]:
        out = []
        while True:
            try:
                out.append(self._in.get_nowait())
            except queue.Empty:
                return out

    def publish(self, kind: str, payload: Any) -> None:
        if len(self._out) == self._out.maxlen:
            self.dropped_out += 1
        self._out.append((kind, payload))

    def take_reconnected(self) -> bool:
        with self._lock:
            r, self._reconnected = self._reconnected, False
        return r

    def kick(self) -> None:
        if self._out:
            self._wake.set()

    # ------------------------------------------------------------------ threads
    def _publisher(self) -> None:
        while not self._closed.is_set():
            self._wake.wait(0.1)
            self._wake.clear()
            while self._out and not self._closed.is_set():
                try:
                    kind, payload = self._out.popleft()
                except IndexError:
                    break
                if not self.connected:
                    self.dropped_out += 1  # QoS 0 while offline: the next state says it all
                    continue
                self._send(kind, payload, qos=0, retain=kind == "factsheet")

    def _send(self, kind: str, payload: Any, qos: int, retain: bool):
        # headerId counts the messages sent (VDA 5050 2.1.0, 6.4): one the client refuses (the
        # connection just went, its queue is full) gives its id back to the next message.
        header_id = self.headers.next(kind)
        try:
            body = builders.build(kind, self.ident, header_id, self.wall(), payload, self.facts)
            info = self._client.publish(self.ident.topic(kind), orjson.dumps(body), qos=qos, retain=retain)
        except Exception as exc:
            self.headers.take_back(kind, header_id)
            self.publish_errors += 1
            log.warning("vda5050: publishing %s failed: %s", kind, exc)
            return None
        if info.rc != 0:
            self.headers.take_back(kind, header_id)
            self.publish_errors += 1
            return None
        self.published += 1
        return info

    def _set_will(self, client) -> None:
        body = builders.connection_body(self.ident, self.headers.next("connection"), self.wall(), "CONNECTIONBROKEN")
        client.will_set(self.ident.topic("connection"), orjson.dumps(body), qos=1, retain=True)

    def _on_connect(self, client, userdata, flags, reason_code, properties) -> None:
        if reason_code.is_failure:
            log.warning("vda5050: broker %s:%d refused the connection: %s", self.cfg.broker_host,
                        self.cfg.broker_port, reason_code)
            return
        self.connects += 1
        self._connected.set()
        for name in INBOUND:
            client.subscribe(self.ident.topic(name), qos=0)
        self._send("connection", "ONLINE", qos=1, retain=True)
        self._send("factsheet", None, qos=0, retain=True)
        # The will of the next connection (its header is as outdated as the spec says it is).
        self._set_will(client)
        with self._lock:
            self._reconnected = True
        log.info("vda5050: connected to %s:%d as %s (%s)", self.cfg.broker_host, self.cfg.broker_port,
                 self.ident.topic("*"), "first connection" if self.connects == 1 else f"reconnect {self.connects - 1}")

    def _on_disconnect(self, client, userdata, flags, reason_code, properties) -> None:
        was = self.connected
        self._connected.clear()
        if was and not self._closed.is_set():
            log.warning("vda5050: lost the broker %s:%d (%s); reconnecting with backoff, the robot keeps to its base",
                        self.cfg.broker_host, self.cfg.broker_port, reason_code)

    def _on_message(self, client, userdata, msg) -> None:
        name = msg.topic.rsplit("/", 1)[-1]
        if name not in INBOUND:
            return
        self.received += 1
        try:
            self._in.put_nowait((name, bytes(msg.payload)))
        except queue.Full:
            self.dropped_in += 1
            log.warning("vda5050: %s dropped: %d messages already wait for the control loop", name, self._in.maxsize)

    def status(self) -> dict:
        return {"connected": self.connected, "connects": self.connects, "received": self.received,
                "published": self.published, "dropped_in": self.dropped_in, "dropped_out": self.dropped_out,
                "publish_errors": self.publish_errors}
