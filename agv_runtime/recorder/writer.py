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
* keeps the folder within ``retention_bytes`` / ``retention_age`` (:mod:`.retention`: the oldest
  of its own files first, never the file being written, never another program's file), at
  start, after each rotation and every :data:`RETENTION_PERIOD` s, computed from the folder;
  every deletion is a ``/log`` line, a log record and counted in :attr:`status`;
* when free disk space drops below ``min_free_bytes`` (at least :attr:`McapRecorder.space_floor`,
  the room to finish the open file) deletes its oldest files until there is
  enough; on a write error (a full disk, an I/O error) or when that is not enough it pauses:
  the file is finished if possible (else left truncated, for ``agv log-recover``), what cannot
  be written is counted, ``on_alarm(reason)`` is called once (on the writer thread: marshal it
  to the loop with ``call_soon_threadsafe``), and every ``retry_seconds`` it frees space again
  and tries a new file. The first file after the pause holds a ``gap`` metadata record (start,
  end, seconds, reason, messages lost, the file before it); :attr:`status` and :attr:`health`
  show the pause while it lasts and count the gaps after it.

No method of this class raises into the caller after construction.
"""

from __future__ import annotations

import collections
import contextlib
import enum
import errno
import logging
import os
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any, Optional

from mcap.writer import CompressionType, Writer

from agv_runtime import __version__
from agv_runtime.config.sections.recorder import RecorderConfig
from agv_runtime.recorder import messages as msgs
from agv_runtime.recorder import retention
from agv_runtime.recorder.channels import CHANNELS, ESSENTIAL_TOPICS
from agv_runtime.recorder.logdir import file_name, lock_for_writing
from agv_runtime.recorder.schemas import schema_bytes

_log = logging.getLogger(__name__)

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_STOP = object()
_MAP = "/map"
_DIRECTION = {"/can/rx": "rx", "/can/tx": "tx"}  # the raw CAN topics, written in batches
_CAN_TOPICS = tuple(_DIRECTION)

CAN_BATCH_MAX_FRAMES = 256
"""A CAN batch message is closed once it holds this many frames (~1 s of traffic; ~30 KB of JSON)."""

RETENTION_PERIOD = 10.0
"""Seconds between retention passes while recording (also after every rotation and at start)."""

FILES_KEPT = 4096
""":attr:`McapRecorder.files` holds the paths of this many latest files (28 days at 600 s)."""

RECENT_DELETIONS = 10
"""How many of the latest deletions :attr:`McapRecorder.status` lists."""

_NO_SPACE = (errno.ENOSPC, errno.EDQUOT)
# Room the open file needs to be finished (its last chunk, the summary with every schema again,
# the chunk indexes), so a file is not left truncated for want of a few hundred KB.
_SCHEMA_BYTES = sum(len(schema_bytes(s)) for s in {ch.schema for ch in CHANNELS})
_INDEX_RESERVE = 512 * 1024


class RecorderState(str, enum.Enum):
    DISABLED = "disabled"
    IDLE = "idle"  # constructed, not started
    RECORDING = "recording"
    SUSPENDED = "suspended"  # paused by a write error or a full disk; retrying (the alarm says why)
    FAILED = "failed"  # the writer thread itself broke (a bug): nothing is recorded any more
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
    file_bytes: int = 0  # size of the file being written (at the last housekeeping)
    gaps: int = 0  # pauses that ended (recording resumed in a new file)
    last_gap: Optional[dict] = None  # the latest pause: ended or still going (then "end" is None)
    dropped_in_gap: int = 0  # messages refused or discarded while paused, over all gaps
    retries: int = 0  # failed attempts to resume
    deleted_files: int = 0  # by retention (age, size, full disk)
    deleted_bytes: int = 0
    recent_deletions: tuple[dict, ...] = ()
    retention_bytes: int = 0
    retention_age: float = 0.0

    def as_dict(self) -> dict:
        return {"state": self.state.value, "file": self.file, "files": self.files, "messages": self.messages,
                "dropped": self.dropped, "encode_errors": self.encode_errors,
                "bytes_written": self.bytes_written, "error": self.error,
                "dropped_by_topic": dict(self.dropped_by_topic), "queued": self.queued,
                "can_frames": self.can_frames, "file_bytes": self.file_bytes, "gaps": self.gaps,
                "last_gap": self.last_gap, "dropped_in_gap": self.dropped_in_gap, "retries": self.retries,
                "retention": {"deleted_files": self.deleted_files, "deleted_bytes": self.deleted_bytes,
                              "recent": list(self.recent_deletions), "max_bytes": self.retention_bytes,
                              "max_age_s": self.retention_age}}


def _default_disk_free(path: Path) -> int:
    return shutil.disk_usage(path).free


class McapRecorder:
    """Records the runtime's channels (see :mod:`agv_runtime.recorder.channels`) to ``directory``.

    ``clock`` is the runtime's monotonic clock (s): every ``stamp`` argument is on it, and the
    writer uses it for chunk age and rotation. ``wall_clock`` (Unix s) is read once to map
    stamps to MCAP log times; the offset is stored in each file's ``clock`` metadata.
    ``wall_clock`` is also the "now" of ``retention_age`` (file mtimes are wall clock).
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
        self._wall_clock = wall_clock
        self._policy = retention.RetentionPolicy.from_config(cfg)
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
        # The files opened, oldest first: the last FILES_KEPT (weeks of rotations; a bound, so a
        # service running for months does not grow it); status.files counts all.
        self.files: collections.deque[Path] = collections.deque(maxlen=FILES_KEPT)
        self._files_opened = 0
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
        self._current: Optional[Path] = None  # the file being written
        self._file_bytes = 0
        self._chunk_messages = 0  # messages added since the last flush (lost if the file cannot be finished)
        self._last_retention = -1e18
        self._bytes_at_check = 0
        self._notes: collections.deque = collections.deque(maxlen=100)  # /log lines waiting for a file
        # Pauses: the open one (writer thread), the lines the loop refused meanwhile (loop thread).
        self._gap: Optional[dict] = None
        self._refused_in_gap = 0
        self._retry_at = 0.0
        self._last_gap: Optional[dict] = None
        self.gaps = 0
        self.dropped_in_gap = 0
        self.retries = 0
        self.deleted_files = 0
        self.deleted_bytes = 0
        self._recent_deletions: collections.deque = collections.deque(maxlen=RECENT_DELETIONS)
        self._health = self._health_dict()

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
        if self._state in (RecorderState.RECORDING, RecorderState.IDLE, RecorderState.SUSPENDED):
            self._state = RecorderState.CLOSED
        return self.status

    @property
    def status(self) -> RecorderStatus:
        current = str(self.files[-1]) if self.files else None
        return RecorderStatus(self._state, current, self._files_opened, self.messages, self.dropped,
                              self.encode_errors, self._bytes_done, self._error,
                              tuple(sorted(self.dropped_by_topic.items())), len(self._queue), self.can_frames,
                              self._file_bytes, self.gaps, self._gap_view(),
                              self.dropped_in_gap + self._refused_in_gap, self.retries, self.deleted_files,
                              self.deleted_bytes, tuple(self._recent_deletions), self._policy.max_bytes,
                              self._policy.max_age)

    @property
    def health(self) -> dict:
        """For ``/health`` each tick (cheap: a dict rebuilt only when the state changes; do not
        modify it): ``state``, ``gaps`` (pauses that ended), ``paused_since`` (Unix s, while paused)
        and ``last_gap_s`` (length of the latest pause that ended)."""
        return self._health

    def _health_dict(self) -> dict:
        gap, last = self._gap, self._last_gap
        return {"state": self._state.value, "gaps": self.gaps,
                "paused_since": None if gap is None else gap["start_unix"],
                "last_gap_s": None if last is None else last["seconds"]}

    def _gap_view(self) -> Optional[dict]:
        gap = self._gap
        if gap is not None:
            return {"start_unix": gap["start_unix"], "end_unix": None,
                    "seconds": round(self._clock() - gap["since"], 3), "reason": gap["reason"],
                    "messages_lost": gap["lost"] + self._refused_in_gap, "previous_file": gap["previous_file"],
                    "next_file": None}
        return self._last_gap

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
            if self._gap is not None:
                self._refused_in_gap += 1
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
            self._resume()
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
                    if self._writer is None:  # paused: what was queued before the pause is lost
                        self._gap_lost(1)
                        continue
                    try:
                        self._write(item)
                    except Exception as exc:
                        self._interrupt(exc, lost=1)  # this message too
                else:
                    self._wake.set()  # more queued: go round again at once
                if self._writer is not None:
                    try:
                        # CAN batches end with the drain: before a chunk flush, a rotation or the end.
                        self._write_can_batches()
                        if not stop:
                            self._housekeeping()
                    except Exception as exc:
                        self._interrupt(exc)
                elif not stop and self._clock() >= self._retry_at:
                    self.retries += 1
                    self._resume()
            if self._writer is not None:
                try:
                    self._finish_file()
                except Exception as exc:
                    self._interrupt(exc)
        except Exception as exc:  # a bug in the writer itself: stop recording, never raise
            self._accepting = False
            self._error = f"recorder writer failed: {type(exc).__name__}: {exc}"
            self._state = RecorderState.FAILED
            self._health = self._health_dict()
            self._queue.clear()
            _log.exception("MCAP writer thread failed")
            self._alarm(self._error)

    # ---- pauses: write errors and a full disk -----------------------------------------------
    def _resume(self) -> None:
        """Open a new file (the first one, or after a pause); on failure stay paused."""
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            self._retention_pass(force=True)
            self._check_disk(force=True)
            self._open_file()
        except Exception as exc:
            self._interrupt(exc)
            return
        gap = self._gap
        self._state = RecorderState.RECORDING
        self._error = None
        if gap is not None:
            self.dropped_in_gap += gap["lost"] + self._refused_in_gap
            self._refused_in_gap = 0
            self._last_gap = gap["record"]  # as written into the new file's metadata
            self._gap = None
            self.gaps += 1
        self._health = self._health_dict()
        self._accepting = True
        if gap is not None:
            current = self._current.name if self._current is not None else "a new file"
            try:
                self._note(logging.WARNING,
                           f"MCAP recording resumed in {current} after {gap['record']['seconds']:.1f} s "
                           f"without a log ({gap['reason']}; about {gap['record']['messages_lost']} messages lost)")
            except Exception as exc:
                self._interrupt(exc)

    def _interrupt(self, exc: BaseException, lost: int = 0) -> None:
        """A write, open or disk-space failure: abandon the file, free space, pause, retry later."""
        now = self._clock()
        reason = str(exc)
        if isinstance(exc, OSError) and exc.strerror and exc.filename:
            reason = f"{exc.strerror}: {exc.filename}"
        elif isinstance(exc, OSError) and exc.strerror and not str(exc).startswith("disk almost full"):
            reason = exc.strerror
        first = self._gap is None
        self._accepting = False
        if first:
            self._gap = {"since": now, "start_unix": self._unix(now), "reason": reason, "lost": 0,
                         "previous_file": self.files[-1].name if self.files else None}
        self._state = RecorderState.SUSPENDED
        self._error = f"recording paused: {reason}"
        self._gap_lost(lost + self._abandon_file() + self._discard_queue())
        freed = []
        if isinstance(exc, OSError) and exc.errno in _NO_SPACE:
            freed = self._free_space(self.space_floor)
        # After freeing space try again at once, else every retry_seconds.
        self._retry_at = now if (first and freed) else now + float(self.cfg.retry_seconds)
        self._health = self._health_dict()
        if first:
            text = f"{self._error}; retrying every {self.cfg.retry_seconds:g} s"
            _log.error("MCAP %s", text)
            self._alarm(text)
        else:
            _log.debug("MCAP still paused: %s", reason)

    def _discard_queue(self) -> int:
        """Empty the queue (producers see no backlog, memory is released); keeps a close request."""
        n, stop = 0, False
        while True:
            try:
                item = self._queue.popleft()
            except IndexError:
                break
            if item is _STOP:
                stop = True
            else:
                n += 1
        if stop:
            self._queue.append(_STOP)
        return n

    def _gap_lost(self, n: int) -> None:
        if self._gap is not None:
            self._gap["lost"] += n

    def _abandon_file(self) -> int:
        """Close the file after a failure: finished if the disk takes it, else left truncated.
        Returns the messages that could not be written (the unflushed chunk, pending CAN frames)."""
        lost = sum(len(b) for b in self._can_batch.values())
        self._can_batch = {t: [] for t in _CAN_TOPICS}
        w, f = self._writer, self._file
        self._writer = None
        self._file = None
        self._current = None
        if w is not None:
            try:
                w.finish()  # succeeds on a low-space pause: a complete file
                if f is not None:
                    f.flush()
            except Exception:
                lost += self._chunk_messages  # the file stays truncated; `agv log-recover` rebuilds it
        if f is not None:
            with contextlib.suppress(Exception):
                self._bytes_done += f.tell()
            with contextlib.suppress(Exception):
                f.close()
        self._chunk_messages = 0
        self._file_bytes = 0
        return lost

    def _alarm(self, reason: str) -> None:
        if self._on_alarm is not None:
            try:
                self._on_alarm(reason)
            except Exception:
                _log.exception("recorder alarm callback failed")

    # ---- retention ---------------------------------------------------------------------------
    def _keep(self) -> tuple[Path, ...]:
        """Never deleted: the file being written; while paused, the file the pause ended (the
        newest record of what happened before it)."""
        if self._current is not None:
            return (self._current,)
        return (self.files[-1],) if self.files else ()

    def _retention_pass(self, force: bool = False) -> None:
        now = self._clock()
        if not force and now - self._last_retention < RETENTION_PERIOD:
            return
        self._last_retention = now
        if self._policy.max_bytes <= 0 and self._policy.max_age <= 0:
            return
        try:
            deleted = retention.apply(self.directory, self.cfg.prefix, self._policy, self._wall_clock(),
                                      keep=self._keep())
        except OSError as exc:
            _log.warning("MCAP retention: cannot read %s: %s", self.directory, exc.strerror or exc)
            return
        self._noted_deletions(deleted)

    def _free_space(self, need: int) -> list:
        try:
            deleted = retention.free_space(self.directory, self.cfg.prefix, need, self._disk_free, keep=self._keep())
        except OSError as exc:
            _log.warning("MCAP: cannot free space in %s: %s", self.directory, exc.strerror or exc)
            return []
        self._noted_deletions(deleted)
        return [d for d in deleted if d.error is None]

    def _noted_deletions(self, deleted: list) -> None:
        why = {"age": f"last written more than recorder.retention_age = {self._policy.max_age:g} s ago",
               "size": f"the files exceeded recorder.retention_bytes = {self._policy.max_bytes}",
               "disk_full": f"free disk below the {self.space_floor} bytes the recorder keeps "
                            f"(recorder.min_free_bytes {self.cfg.min_free_bytes})"}
        for d in deleted:
            if d.error is not None:
                self._note(logging.WARNING, f"MCAP retention: cannot delete {d.name}: {d.error}")
                continue
            self.deleted_files += 1
            self.deleted_bytes += d.size
            self._recent_deletions.append({**d.as_dict(), "unix": round(self._wall_clock(), 3)})
            self._note(logging.INFO, f"MCAP retention: deleted {d.name} ({d.size} bytes; {why.get(d.reason, d.reason)})")

    def _note(self, level: int, text: str) -> None:
        """A line for stderr/journal and for ``/log`` (into the open file, else the next one)."""
        _log.log(level, "%s", text)
        fox = {logging.INFO: msgs.LOG_INFO, logging.WARNING: msgs.LOG_WARNING}.get(level, msgs.LOG_ERROR)
        item = ("/log", self._clock(), _logline, (fox, text, "agv.recorder", "", 0))
        if self._writer is not None:
            self._write(item)
        else:
            self._notes.append(item)

    def _unix(self, mono: float) -> float:
        return round(mono + self._offset_ns * 1e-9, 3)

    # ---- writing -----------------------------------------------------------------------------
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
        self._chunk_messages += 1
        if self._chunk_since is None:
            self._chunk_since = self._clock()

    def _housekeeping(self) -> None:
        now = self._clock()
        if self._chunk_since is not None and now - self._chunk_since >= self.cfg.chunk_max_age:
            self._flush_chunk()
        assert self._file is not None
        self._file_bytes = self._file.tell()
        self._check_disk()
        if (self._file_bytes >= self.cfg.max_file_bytes
                or now - self._file_opened_at >= self.cfg.max_file_seconds):
            self._finish_file()
            self._open_file()
            self._retention_pass(force=True)
        else:
            self._retention_pass()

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
        self._chunk_messages = 0

    @property
    def space_floor(self) -> int:
        """Free disk (bytes) the writer keeps: ``min_free_bytes``, at least the room to finish
        the open file (two chunks, the summary's schemas, chunk indexes: ~1.2 MB by default)."""
        return max(int(self.cfg.min_free_bytes), 2 * int(self.cfg.chunk_size) + 2 * _SCHEMA_BYTES + _INDEX_RESERVE)

    def _check_disk(self, force: bool = False) -> None:
        """Below :attr:`space_floor`: delete our oldest files; still below: ENOSPC (a pause)."""
        now = self._clock()
        need = self.space_floor
        # Once a second, and sooner when a quarter of the floor has been written since.
        written = self._bytes_done + self._file_bytes
        if not force and now - self._last_disk_check < 1.0 and written - self._bytes_at_check < need // 4:
            return
        self._last_disk_check = now
        self._bytes_at_check = written
        free = self._disk_free(self.directory)
        if free < need:
            self._free_space(need)
            free = self._disk_free(self.directory)
        if free < need:
            raise OSError(errno.ENOSPC, f"disk almost full: {free} bytes free in {self.directory}, "
                                        f"the recorder keeps {need} (recorder.min_free_bytes "
                                        f"{self.cfg.min_free_bytes})")

    def _file_name(self) -> Path:
        when = datetime.now(UTC)
        while True:
            self._seq += 1
            p = self.directory / file_name(self.cfg.prefix, when, self._seq)
            if not p.exists():
                return p

    def _open_file(self) -> None:
        path = self._file_name()
        f = self._opener(path)
        try:
            lock_for_writing(f)  # marks it "being written" for `agv logs` and other recorders
            w = Writer(f, chunk_size=self.cfg.chunk_size, compression=_COMPRESSION[self.cfg.compression])
            w.start(profile="", library=f"agv-runtime {__version__}")
            schema_ids: dict[str, int] = {}
            channel_ids: dict[str, int] = {}
            for ch in CHANNELS:
                if ch.schema not in schema_ids:
                    schema_ids[ch.schema] = w.register_schema(name=ch.schema, encoding="jsonschema",
                                                              data=schema_bytes(ch.schema))
                channel_ids[ch.topic] = w.register_channel(topic=ch.topic, message_encoding="json",
                                                           schema_id=schema_ids[ch.schema])
            meta = {"wall_minus_monotonic_ns": str(self._offset_ns), "robot_id": self.robot_id,
                    "agv_runtime_version": __version__}
            w.add_metadata("clock", meta)
            if self._metadata:
                w.add_metadata("run", {str(k): str(v) for k, v in self._metadata.items()})
            opened = self._clock()
            if self._gap is not None:
                gap = self._gap
                record = {"start_unix": gap["start_unix"], "end_unix": self._unix(opened),
                          "seconds": round(opened - gap["since"], 3), "reason": gap["reason"],
                          "messages_lost": gap["lost"] + self._refused_in_gap,
                          "previous_file": gap["previous_file"], "next_file": path.name}
                gap["record"] = record
                w.add_metadata("gap", {k: "" if v is None else str(v) for k, v in record.items()})
        except BaseException:
            # Nothing of this file is worth keeping: a header at most.
            with contextlib.suppress(Exception):
                f.close()
            with contextlib.suppress(OSError):
                path.unlink()
            raise
        self._file = f
        self._writer = w
        self._current = path
        self._channel_ids = channel_ids
        self.files.append(path)
        self._files_opened += 1
        self._file_opened_at = opened
        self._chunk_since = None
        self._chunk_messages = 0
        self._file_bytes = 0
        if self._map_msg is not None:
            # Once per file: a viewer opening any one file sees the map.
            self._add(_MAP, max(self._map_msg[0], self._t_ns(self._file_opened_at)), self._map_msg[1])
        while self._notes:
            self._write(self._notes.popleft())

    def _finish_file(self) -> None:
        if self._writer is None or self._file is None:
            return
        w, f = self._writer, self._file
        self._writer = None
        self._file = None
        self._current = None
        try:
            w.finish()
            f.flush()
            if self.cfg.fsync:
                try:
                    os.fsync(f.fileno())
                except (AttributeError, OSError, ValueError):
                    pass
        finally:
            with contextlib.suppress(Exception):
                self._bytes_done += f.tell()
            with contextlib.suppress(Exception):
                f.close()
            self._file_bytes = 0
            self._chunk_messages = 0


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

