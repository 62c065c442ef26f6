"""Read what replay needs from one recording (one MCAP file, or a rotated series in order).

Topics (agv_runtime/recorder/channels.py): ``/runtime/tick`` (agv.RuntimeTick), ``/lidar/telegram``
(raw telegrams, numbered by ``seq``), ``/can/rx`` (raw received frames, numbered by ``seq``: batches
of ``agv.CanFrames``, or one ``agv.CanFrame`` per message in recordings made before batching),
``/map`` (foxglove.Grid) and the ``run`` metadata (the effective config,
agv_runtime/runtime/run_metadata.py). Only telegrams some tick refers to are kept in memory.

A file without summary and footer (the runtime crashed or the disk filled) cannot be read
with the seeking reader; it is rebuilt with the recorder's :func:`~agv_runtime.recorder.recover`
into a temporary file first and the damage is reported (:attr:`LogContents.notes`).
"""

from __future__ import annotations

import base64
import json
import os
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from agv_runtime.planning.grid_map import GridMap
from agv_runtime.recorder.recover import RecoverError, recover
from agv_runtime.runtime import tick_record as tr

_MAGIC = b"\x89MCAP0\r\n"


class LogError(Exception):
    """The recording cannot be replayed; the message names the file (and topic, seq or byte)."""


@dataclass(frozen=True)
class Telegram:
    seq: int
    raw: bytes
    dialect: str
    stamp: float  # when it was received (s, runtime clock)


@dataclass(frozen=True)
class CanRx:
    seq: int
    arbitration_id: int
    data: bytes
    stamp: float  # receipt time (s, runtime clock)
    extended: bool
    remote: bool
    error: bool


@dataclass
class LogContents:
    files: list[Path]
    ticks: list[tr.TickRecord]
    tick_log_ns: list[int]  # MCAP log time of each tick record
    telegrams: dict[int, Telegram]
    can_rx: list[CanRx]  # in seq order
    grid: Optional[GridMap]
    run_meta: dict[str, str]
    clock_meta: dict[str, str]
    notes: list[str] = field(default_factory=list)  # damage, gaps: shown to the user
    telegrams_total: int = 0
    plans: list[tuple[float, np.ndarray]] = field(default_factory=list)  # (stamp s, path (N, 2)) from /plan

    @property
    def duration_s(self) -> float:
        return 0.0 if len(self.ticks) < 2 else self.ticks[-1].now - self.ticks[0].now


def _readable(path: Path) -> None:
    try:
        with open(path, "rb") as f:
            head = f.read(len(_MAGIC))
    except OSError as exc:
        raise LogError(f"cannot read {path}: {exc.strerror}") from None
    if head != _MAGIC:
        raise LogError(f"{path} is not an MCAP file (bad magic at byte 0)")


def _open_reader(path: Path, notes: list[str], tmp: list[Path]):
    """A seeking reader for ``path``; a damaged file is recovered into a temporary copy."""
    from mcap.reader import make_reader

    f = open(path, "rb")
    try:
        reader = make_reader(f)
        reader.get_summary()  # raises on a missing or garbage footer
        reader.get_header()
        return f, reader
    except Exception:
        f.close()
    fd, name = tempfile.mkstemp(prefix="agv-replay-", suffix=".mcap")
    os.close(fd)
    tmp.append(Path(name))
    try:
        report = recover(path, name)
    except RecoverError as exc:
        raise LogError(str(exc)) from None
    if not report.complete:
        notes.append(f"{path} is truncated (no summary/footer; {report.damage} at byte {report.damage_offset}): "
                     f"replaying the {report.topics.get(tr.TOPIC, 0)} complete ticks recovered "
                     f"(`agv log-recover` writes a repaired copy)")
    f = open(name, "rb")
    reader = make_reader(f)
    return f, reader


def _json(path: Path, topic: str, data: bytes, log_time: int) -> dict:
    try:
        body = json.loads(data)
    except ValueError as exc:
        raise LogError(f"{path}: {topic} message at log time {log_time} ns is not JSON: {exc}") from None
    if not isinstance(body, dict):
        raise LogError(f"{path}: {topic} message at log time {log_time} ns is not a JSON object")
    return body


def _grid(body: dict, thresh: int) -> GridMap:
    nx = int(body["column_count"])
    cells = np.frombuffer(base64.b64decode(body["data"]), dtype=np.int8)
    pos = body["pose"]["position"]
    q = body["pose"]["orientation"]
    yaw = 2.0 * float(np.arctan2(q["z"], q["w"]))
    return GridMap(cells.reshape(-1, nx).copy(), float(body["cell_size"]["x"]), float(pos["x"]), float(pos["y"]),
                   yaw, occupied_thresh=thresh)


def _plan_path(body: dict) -> Optional[np.ndarray]:
    """The ``global_path`` line strip of a /plan foxglove.SceneUpdate (None for a deletion)."""
    for ent in body.get("entities") or []:
        if ent.get("id") == "global_path":
            for line in ent.get("lines") or []:
                pts = line.get("points") or []
                return np.array([[p["x"], p["y"]] for p in pts], dtype=float).reshape(-1, 2)
    return None


def _can_rx(path: Path, body: dict, log_time: int, out: list[CanRx]) -> None:
    """Append the frames of one /can/rx message: an agv.CanFrames batch (``frames``) or, from
    an older recording, a single agv.CanFrame (the frame's fields at the top level)."""
    frames = body.get("frames")
    if frames is None:
        frames = (body,)
    elif not isinstance(frames, list):
        raise LogError(f"{path}: /can/rx message at log time {log_time} ns: 'frames' is not a list")
    try:
        for fr in frames:
            seq = fr.get("seq")
            if seq is None:
                raise LogError(f"{path}: /can/rx frames carry no seq (recorded by a runtime without replay support)")
            out.append(CanRx(int(seq), int(fr["id"]), base64.b64decode(fr["data"]), float(fr["stamp"]),
                             bool(fr.get("extended")), bool(fr.get("remote")), bool(fr.get("error"))))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise LogError(f"{path}: /can/rx message at log time {log_time} ns is not an agv.CanFrames "
                       f"or agv.CanFrame: {type(exc).__name__}: {exc}") from None


def _messages(reader, topics: Sequence[str]) -> Iterator:
    yield from reader.iter_messages(topics=list(topics), log_time_order=True)


def read_log(paths: Sequence[str | Path]) -> LogContents:
    """Read one recording (files in order). Raises :class:`LogError`."""
    files = [Path(p) for p in paths]
    if not files:
        raise LogError("no log file given")
    for p in files:
        _readable(p)
    notes: list[str] = []
    tmp: list[Path] = []
    ticks: list[tr.TickRecord] = []
    tick_ns: list[int] = []
    can_rx: list[CanRx] = []
    plans: list[tuple[int, np.ndarray]] = []
    grid_body: Optional[dict] = None
    run_meta: dict[str, str] = {}
    clock_meta: dict[str, str] = {}
    opened = []
    try:
        for p in files:
            opened.append((p, *_open_reader(p, notes, tmp)))
        # Pass 1: ticks, CAN frames, the map, metadata.
        for p, _, reader in opened:
            for meta in reader.iter_metadata():
                if meta.name == "run" and not run_meta:
                    run_meta = dict(meta.metadata)
                elif meta.name == "clock" and not clock_meta:
                    clock_meta = dict(meta.metadata)
            for _, channel, msg in _messages(reader, [tr.TOPIC, "/can/rx", "/map", "/plan"]):
                topic = channel.topic
                body = _json(p, topic, msg.data, msg.log_time)
                if topic == tr.TOPIC:
                    try:
                        ticks.append(tr.decode(body))
                    except tr.TickRecordError as exc:
                        raise LogError(f"{p}: tick at log time {msg.log_time} ns: {exc}") from None
                    tick_ns.append(msg.log_time)
                elif topic == "/can/rx":
                    _can_rx(p, body, msg.log_time, can_rx)
                elif topic == "/plan":
                    path = _plan_path(body)
                    if path is not None:
                        plans.append((msg.log_time, path))
                elif grid_body is None:
                    grid_body = body
        if not ticks:
            raise LogError(f"{', '.join(map(str, files))}: no {tr.TOPIC} messages "
                           f"(recorded by a runtime without replay support, or nothing was recorded)")
        # Ticks in tick order (log time order already, unless the clock jumped).
        order = sorted(range(len(ticks)), key=lambda i: ticks[i].tick)
        ticks = [ticks[i] for i in order]
        tick_ns = [tick_ns[i] for i in order]
        can_rx.sort(key=lambda c: c.seq)
        wanted = {t.scan.telegram_seq for t in ticks if t.scan is not None}
        # Pass 2: only the telegrams a tick used.
        telegrams: dict[int, Telegram] = {}
        total = 0
        for p, _, reader in opened:
            for _, _channel, msg in _messages(reader, ["/lidar/telegram"]):
                total += 1
                body = _json(p, "/lidar/telegram", msg.data, msg.log_time)
                seq = body.get("seq")
                if seq is None:
                    raise LogError(f"{p}: /lidar/telegram carries no seq (recorded by a runtime without replay support)")
                if int(seq) in wanted:
                    telegrams[int(seq)] = Telegram(int(seq), base64.b64decode(body["data"]),
                                                   str(body.get("dialect", "cola-a")), float(body["stamp"]))
    finally:
        for _, f, _ in opened:
            f.close()
        for t in tmp:
            try:
                t.unlink()
            except OSError:
                pass
    thresh = int(run_meta.get("map_occupied_thresh", 65))
    grid = None
    if grid_body is not None:
        try:
            grid = _grid(grid_body, thresh)
        except (KeyError, ValueError, TypeError) as exc:
            raise LogError(f"{files[0]}: /map message is not a foxglove.Grid of int8 occupancy: {exc}") from None
    offset = int(clock_meta.get("wall_minus_monotonic_ns", 0) or 0)
    plan_list = [((t - offset) * 1e-9, path) for t, path in plans]
    return LogContents(files, ticks, tick_ns, telegrams, can_rx, grid, run_meta, clock_meta, notes, total, plan_list)
