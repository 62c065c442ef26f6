"""The recorder's log folder as it is on disk: which files are ours, their sizes, spans and state.

Everything here is computed from the folder, never from a running recorder's memory, so a
restarted recorder, `agv logs` and the retention pass all see the same thing.

* Ours: ``<prefix>_<UTC yyyymmddThhmmssZ>_<seq>.mcap`` exactly (:func:`own_files`); any other
  file in the folder is never touched.
* Oldest first: by the UTC stamp in the name, then ``seq`` (the writer's open order).
* Being written: the recorder holds an exclusive ``flock`` on the file it writes
  (:func:`lock_for_writing`); :func:`is_being_written` probes it from any process, and the lock
  goes away with the process, so a file a crash left behind is not "being written".
* Spans and state (:func:`inspect`): the MCAP records are walked by their length prefixes
  (chunks are skipped, never decompressed): start/end log time, a footer (finished) or the byte
  offset where the file stops (truncated: a crash or a full disk), the ``gap`` metadata the
  writer puts into the first file after an interruption, the ``recovered`` metadata of a file
  rebuilt by ``agv log-recover``.

Times: MCAP log times are wall clock (Unix ns); ``mtime`` is the file's modification time (Unix s).
"""

from __future__ import annotations

import errno
import fcntl
import os
import re
import struct
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Optional

MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER = 0x02
_OP_MESSAGE = 0x05
_OP_CHUNK = 0x06
_OP_STATISTICS = 0x0B
_OP_METADATA = 0x0C
_OP_METADATA_INDEX = 0x0D
_OP_DATA_END = 0x0F
_FOOTER_RECORD = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, crc
_STAMP_FORMAT = "%Y%m%dT%H%M%SZ"


class LogDirError(Exception):
    """The folder cannot be used (missing, not a folder, unreadable): one line for the user."""


@dataclass(frozen=True)
class LogFile:
    """One of the recorder's files: ``stamp`` is the UTC time in its name (Unix s), ``seq`` its
    number, ``size`` bytes, ``mtime`` the last modification (Unix s)."""

    path: Path
    stamp: float
    seq: int
    size: int
    mtime: float

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def order(self) -> tuple:
        return (self.stamp, self.seq, self.path.name)


def file_name(prefix: str, when_utc: datetime, seq: int) -> str:
    """The name the writer gives its ``seq``-th file opened at ``when_utc``."""
    return f"{prefix}_{when_utc.strftime(_STAMP_FORMAT)}_{seq:03d}.mcap"


def name_pattern(prefix: str) -> re.Pattern:
    return re.compile(rf"^{re.escape(prefix)}_(\d{{8}}T\d{{6}}Z)_(\d{{3,}})\.mcap$")


def check_dir(directory: Path) -> None:
    """LogDirError unless ``directory`` is a readable folder."""
    if not directory.exists():
        raise LogDirError(f"{directory}: no such folder")
    if not directory.is_dir():
        raise LogDirError(f"{directory}: not a folder")
    if not os.access(directory, os.R_OK | os.X_OK):
        raise LogDirError(f"{directory}: cannot read the folder (permission denied)")


def scan(directory: Path, prefix: str) -> tuple[list[LogFile], list[Path]]:
    """(our files oldest first, every other entry of the folder). OSError if unreadable."""
    pat = name_pattern(prefix)
    ours: list[LogFile] = []
    others: list[Path] = []
    with os.scandir(directory) as it:
        for entry in it:
            m = pat.match(entry.name)
            if m is None or not entry.is_file(follow_symlinks=False):
                others.append(Path(entry.path))
                continue
            try:
                st = entry.stat(follow_symlinks=False)
                stamp = datetime.strptime(m.group(1), _STAMP_FORMAT).replace(tzinfo=UTC).timestamp()
            except FileNotFoundError:  # deleted meanwhile (another pruner)
                continue
            except ValueError:  # digits that are no date (e.g. month 13): not a name the writer gives
                others.append(Path(entry.path))
                continue
            ours.append(LogFile(Path(entry.path), stamp, int(m.group(2)), st.st_size, st.st_mtime))
    ours.sort(key=lambda f: f.order)
    others.sort()
    return ours, others


def own_files(directory: Path, prefix: str) -> list[LogFile]:
    """Our files in ``directory``, oldest first."""
    return scan(directory, prefix)[0]


def lock_for_writing(f: IO[bytes]) -> bool:
    """Take the exclusive lock that marks ``f`` as being written (released when it is closed).
    False when the file has no descriptor (a test's fake file) or the filesystem has no locks."""
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except (AttributeError, OSError, ValueError):
        return False


def is_being_written(path: Path) -> bool:
    """True while some recorder (this process or another) holds the file's write lock."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError as exc:
        return exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN)
    finally:
        os.close(fd)  # closing drops the shared lock too
    return False


@dataclass
class FileInfo:
    """What :func:`inspect` found. ``start_ns``/``end_ns``: first and last message log time
    (wall clock, Unix ns; None without messages); ``messages`` only for a finished file (from its
    statistics); ``damage_offset``: where a file without footer stops being readable;
    ``gap``/``recovered``: those metadata records, if present."""

    finished: bool = False
    start_ns: Optional[int] = None
    end_ns: Optional[int] = None
    messages: Optional[int] = None
    chunks: int = 0
    damage_offset: Optional[int] = None
    error: Optional[str] = None
    gap: Optional[dict] = None
    recovered: Optional[dict] = None
    metadata_names: list[str] = field(default_factory=list)

    def _span(self, t0: Optional[int], t1: Optional[int]) -> None:
        if t0 is not None and t0 > 0:
            self.start_ns = t0 if self.start_ns is None else min(self.start_ns, t0)
        if t1 is not None and t1 > 0:
            self.end_ns = t1 if self.end_ns is None else max(self.end_ns, t1)


class _Truncated(Exception):
    pass


def _read_exact(f, n: int) -> bytes:
    b = f.read(n)
    if len(b) != n:
        raise _Truncated()
    return b


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    pos += 4
    return buf[pos:pos + n].decode("utf-8", "replace"), pos + n


def _metadata(content: bytes) -> tuple[str, dict]:
    name, pos = _string(content, 0)
    (total,) = struct.unpack_from("<I", content, pos)
    pos += 4
    end = pos + total
    out = {}
    while pos < end:
        k, pos = _string(content, pos)
        v, pos = _string(content, pos)
        out[k] = v
    return name, out


def _note_metadata(info: FileInfo, name: str, values: dict) -> None:
    info.metadata_names.append(name)
    if name == "gap":
        info.gap = values
    elif name == "recovered":
        info.recovered = values


def _footer(f, size: int) -> Optional[int]:
    """summary_start of a complete file (footer + closing magic), else None."""
    if size < 2 * len(MAGIC) + _FOOTER_RECORD:
        return None
    f.seek(size - len(MAGIC) - _FOOTER_RECORD)
    tail = f.read(_FOOTER_RECORD + len(MAGIC))
    if tail[-len(MAGIC):] != MAGIC or tail[0] != _OP_FOOTER or struct.unpack_from("<Q", tail, 1)[0] != 20:
        return None
    return struct.unpack_from("<Q", tail, 9)[0]


def _walk_summary(f, info: FileInfo, summary_start: int, size: int) -> bool:
    """Statistics and metadata of a finished file from its summary section; False if it has none."""
    if not 0 < summary_start < size:
        return False
    f.seek(summary_start)
    end = size - len(MAGIC) - _FOOTER_RECORD
    found = False
    while f.tell() < end:
        op, length = struct.unpack("<BQ", _read_exact(f, 9))
        if op == _OP_STATISTICS:
            body = _read_exact(f, length)
            count, = struct.unpack_from("<Q", body, 0)
            t0, t1 = struct.unpack_from("<QQ", body, 8 + 2 + 4 + 4 + 4 + 4)
            info.messages = count
            info._span(t0 if count else None, t1 if count else None)
            found = True
        elif op == _OP_METADATA_INDEX:
            body = _read_exact(f, length)
            offset, rec_len = struct.unpack_from("<QQ", body, 0)
            here = f.tell()
            f.seek(offset)
            rop, rlen = struct.unpack("<BQ", _read_exact(f, 9))
            if rop == _OP_METADATA:
                _note_metadata(info, *_metadata(_read_exact(f, rlen)))
            f.seek(here)
        else:
            f.seek(length, os.SEEK_CUR)
    return found


def _walk_data(f, info: FileInfo, size: int) -> None:
    """Every record from the start (chunks skipped by length); stops at the data end or damage."""
    f.seek(len(MAGIC))
    while True:
        pos = f.tell()
        if pos == size:
            info.damage_offset = pos
            info.error = "ends without a footer"
            return
        try:
            op, length = struct.unpack("<BQ", _read_exact(f, 9))
            if pos + 9 + length > size:
                raise _Truncated()
            if op == _OP_CHUNK:
                t0, t1 = struct.unpack("<QQ", _read_exact(f, 16))
                f.seek(length - 16, os.SEEK_CUR)
                info.chunks += 1
                info._span(t0, t1)
            elif op == _OP_MESSAGE:
                head = _read_exact(f, 14)
                t = struct.unpack_from("<Q", head, 6)[0]
                f.seek(length - 14, os.SEEK_CUR)
                info._span(t, t)
            elif op == _OP_METADATA:
                _note_metadata(info, *_metadata(_read_exact(f, length)))
            elif op == _OP_DATA_END:
                if not info.finished:  # all data is there; the summary or the footer is not
                    info.damage_offset = f.tell() + length
                    info.error = "no summary or footer after the data"
                return
            else:
                f.seek(length, os.SEEK_CUR)
        except (_Truncated, struct.error):
            info.damage_offset = pos
            info.error = f"truncated record at byte {pos}"
            return


def inspect(path: Path) -> FileInfo:
    """Span, state and markers of one MCAP file; never raises for a damaged file (OSError if
    it cannot be opened)."""
    info = FileInfo()
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if f.read(len(MAGIC)) != MAGIC:
            info.damage_offset = 0
            info.error = "not an MCAP file (bad magic at byte 0)" if size else "empty file"
            return info
        summary_start = _footer(f, size)
        if summary_start is not None:
            info.finished = True
            try:
                if _walk_summary(f, info, summary_start, size):
                    return info
            except (_Truncated, struct.error):
                pass
            # A footer without usable statistics: take the data section instead.
            info.start_ns = info.end_ns = None
            info.metadata_names.clear()
            info.gap = info.recovered = None
        _walk_data(f, info, size)
        if info.finished:
            info.damage_offset = None
            info.error = None
    return info
