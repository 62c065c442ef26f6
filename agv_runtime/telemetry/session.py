"""The robot's Zenoh node: publishers, liveliness, the info queryable and remote commands.

Keys (``<id>`` = ``telemetry.robot_id``; payloads: :mod:`agv_runtime.telemetry.payloads`):

==============================  ==========================================================
``agv/<id>/state``              published every tick (:meth:`Telemetry.publish_state`)
``agv/<id>/scan``               every ``scan_decimation``-th scan (:meth:`publish_scan`)
``agv/<id>/path``               when the global path changes (:meth:`publish_path`)
``agv/<id>/diagnostics``        at most every ``diagnostics_period`` (:meth:`publish_diagnostics`)
``agv/<id>/alive``              liveliness token while the session is open
``agv/<id>/info``               queryable: version, config summary, map id
``agv/<id>/cmd/goal|stop|release``  subscribed; accepted only if ``accept_commands``
``agv/<id>/cmd/initial_pose``   subscribed when an ``initial_pose_parser`` is given (same rule)
``agv/<id>/cmd/accepted|rejected``  published: each command's outcome, with the reason
==============================  ==========================================================

Threading: Zenoh runs callbacks on its own threads. They parse and validate commands there
(the validator must be thread-safe: it reads immutable map arrays) and hand accepted ones to
the event loop only through ``loop.call_soon_threadsafe`` into the bounded
:attr:`Telemetry.commands` queue; they never touch asyncio objects directly. Publishing calls
are ``put`` with congestion control DROP: they do not wait for the network.

Exit: a callback subscriber left open makes the interpreter hang at exit (ecosystem.md §5.3),
so :meth:`close` runs in ``finally``/``with``, and is also registered with the threading-exit
hook that runs before Python joins non-daemon threads.
"""

from __future__ import annotations

import asyncio
import collections
import functools
import logging
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
import zenoh

from agv_runtime import __version__, json_wire
from agv_runtime.config.sections.telemetry import TelemetryConfig
from agv_runtime.telemetry import payloads
from agv_runtime.telemetry.commands import (
    Command,
    CommandRejected,
    GoalCommand,
    GoalValidator,
    InitialPoseCommand,
    ReleaseCommand,
    StopCommand,
    parse_goal,
    parse_stop,
)
from agv_runtime.telemetry.refusals import RefusalThrottle
from agv_runtime.telemetry.session_config import session_config

_log = logging.getLogger(__name__)

InfoSource = Union[Mapping[str, Any], Callable[[], Mapping[str, Any]]]

LINK_CHECK_PERIOD = 1.0  # s between looks at the routers/peers connected (publisher thread)


class TelemetryError(RuntimeError):
    """The Zenoh session could not be opened (bad endpoint, port in use...): one line."""


class Telemetry:
    """Zenoh telemetry for one robot. Use ``with Telemetry(...) as tel:`` or ``open()``/``close()``.

    ``goal_validator(x, y) -> None | reason`` checks a goal is inside the map and in free
    C-space (see :func:`~agv_runtime.telemetry.commands.map_goal_validator`); without one only
    finiteness is checked. ``info`` is the queryable's reply body (or a callable giving it).
    ``clock`` stamps received commands (the loop's monotonic clock).
    """

    def __init__(
        self,
        cfg: TelemetryConfig,
        *,
        base_dir: Path = Path("."),
        goal_validator: Optional[GoalValidator] = None,
        info: Optional[InfoSource] = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        initial_pose_parser: Optional[Callable[[bytes], Any]] = None,
        background: bool = False,
        wake_per_message: bool = True,
    ):
        self.cfg = cfg
        self.robot_id = cfg.robot_id
        self.prefix = f"agv/{cfg.robot_id}"
        self._base_dir = Path(base_dir)
        self._validator = goal_validator
        # payload -> object with .pose (Pose2D) and .rough (bool|None); raises ValueError(reason).
        self._pose_parser = initial_pose_parser
        # background: puts (JSON encoding + Zenoh) run on a publisher thread; the caller only
        # appends to a bounded buffer (oldest dropped), so the control loop never waits on Zenoh.
        # Payloads may be handed over as zero-argument callables, built on that thread too.
        # wake_per_message=False: the publisher wakes on kick() (the loop: once per tick, after
        # its timed work) or every 0.1 s, never in the middle of a tick.
        self._background = background
        self.wake_per_message = bool(wake_per_message)
        self._outbox: collections.deque = collections.deque(maxlen=256)
        self._wake = threading.Event()
        self._pub_thread: Optional[threading.Thread] = None
        self.outbox_dropped = 0
        self._info = info if info is not None else {}
        self._clock = clock
        self._wall = wall_clock
        self._session: Optional[zenoh.Session] = None
        self._loop: Optional[asyncio.AbstractEventLoop] = None
        self._pubs: dict[str, Any] = {}
        self._entities: list[Any] = []
        self._closed = False
        self._close_lock = threading.Lock()
        self.commands: Optional[asyncio.Queue[Command]] = None
        self._scan_count = 0
        self._last_path_key: Optional[bytes] = None
        self._last_diag: Optional[float] = None
        self.published = 0
        self.publish_errors = 0
        self.accepted = 0
        self.rejected = 0
        # A flooding peer: refusals are logged and answered at a bounded rate (refusals.py), and
        # at most command_queue_size commands wait for the loop, queued or still in flight to
        # it (each in-flight one is a callback on the loop's ready queue).
        self.refusals = RefusalThrottle(_log)  # log lines: 5 per 10 s and command, then a summary
        self._answers = RefusalThrottle(None, window=1.0, burst=50)  # cmd/rejected answers
        self.answers_held_back = 0
        self.links: Optional[tuple[int, int]] = None  # (routers, peers) at the last check_links()
        self.link_changes = 0
        self._in_flight = 0
        self._flight_lock = threading.Lock()

    # ---- lifecycle -------------------------------------------------------------------------
    def open(self, loop: Optional[asyncio.AbstractEventLoop] = None) -> Telemetry:
        """Open the session and declare everything. ``loop`` receives commands (default: the
        running loop; without a loop, commands are refused as "no control loop")."""
        if self._session is not None:
            return self
        if loop is None:
            try:
                loop = asyncio.get_running_loop()
            except RuntimeError:
                loop = None
        self._loop = loop
        if loop is not None:
            self.commands = asyncio.Queue(maxsize=self.cfg.command_queue_size)
        conf = session_config(self.cfg.zenoh, self._base_dir)
        try:
            self._session = zenoh.open(conf)
        except Exception as exc:
            raise TelemetryError(f"cannot open the Zenoh session: {exc}") from None
        register = getattr(threading, "_register_atexit", None)
        if register is not None:
            try:
                register(self.close)
            except RuntimeError:  # interpreter already shutting down
                pass
        try:
            s = self._session
            enc = zenoh.Encoding.APPLICATION_JSON
            for name in ("state", "scan", "path", "diagnostics", "cmd/accepted", "cmd/rejected"):
                self._pubs[name] = s.declare_publisher(f"{self.prefix}/{name}", encoding=enc,
                                                       congestion_control=zenoh.CongestionControl.DROP)
            self._entities.append(s.liveliness().declare_token(f"{self.prefix}/alive"))
            self._entities.append(s.declare_queryable(f"{self.prefix}/info", self._on_info))
            names = ("goal", "stop", "release") + (("initial_pose",) if self._pose_parser is not None else ())
            for name in names:
                self._entities.append(s.declare_subscriber(f"{self.prefix}/cmd/{name}", self._make_cmd_cb(name)))
        except Exception as exc:
            self.close()
            raise TelemetryError(f"cannot declare Zenoh entities under {self.prefix}: {exc}") from None
        if self._background:
            self._pub_thread = threading.Thread(target=self._publisher, name="zenoh-publisher", daemon=True)
            self._pub_thread.start()
        return self

    def _publisher(self) -> None:
        next_links = 0.0
        while not self._closed:
            self._wake.wait(0.1)
            self._wake.clear()
            now = time.monotonic()
            if now >= next_links:
                next_links = now + LINK_CHECK_PERIOD
                self.check_links()
            while self._outbox and not self._closed:
                try:
                    name, body = self._outbox.popleft()
                except IndexError:
                    break
                self._send(name, body)

    def check_links(self) -> Optional[tuple[int, int]]:
        """(routers, peers) this session is connected to now; a change is logged (INFO), so
        a router or peer that restarts shows as lost and back in the log. Zenoh itself
        reconnects to ``connect`` endpoints and re-declares the liveliness token, subscribers
        and publishers on the new link; nothing here has to. The publisher thread calls this
        every ``LINK_CHECK_PERIOD`` s (background mode)."""
        session = self._session
        if session is None or self._closed:
            return None
        try:
            links = (len(list(session.info.routers_zid())), len(list(session.info.peers_zid())))
        except Exception:  # closing under us
            return None
        if links != self.links:
            if self.links is not None:
                was = self.links
                lost = links[0] < was[0] or links[1] < was[1]
                _log.log(logging.WARNING if lost and links == (0, 0) else logging.INFO,
                         "Zenoh: connected to %d router(s), %d peer(s) (was %d, %d)%s", links[0], links[1], was[0],
                         was[1], "; publishing goes on, Zenoh reconnects by itself" if links == (0, 0) else "")
            self.links = links
            self.link_changes += 1
        return links

    def close(self) -> None:
        """Undeclare everything and close the session; idempotent, never raises."""
        with self._close_lock:
            if self._closed or self._session is None:
                self._closed = True
                return
            self._closed = True
            self.refusals.flush(self._clock(), force=True)  # what a flood left unsaid
            self._wake.set()
            if self._pub_thread is not None and self._pub_thread is not threading.current_thread():
                self._pub_thread.join(0.5)
            for ent in reversed(self._entities):
                try:
                    ent.undeclare()
                except Exception:
                    pass
            for pub in self._pubs.values():
                try:
                    pub.undeclare()
                except Exception:
                    pass
            self._entities.clear()
            self._pubs.clear()
            try:
                self._session.close()
            except Exception:
                pass

    def __enter__(self) -> Telemetry:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._session is not None and not self._closed

    # ---- publishing (from the loop; never raises) ----------------------------------------------
    def kick(self) -> None:
        """Wake the publisher thread now (with ``wake_per_message=False``); also logs the
        summary of refusals held back (once per tick from the loop)."""
        self.refusals.flush(self._clock())
        if self._outbox:
            self._wake.set()

    def _put(self, name: str, body: Mapping[str, Any] | Callable[[], Mapping[str, Any]]) -> bool:
        if self._background and threading.current_thread() is not self._pub_thread:
            if self._closed or name not in self._pubs:
                return False
            if len(self._outbox) == self._outbox.maxlen:
                self.outbox_dropped += 1
            self._outbox.append((name, body))
            if self.wake_per_message:
                self._wake.set()
            return True
        return self._send(name, body)

    def _send(self, name: str, body: Mapping[str, Any] | Callable[[], Mapping[str, Any]]) -> bool:
        pub = self._pubs.get(name)
        if pub is None or self._closed:
            return False
        try:
            if callable(body):
                body = body()
            pub.put(json_wire.dumps(body))
            self.published += 1
            return True
        except Exception as exc:
            self.publish_errors += 1
            if self.publish_errors <= 3:
                _log.warning("Zenoh publish on %s/%s failed: %s", self.prefix, name, exc)
            return False

    def publish_state(self, state: Mapping[str, Any] | Callable[[], Mapping[str, Any]]) -> bool:
        """Every tick; build ``state`` with :func:`payloads.state_payload` (or pass a callable
        that does, run on the publisher thread in background mode)."""
        return self._put("state", state)

    def publish_scan(self, scan: Any) -> bool:
        """Publishes every ``scan_decimation``-th call; returns whether this one went out."""
        self._scan_count += 1
        if (self._scan_count - 1) % self.cfg.scan_decimation:
            return False
        return self._put("scan", functools.partial(payloads.scan_payload, self.robot_id, scan, self.cfg.scan_beam_step))

    def publish_path(self, path_xy: Any, key_points_xy: Any, stamp: float, goal: Any = None,
                     force: bool = False) -> bool:
        """Publishes only when the path or key points differ from the last one published."""
        path = np.ascontiguousarray(path_xy if path_xy is not None else np.zeros((0, 2)), dtype=float)
        keys = np.ascontiguousarray(key_points_xy if key_points_xy is not None else np.zeros((0, 2)), dtype=float)
        key = path.tobytes() + b"|" + keys.tobytes() + repr(goal).encode()
        if not force and key == self._last_path_key:
            return False
        ok = self._put("path", functools.partial(payloads.path_payload, self.robot_id, stamp, path, keys, goal))
        if ok:
            self._last_path_key = key
        return ok

    def publish_diagnostics(self, body: Mapping[str, Any] | Callable[[], Mapping[str, Any]], now: float) -> bool:
        """Publishes at most once per ``diagnostics_period`` of ``now`` (loop clock, s). ``body``
        may be a callable (run on the publisher thread in background mode)."""
        if self._last_diag is not None and now - self._last_diag < self.cfg.diagnostics_period:
            return False
        robot_id = self.robot_id

        def build() -> dict:
            return payloads.diagnostics_payload(robot_id, now, body() if callable(body) else body)

        ok = self._put("diagnostics", build)
        if ok:
            self._last_diag = now
        return ok

    # ---- Zenoh callbacks (Zenoh threads) -------------------------------------------------------
    def _on_info(self, query: Any) -> None:
        try:
            body = self._info() if callable(self._info) else self._info
            reply = {"robot_id": self.robot_id, "version": __version__}
            reply.update(dict(body))
            query.reply(query.key_expr, json_wire.dumps(payloads.to_jsonable(reply)),
                        encoding=zenoh.Encoding.APPLICATION_JSON)
        except Exception as exc:
            _log.warning("info query failed: %s", exc)

    def _make_cmd_cb(self, name: str) -> Callable[[Any], None]:
        def callback(sample: Any) -> None:
            try:
                self._on_command(name, sample.payload.to_bytes())
            except Exception as exc:  # a callback must never raise into Zenoh
                _log.warning("command %s failed: %s", name, exc)
        return callback

    def _on_command(self, name: str, data: bytes) -> None:
        now = self._clock()
        try:
            if not self.cfg.accept_commands:
                raise CommandRejected("commands are disabled (telemetry.accept_commands is false)")
            cmd: Command
            if name == "goal":
                x, y, theta = parse_goal(data)
                if self._validator is not None:
                    reason = self._validator(x, y)
                    if reason:
                        raise CommandRejected(reason)
                cmd = GoalCommand(x, y, theta, now)
            elif name == "stop":
                cmd = StopCommand(now, parse_stop(data))
            elif name == "initial_pose":
                assert self._pose_parser is not None
                try:
                    parsed = self._pose_parser(data)
                except ValueError as exc:
                    raise CommandRejected(str(exc)) from None
                p = parsed.pose
                cmd = InitialPoseCommand(float(p.x), float(p.y), float(p.theta), parsed.rough, now)
            else:
                cmd = ReleaseCommand(now)
            loop, queue = self._loop, self.commands
            if loop is None or queue is None or loop.is_closed():
                raise CommandRejected("no control loop is running")
            with self._flight_lock:
                # qsize() from this thread is a benign race (a deque's length): at worst one
                # command more is refused or handed to the loop, which checks again.
                if queue.qsize() + self._in_flight >= self.cfg.command_queue_size:
                    raise CommandRejected("command queue full")
                self._in_flight += 1
            try:
                loop.call_soon_threadsafe(self._enqueue, name, cmd, data)
            except RuntimeError:
                with self._flight_lock:
                    self._in_flight -= 1
                raise
        except CommandRejected as exc:
            self._reject(name, exc.reason, data, now)
        except RuntimeError:  # the loop closed between the check and the call
            self._reject(name, "no control loop is running", data, now)

    @property
    def commands_in_flight(self) -> int:
        """Accepted by a Zenoh callback, not yet in :attr:`commands` (bounded by the queue size)."""
        return self._in_flight

    def _enqueue(self, name: str, cmd: Command, data: bytes) -> None:
        """On the event loop thread."""
        assert self.commands is not None
        with self._flight_lock:
            self._in_flight -= 1
        try:
            self.commands.put_nowait(cmd)
        except asyncio.QueueFull:
            self._reject(name, "command queue full", data, cmd.received_at)
            return
        self.accepted += 1
        body: dict[str, Any] = {"robot_id": self.robot_id, "command": name, "stamp": cmd.received_at,
                                "time": self._wall()}
        if isinstance(cmd, GoalCommand):
            body["goal"] = {"x": cmd.x, "y": cmd.y, "theta": cmd.theta}
        elif isinstance(cmd, InitialPoseCommand):
            body["pose"] = {"x": cmd.x, "y": cmd.y, "theta": cmd.theta, "rough": cmd.rough}
        self._put("cmd/accepted", body)

    def _reject(self, name: str, reason: str, data: bytes, now: float) -> None:
        self.rejected += 1  # from Zenoh threads and the loop: a statistic, races cost a count
        self.refusals.note(name, reason, now)
        if not self._answers.note(name, reason, now):
            self.answers_held_back += 1
            return  # a flood: counted, not answered (the outbox also carries the state)
        self._put("cmd/rejected", {"robot_id": self.robot_id, "command": name, "reason": reason, "stamp": now,
                                   "time": self._wall(), "payload": data[:200].decode("utf-8", "replace")})
