"""MCAP recorder: a writer thread behind a bounded queue, small chunks, rotation, fail-safe.

The control loop calls ``record_*`` methods; each only appends a small tuple to a bounded queue
(never blocks; when full the message is dropped and counted per topic). Values are handed over
as they are (they must not be changed afterwards) and turned into JSON on the writer thread.
With ``wake_per_message=False`` (the runtime) a message does not wake the writer: the loop calls
:meth:`McapRecorder.kick` once per tick, after its timed work, so the writer's encoding never
competes with a tick for the GIL (the writer also wakes every ``chunk_max_age / 2``, at most
0.1 s, on its own). The replay inputs
(:data:`~agv_runtime.recorder.channels.ESSENTIAL_TOPICS`: ``/runtime/tick``, raw telegrams and
received CAN frames) may use ``recorder.essential_reserve`` more entries beyond
``recorder.queue_size``, so a burst of other messages never costs replay its inputs. The writer thread turns values
into JSON (:mod:`agv_runtime.recorder.messages`), writes MCAP with the ``mcap`` library and:

* writes raw CAN frames in batches (``agv.CanFrames``): the frames of one direction drained
  in one go (the loop kicks once per tick: one ``/can/rx`` and one ``/can/tx`` message per tick)
  become one message, closed early at :data:`CAN_BATCH_MAX_FRAMES` frames and always before
  housekeeping (chunk flush, rotation) and close, so a frame waits no longer than any other
  message and lands in exactly one file;
* closes a chunk once it holds ``chunk_size`` bytes or its first message is ``chunk_max_age``
  old, flushes (and optionally fsyncs) it, so a crash loses well under a second;
* rotates to a new file past ``max_file_bytes`` or ``max_file_seconds``; every file starts with
  all channels, a ``clock`` metadata record and the map (``/map``, once per file);
* on any write error or when free disk space drops below ``min_free_bytes``, stops recording
  for good, reports it through ``on_alarm(reason)`` (called on the writer thread: marshal it
  to the loop with ``call_soon_threadsafe``) and :attr:`status`, and lets the caller go on.

No method of this class raises into the caller after construction.
"""

from __future__ import annotations

import collections
import enum
import errno
import logging
import os
import shutil
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import IO, Any, Callable, Optional

from mcap.writer import CompressionType, Writer

from agv_runtime import __version__
from agv_runtime.config.sections.recorder import RecorderConfig
from agv_runtime.recorder import messages as msgs
from agv_runtime.recorder.channels import CHANNELS, ESSENTIAL_TOPICS
from agv_runtime.recorder.schemas import schema_bytes

_log = logging.getLogger(__name__)

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_STOP = object()
_MAP = "/map"
_DIRECTION = {"/can/rx": "rx", "/can/tx": "tx"}  # the raw CAN topics, written in batches
_CAN_TOPICS = tuple(_DIRECTION)

CAN_BATCH_MAX_FRAMES = 256
"""A CAN batch message is closed once it holds this many frames (~1 s of traffic; ~30 KB of JSON)."""


class RecorderState(str, enum.Enum):
    DISABLED = "disabled"
    IDLE = "idle"  # constructed, not started
    RECORDING = "recording"
    FAILED = "failed"  # stopped by an error; the alarm says why
    CLOSED = "closed"


@dataclass(frozen=True)
class RecorderStatus:
    state: RecorderState
    file: Optional[str]
    files: int
    messages: int
    dropped: int
    encode_errors: int
    bytes_written: int
    error: Optional[str]
    dropped_by_topic: tuple[tuple[str, int], ...] = ()
    queued: int = 0
    can_frames: int = 0  # raw CAN frames written (in ``messages`` one batch counts once)

    def as_dict(self) -> dict:
        return {"state": self.state.value, "file": self.file, "files": self.files, "messages": self.messages,
                "dropped": self.dropped, "encode_errors": self.encode_errors,
                "bytes_written": self.bytes_written, "error": self.error,
                "dropped_by_topic": dict(self.dropped_by_topic), "queued": self.queued,
                "can_frames": self.can_frames}


def _default_disk_free(path: Path) -> int:
    return shutil.disk_usage(path).free


class McapRecorder:
    """Records the runtime's channels (see :mod:`agv_runtime.recorder.channels`) to ``directory``.

    ``clock`` is the runtime's monotonic clock (s): every ``stamp`` argument is on it, and the
    writer uses it for chunk age and rotation. ``wall_clock`` (Unix s) is read once to map
    stamps to MCAP log times; the offset is stored in each file's ``clock`` metadata.
    ``opener(path)`` and ``disk_free(dir)`` exist so tests can inject a failing disk.
    ``wake_per_message``: wake the writer on every message (default), or only on :meth:`kick`
    and its own poll (the control loop: one wake-up per tick, after the tick).
    ``messages`` counts MCAP messages (a CAN batch once), ``dropped`` and ``dropped_by_topic``
    count what was refused at the queue (every CAN frame singly), ``can_frames`` the frames
    written.
    """

    def __init__(
        self,
        cfg: RecorderConfig,
        directory: str | Path,
        *,
        robot_id: str = "",
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        on_alarm: Optional[Callable[[str], None]] = None,
        opener: Optional[Callable[[Path], IO[bytes]]] = None,
        disk_free: Callable[[Path], int] = _default_disk_free,
        metadata: Optional[dict[str, str]] = None,
        wake_per_message: bool = True,
    ):
        self.cfg = cfg
        self.directory = Path(directory)
        self.robot_id = robot_id
        self._clock = clock
        mono = clock()
        self._offset_ns = int(round((wall_clock() - mono) * 1e9))
        self._on_alarm = on_alarm
        self._opener = opener or (lambda p: open(p, "xb"))
        self._disk_free = disk_free
        self._metadata = dict(metadata or {})
        # Unbounded container, bounded by _put: queue_size for everything, plus
        # essential_reserve for the replay inputs. A deque: append/popleft are atomic and,
        # unlike queue.Queue, take no lock and notify no one.
        self._queue: collections.deque = collections.deque()
        self._wake = threading.Event()
        self.wake_per_message = bool(wake_per_message)
        self._limit = int(cfg.queue_size)
        self._essential_limit = int(cfg.queue_size) + int(getattr(cfg, "essential_reserve", 0))
        self.dropped_by_topic: dict[str, int] = {}
        self._thread: Optional[threading.Thread] = None
        self._state = RecorderState.DISABLED if not cfg.enabled else RecorderState.IDLE
        self._accepting = False
        self._error: Optional[str] = None
        self._lock = threading.Lock()
        self.dropped = 0
        self.messages = 0
        self.encode_errors = 0
        self.can_frames = 0
        self.files: list[Path] = []
        self._bytes_done = 0
        # Writer-thread state.
        self._file: Optional[IO[bytes]] = None
        self._writer: Optional[Writer] = None
        self._channel_ids: dict[str, int] = {}
        self._file_opened_at = 0.0
        self._chunk_since: Optional[float] = None
        self._last_disk_check = -1e18
        self._map_msg: Optional[tuple[int, bytes]] = None
        self._seq = 0
        self._can_batch: dict[str, list[dict]] = {t: [] for t in _CAN_TOPICS}  # frames, in order

    # ---- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        """Start the writer thread (it opens the first file). No-op when disabled."""
        if self._state is not RecorderState.IDLE:
            return
        self._state = RecorderState.RECORDING
        self._accepting = True
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    def close(self, timeout: float = 1.5) -> RecorderStatus:
        """Finish the current file (summary and footer) and stop the thread, within ``timeout``."""
        self._accepting = False
        if self._thread is not None:
            deadline = time.monotonic() + timeout
            self._queue.append(_STOP)
            self._wake.set()
            self._thread.join(max(0.0, deadline - time.monotonic()))
            if self._thread.is_alive():
                _log.warning("MCAP writer did not finish within %.1f s", timeout)
        if self._state is RecorderState.RECORDING or self._state is RecorderState.IDLE:
            self._state = RecorderState.CLOSED
        return self.status

    @property
    def status(self) -> RecorderStatus:
        current = str(self.files[-1]) if self.files else None
        return RecorderStatus(self._state, current, len(self.files), self.messages, self.dropped,
                              self.encode_errors, self._bytes_done, self._error,
                              tuple(sorted(self.dropped_by_topic.items())), len(self._queue), self.can_frames)

    @property
    def recording(self) -> bool:
        return self._accepting

    # ---- what the loop calls (cheap, never raises, never blocks) -----------------------------
    def kick(self) -> None:
        """Wake the writer now (the loop calls it once per tick with ``wake_per_message=False``)."""
        if self._queue:
            self._wake.set()

    def _put(self, topic: str, stamp: float, builder: Optional[Callable[..., dict]], *args: Any) -> bool:
        if not self._accepting:
            return False
        try:
            limit = self._essential_limit if topic in ESSENTIAL_TOPICS else self._limit
            if len(self._queue) >= limit:
                self._drop(topic)
                return False
            self._queue.append((topic, stamp, builder, args))
            if self.wake_per_message:
                self._wake.set()
            return True
        except Exception:  # never into the loop
            self._drop(topic)
            return False

    def _drop(self, topic: str) -> None:
        self.dropped += 1
        self.dropped_by_topic[topic] = self.dropped_by_topic.get(topic, 0) + 1

    def record_lidar_telegram(self, raw: bytes, stamp: float, dialect: str = "cola-a",
                              seq: Optional[int] = None) -> bool:
        """A raw telegram; ``seq`` is its number in the stream (``/runtime/tick`` refers to it)."""
        return self._put("/lidar/telegram", stamp, _lidar, bytes(raw), stamp, dialect, seq)

    def record_can_frame(self, direction: str, msg: Any, stamp: float, seq: Optional[int] = None) -> bool:
        """``direction`` "rx" (from the bus) or "tx" (sent); ``msg`` a ``can.Message``; ``seq``
        its number on that channel."""
        topic = "/can/rx" if direction == "rx" else "/can/tx"
        return self._put(topic, stamp, None, msg, seq)  # no builder: the writer batches it

    def record_tick(self, body: dict | Callable[[], dict], stamp: float) -> bool:
        """``/runtime/tick``: ``body`` from :func:`agv_runtime.runtime.tick_record.encode`, or a
        callable returning it, called on the writer thread (the loop hands over its immutable
        inputs and outputs and builds nothing)."""
        return self._put("/runtime/tick", stamp, _tick, body)

    def record_scan(self, scan: Any) -> bool:
        return self._put("/scan", scan.stamp, _scan, scan)

    def record_pose(self, pose: Any, stamp: float) -> bool:
        """Writes ``/pose`` and ``/tf`` (map -> base_link)."""
        ok = self._put("/pose", stamp, _pose, pose)
        return self._put("/tf", stamp, _tf, pose) and ok

    def set_map(self, grid_map: Any, stamp: float) -> bool:
        """The map: written now and at the start of every later file."""
        return self._put(_MAP, stamp, _grid, grid_map)

    def record_plan(self, path_xy: Any, key_points_xy: Any, stamp: float) -> bool:
        """Global path (N, 2) and key points (K, 2) in the map frame (m); empty path = no plan."""
        return self._put("/plan", stamp, _plan, path_xy, key_points_xy)

    def record_window(self, center_xy: Any, radius: float, stamp: float, subgoal_xy: Any = None) -> bool:
        return self._put("/planning_window", stamp, _window, tuple(center_xy), float(radius),
                         None if subgoal_xy is None else tuple(subgoal_xy))

    def record_tracks(self, tracks: Any, stamp: float, lifetime_s: float = 0.5) -> bool:
        """``/tracks``: the tracker's tracks (a tuple of immutable Track values) estimated at
        ``stamp`` (the scan's time); each drawn entity lives ``lifetime_s`` (s)."""
        return self._put("/tracks", stamp, _tracks, tuple(tracks), float(lifetime_s))

    def record_command(self, cmd: Any, stamp: float, planner_cmd: Any = None, wheels: Any = None,
                       allowed: Optional[bool] = None) -> bool:
        return self._put("/cmd", stamp, _cmd, cmd, stamp, planner_cmd, wheels, allowed)

    def record_wheel_feedback(self, feedback: Any) -> bool:
        return self._put("/wheels", feedback.stamp, _wheels, feedback)

    def record_diagnostics(self, diagnostics: Any, stamp: float) -> bool:
        return self._put("/planner/diagnostics", stamp, _diag, diagnostics, stamp)

    def record_health(self, decision: Any, stamp: float, extra: Optional[dict] = None) -> bool:
        return self._put("/health", stamp, _health, decision, stamp, extra)

    def record_fields(self, fields: Any, stamp: float) -> bool:
        """``/safety/fields``: (entity id, vertices (M, 2) in base_link, violated) per field
        (see :meth:`agv_runtime.control.fields.FieldSet.drawn`)."""
        return self._put("/safety/fields", stamp, _fields, tuple(fields))

    def log(self, level: int, message: str, stamp: float, name: str = "agv", file: str = "", line: int = 0) -> bool:
        """A foxglove.Log line (level: messages.LOG_DEBUG .. LOG_FATAL)."""
        return self._put("/log", stamp, _logline, level, message, name, file, line)

    # ---- writer thread ---------------------------------------------------------------------
    def _t_ns(self, stamp: float) -> int:
        return int(round(stamp * 1e9)) + self._offset_ns

    def _run(self) -> None:
        poll = min(0.1, self.cfg.chunk_max_age / 2.0)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            self._check_disk(force=True)
            self._open_file()
            stop = False
            while not stop:
                self._wake.wait(poll)
                self._wake.clear()  # before draining: a message appended meanwhile wakes us again
                # Drain in batches, housekeeping (chunk age, rotation, disk) between them.
                for _ in range(512):
                    try:
                        item = self._queue.popleft()
                    except IndexError:
                        break
                    if item is _STOP:
                        stop = True
                        break
                    self._write(item)
                else:
                    self._wake.set()  # more queued: go round again at once
                # CAN batches end with the drain: before a chunk flush, a rotation or the end.
                self._write_can_batches()
                if not stop:
                    self._housekeeping()
            self._finish_file()
        except Exception as exc:  # any I/O problem: stop recording, never raise
            self._fail(exc)

    def _write(self, item: tuple) -> None:
        topic, stamp, builder, args = item
        if topic in _DIRECTION:  # a raw CAN frame, for its topic's batch
            self._add_can_frame(topic, stamp, *args)
            return
        t_ns = self._t_ns(stamp)
        try:
            data = msgs.encode(builder(t_ns, *args))
        except Exception as exc:
            self.encode_errors += 1
            if self.encode_errors <= 3:
                _log.warning("MCAP: cannot encode a %s message: %s", topic, exc)
            return
        if topic == _MAP:
            self._map_msg = (t_ns, data)
        self._add(topic, t_ns, data)

    def _add_can_frame(self, topic: str, stamp: float, msg: Any, seq: Optional[int]) -> None:
        try:
            entry = msgs.can_frame_entry(msg, stamp, seq)
        except Exception as exc:
            self.encode_errors += 1
            if self.encode_errors <= 3:
                _log.warning("MCAP: cannot encode a %s frame: %s", topic, exc)
            return
        batch = self._can_batch[topic]
        batch.append(entry)
        if len(batch) >= CAN_BATCH_MAX_FRAMES:
            self._write_can_batch(topic)

    def _write_can_batches(self) -> None:
        for topic in _CAN_TOPICS:
            if self._can_batch[topic]:
                self._write_can_batch(topic)

    def _write_can_batch(self, topic: str) -> None:
        frames = self._can_batch[topic]
        self._can_batch[topic] = []
        t_ns = self._t_ns(frames[0]["stamp"])
        try:
            data = msgs.encode(msgs.can_frames(_DIRECTION[topic], frames, t_ns))
        except Exception as exc:  # not expected (each frame is checked): the batch is lost, counted per frame
            self.encode_errors += len(frames)
            _log.warning("MCAP: cannot encode a %s batch of %d frames: %s", topic, len(frames), exc)
            return
        self._add(topic, t_ns, data)
        self.can_frames += len(frames)

    def _add(self, topic: str, t_ns: int, data: bytes) -> None:
        assert self._writer is not None
        self._writer.add_message(self._channel_ids[topic], log_time=t_ns, publish_time=t_ns, data=data,
                                 sequence=self.messages & 0xFFFFFFFF)
        self.messages += 1
        if self._chunk_since is None:
            self._chunk_since = self._clock()

    def _housekeeping(self) -> None:
        now = self._clock()
        if self._chunk_since is not None and now - self._chunk_since >= self.cfg.chunk_max_age:
            self._flush_chunk()
        self._check_disk()
        assert self._file is not None
        if (self._file.tell() >= self.cfg.max_file_bytes
                or now - self._file_opened_at >= self.cfg.max_file_seconds):
            self._finish_file()
            self._open_file()

    def _flush_chunk(self) -> None:
        assert self._writer is not None and self._file is not None
        self._writer.flush()
        if self.cfg.fsync:
            try:
                os.fsync(self._file.fileno())
            except (AttributeError, OSError, ValueError) as exc:
                if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EIO, errno.EDQUOT):
                    raise
        self._chunk_since = None

    def _check_disk(self, force: bool = False) -> None:
        now = self._clock()
        if not force and now - self._last_disk_check < 1.0:
            return
        self._last_disk_check = now
        free = self._disk_free(self.directory)
        if free < self.cfg.min_free_bytes:
            raise OSError(errno.ENOSPC, f"disk almost full: {free} bytes free in {self.directory}, "
                                        f"recorder.min_free_bytes is {self.cfg.min_free_bytes}")

    def _file_name(self) -> Path:
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        while True:
            self._seq += 1
            p = self.directory / f"{self.cfg.prefix}_{stamp}_{self._seq:03d}.mcap"
            if not p.exists():
                return p

    def _open_file(self) -> None:
        path = self._file_name()
        self._file = self._opener(path)
        self.files.append(path)
        w = Writer(self._file, chunk_size=self.cfg.chunk_size, compression=_COMPRESSION[self.cfg.compression])
        w.start(profile="", library=f"agv-runtime {__version__}")
        schema_ids: dict[str, int] = {}
        self._channel_ids = {}
        for ch in CHANNELS:
            if ch.schema not in schema_ids:
                schema_ids[ch.schema] = w.register_schema(name=ch.schema, encoding="jsonschema",
                                                          data=schema_bytes(ch.schema))
            self._channel_ids[ch.topic] = w.register_channel(topic=ch.topic, message_encoding="json",
                                                             schema_id=schema_ids[ch.schema])
        meta = {"wall_minus_monotonic_ns": str(self._offset_ns), "robot_id": self.robot_id,
                "agv_runtime_version": __version__}
        w.add_metadata("clock", meta)
        if self._metadata:
            w.add_metadata("run", {str(k): str(v) for k, v in self._metadata.items()})
        self._writer = w
        self._file_opened_at = self._clock()
        self._chunk_since = None
        if self._map_msg is not None:
            # Once per file: a viewer opening any one file sees the map.
            self._add(_MAP, max(self._map_msg[0], self._t_ns(self._file_opened_at)), self._map_msg[1])

    def _finish_file(self) -> None:
        if self._writer is None or self._file is None:
            return
        w, f = self._writer, self._file
        self._writer = None
        self._file = None
        w.finish()
        f.flush()
        if self.cfg.fsync:
            try:
                os.fsync(f.fileno())
            except (AttributeError, OSError, ValueError):
                pass
        self._bytes_done += f.tell()
        f.close()

    def _fail(self, exc: BaseException) -> None:
        reason = f"recording stopped: {exc}"
        if isinstance(exc, OSError) and exc.strerror and exc.filename:
            reason = f"recording stopped: {exc.strerror}: {exc.filename}"
        self._accepting = False
        self._error = reason
        self._state = RecorderState.FAILED
        w, f = self._writer, self._file
        self._writer = None
        self._file = None
        if w is not None:
            # With some space left (the min_free_bytes threshold) this leaves a complete file;
            # on a hard write error it fails again, and `agv log-recover` can rebuild the file.
            try:
                w.finish()
            except Exception:
                pass
        if f is not None:
            try:
                self._bytes_done += f.tell()
                f.close()
            except Exception:
                pass
        # Empty the queue so producers see no backlog and memory is released.
        self._queue.clear()
        _log.error("MCAP %s", reason)
        if self._on_alarm is not None:
            try:
                self._on_alarm(reason)
            except Exception:
                _log.exception("recorder alarm callback failed")


# Builders bound at enqueue time; each takes t_ns first (see McapRecorder._write).
def _lidar(t_ns, raw, stamp, dialect, seq):
    return msgs.lidar_telegram(raw, stamp, t_ns, dialect, seq)


def _tick(t_ns, body):
    return msgs.runtime_tick(body() if callable(body) else body, t_ns)


def _scan(t_ns, scan):
    return msgs.laser_scan(scan, t_ns)


def _pose(t_ns, pose):
    return msgs.pose_in_frame(pose, t_ns)


def _tf(t_ns, pose):
    return msgs.frame_transform(pose, t_ns)


def _grid(t_ns, grid_map):
    return msgs.grid(grid_map, t_ns)


def _plan(t_ns, path_xy, key_points_xy):
    return msgs.plan_scene(path_xy, key_points_xy, t_ns)


def _window(t_ns, center, radius, subgoal):
    return msgs.window_scene(center, radius, t_ns, subgoal)


def _tracks(t_ns, tracks, lifetime_s):
    return msgs.tracks_scene(tracks, t_ns, lifetime_s)


def _cmd(t_ns, cmd, stamp, planner_cmd, wheels, allowed):
    return msgs.velocity_command(cmd, stamp, t_ns, planner_cmd, wheels, allowed)


def _wheels(t_ns, fb):
    return msgs.wheel_feedback(fb, t_ns)


def _diag(t_ns, diag, stamp):
    return msgs.planner_diagnostics(diag, stamp, t_ns)


def _health(t_ns, decision, stamp, extra):
    return msgs.health(decision, stamp, t_ns, extra)


def _fields(t_ns, fields):
    return msgs.fields_scene(fields, t_ns)


def _logline(t_ns, level, message, name, file, line):
    return msgs.log_line(level, message, t_ns, name, file, line)


class RecorderLogHandler(logging.Handler):
    """A ``logging`` handler that records each line on ``/log`` (stamp from ``clock``)."""

    _LEVELS = ((logging.CRITICAL, msgs.LOG_FATAL), (logging.ERROR, msgs.LOG_ERROR),
               (logging.WARNING, msgs.LOG_WARNING), (logging.INFO, msgs.LOG_INFO))

    def __init__(self, recorder: McapRecorder, clock: Callable[[], float] = time.monotonic,
                 level: int = logging.INFO):
        super().__init__(level)
        self.recorder = recorder
        self.clock = clock

    def emit(self, record: logging.LogRecord) -> None:
        level = next((fl for pl, fl in self._LEVELS if record.levelno >= pl), msgs.LOG_DEBUG)
        try:
            message = record.getMessage()
        except Exception:
            message = str(record.msg)
        self.recorder.log(level, message, self.clock(), record.name, record.pathname or "", record.lineno or 0)

