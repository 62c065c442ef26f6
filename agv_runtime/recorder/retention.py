"""Log retention: which of the recorder's files to delete, oldest first, and deleting them.

Two rules (``recorder.retention_bytes``, ``recorder.retention_age``; 0 turns a rule off):

* age: a file whose last write (mtime) is older than ``retention_age`` seconds goes;
* size: while our files together (the one being written included) exceed ``retention_bytes``,
  the oldest goes.

A third, used when the disk is (almost) full: :func:`free_space` deletes oldest first until the
filesystem has the free space asked for. Protected, always: the file the caller is writing and
any file another recorder is writing (its ``flock``, :func:`~agv_runtime.recorder.logdir.is_being_written`).
Only files named like ours (:func:`~agv_runtime.recorder.logdir.own_files`) are ever candidates.

:func:`plan` is pure (files, policy, now and a protection predicate in; a list out); :func:`apply`
and :func:`free_space` do the unlinking and report every deletion.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from agv_runtime.recorder.logdir import LogFile, is_being_written, own_files


@dataclass(frozen=True)
class RetentionPolicy:
    """``max_bytes`` (bytes) and ``max_age`` (s); 0 = no limit."""

    max_bytes: int = 0
    max_age: float = 0.0

    @classmethod
    def from_config(cls, cfg) -> RetentionPolicy:
        return cls(int(cfg.retention_bytes), float(cfg.retention_age))


@dataclass(frozen=True)
class Deletion:
    """One file retention chose (``reason``: "age", "size" or "disk_full"); ``error`` if unlinking failed."""

    name: str
    size: int
    reason: str
    error: Optional[str] = None

    def as_dict(self) -> dict:
        return {"name": self.name, "size": self.size, "reason": self.reason, "error": self.error}


def plan(files: Sequence[LogFile], policy: RetentionPolicy, now: float,
         protected: Callable[[LogFile], bool]) -> list[tuple[LogFile, str]]:
    """The files to delete and why, oldest first. ``files`` oldest first (as
    :func:`~agv_runtime.recorder.logdir.own_files` gives them), ``now`` wall clock (Unix s);
    ``protected(f)`` is asked only about candidates."""
    total = sum(f.size for f in files)
    chosen: list[tuple[LogFile, str]] = []
    spared: set[str] = set()

    def may_go(f: LogFile) -> bool:
        if f.name in spared:
            return False
        if protected(f):
            spared.add(f.name)
            return False
        return True

    if policy.max_age > 0:
        for f in files:
            if now - f.mtime > policy.max_age and may_go(f):
                chosen.append((f, "age"))
                total -= f.size
    if policy.max_bytes > 0:
        gone = {f.name for f, _ in chosen}
        for f in files:
            if total <= policy.max_bytes:
                break
            if f.name in gone or not may_go(f):
                continue
            chosen.append((f, "size"))
            total -= f.size
    chosen.sort(key=lambda fr: fr[0].order)
    return chosen


def _protector(keep: Iterable[Path]) -> Callable[[LogFile], bool]:
    keep_names = {Path(p).name for p in keep}
    return lambda f: f.name in keep_names or is_being_written(f.path)


def _unlink(f: LogFile, reason: str) -> Optional[Deletion]:
    try:
        f.path.unlink()
    except FileNotFoundError:  # someone else pruned it first
        return None
    except OSError as exc:
        return Deletion(f.name, f.size, reason, exc.strerror or str(exc))
    return Deletion(f.name, f.size, reason)


def apply(directory: Path, prefix: str, policy: RetentionPolicy, now: float, keep: Iterable[Path] = (),
          dry_run: bool = False) -> list[Deletion]:
    """Apply the age and size rules to the folder now; the deletions (planned ones with ``dry_run``).
    OSError when the folder cannot be read."""
    files = own_files(directory, prefix)
    chosen = plan(files, policy, now, _protector(keep))
    if dry_run:
        return [Deletion(f.name, f.size, reason) for f, reason in chosen]
    out = []
    for f, reason in chosen:
        d = _unlink(f, reason)
        if d is not None:
            out.append(d)
    return out


def free_space(directory: Path, prefix: str, need_free: int, disk_free: Callable[[Path], int],
               keep: Iterable[Path] = ()) -> list[Deletion]:
    """Delete our oldest unprotected files, one at a time, until ``disk_free(directory) >=
    need_free`` (bytes) or none is left. The free space is measured again after each deletion
    (a file still open elsewhere frees nothing until it is closed)."""
    protect = _protector(keep)
    out: list[Deletion] = []
    failed: set[str] = set()
    while disk_free(directory) < need_free:
        victim = next((f for f in own_files(directory, prefix) if f.name not in failed and not protect(f)), None)
        if victim is None:
            break
        d = _unlink(victim, "disk_full")
        if d is None:
            continue
        out.append(d)
        if d.error is not None:
            failed.add(d.name)
    return out
