"""Log retention and a full-disk-proof recorder.

The plan (which files go) is checked as a pure function; the recorder against a real folder
(age and size rules, other files never touched, the file being written never deleted, a
restart computing retention from the folder), against a size-limited fake disk (an injected
opener that raises ENOSPC once the folder holds ``capacity`` bytes) and, when this machine lets
us mount one (root), against a real 4 MiB tmpfs. No real disk is ever filled.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from agv_runtime.config.sections.recorder import RecorderConfig
from agv_runtime.recorder import McapRecorder, RecorderState, recover, retention
from agv_runtime.recorder.logdir import LogFile, inspect, is_being_written, own_files
from agv_runtime.types import Pose2D, Scan

DAY = 86400.0


def cfg(**kw) -> RecorderConfig:
    base = dict(min_free_bytes=0, fsync=False, retention_bytes=0, retention_age=0.0)
    base.update(kw)
    return RecorderConfig(**base)


def scan_at(stamp: float) -> Scan:
    return Scan.from_ranges(stamp, -2.356194490192345, np.deg2rad(0.5), np.linspace(0.5, 8.0, 541))


def wait_for(cond, timeout: float = 20.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"{what} not met within {timeout} s"
        time.sleep(0.01)


def make_file(d: Path, name: str, size: int, age_s: float = 0.0) -> Path:
    p = d / name
    p.write_bytes(b"\0" * size)
    t = time.time() - age_s
    os.utime(p, (t, t))
    return p


def metadata(path: Path) -> dict:
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def log_lines(path: Path) -> list[str]:
    with open(path, "rb") as f:
        return [json.loads(m.data)["message"] for _, c, m in make_reader(f).iter_messages() if c.topic == "/log"]


# ---------------------------------------------------------------------------------- the plan
def _files(sizes, ages, now=1e9):
    return [LogFile(Path(f"agv_{k}.mcap"), float(k), k, s, now - a) for k, (s, a) in enumerate(zip(sizes, ages))]


def test_plan_deletes_by_age_then_oldest_by_size_and_spares_protected_files():
    now = 1e9
    files = _files([100, 100, 100, 100, 100], [10 * DAY, 8 * DAY, 2 * DAY, DAY, 0.0], now)
    # Age: the two older than 7 days. Size (<= 250): then the next oldest until the total fits.
    chosen = retention.plan(files, retention.RetentionPolicy(250, 7 * DAY), now, lambda f: False)
    assert [(f.seq, r) for f, r in chosen] == [(0, "age"), (1, "age"), (2, "size")]
    # A protected file is never chosen; the size rule moves on to the next one.
    chosen = retention.plan(files, retention.RetentionPolicy(250, 0.0), now, lambda f: f.seq == 0)
    assert [(f.seq, r) for f, r in chosen] == [(1, "size"), (2, "size"), (3, "size")]
    # No limits: nothing.
    assert retention.plan(files, retention.RetentionPolicy(0, 0.0), now, lambda f: False) == []


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 1000), st.floats(0, 30 * DAY), st.booleans()), max_size=30),
       st.integers(0, 5000), st.sampled_from([0.0, DAY, 7 * DAY]))
def test_plan_properties(spec, max_bytes, max_age):
    now = 1e9
    files = _files([s for s, _, _ in spec], [a for _, a, _ in spec], now)
    protected = {f.seq for f, (_, _, p) in zip(files, spec) if p}
    chosen = retention.plan(files, retention.RetentionPolicy(max_bytes, max_age), now, lambda f: f.seq in protected)
    gone = {f.seq for f, _ in chosen}
    assert not gone & protected
    assert len(gone) == len(chosen)
    for f, reason in chosen:
        if reason == "age":
            assert max_age > 0 and now - f.mtime > max_age
    kept = [f for f in files if f.seq not in gone]
    total = sum(f.size for f in kept)
    if max_bytes > 0:
        # Over budget only when every file left is protected or newer than every size victim.
        if total > max_bytes:
            assert all(f.seq in protected for f in kept)
        size_victims = [f for f, r in chosen if r == "size"]
        if size_victims:
            newest = max(f.order for f in size_victims)
            # Oldest first: an unprotected file older than a size victim is gone too.
            assert all(f.seq in protected or f.order > newest for f in kept)
    else:
        assert all(r == "age" for _, r in chosen)


# ---------------------------------------------------------------------------------- the folder
def test_apply_touches_only_own_files_and_never_one_being_written(tmp_path: Path):
    old = 30 * DAY
    own = [make_file(tmp_path, f"agv_20250101T00000{k}Z_00{k}.mcap", 10, old) for k in range(1, 4)]
    others = [make_file(tmp_path, n, 10, old) for n in
              ("agv_20250101T000000Z_001.mcap.bak", "agvx_20250101T000000Z_001.mcap", "agv_x_20250101T000000Z_001.mcap",
               "notes.txt", "agv_20251399T000000Z_001.mcap", "agv_20250101T000000Z_1.mcap")]
    (tmp_path / "agv_20250101T000009Z_009.mcap").mkdir()  # a folder named like ours
    holder = open(own[1], "rb+")
    import fcntl

    fcntl.flock(holder.fileno(), fcntl.LOCK_EX)  # what a recorder in another process holds
    try:
        assert is_being_written(own[1]) and not is_being_written(own[0])
        dry = retention.apply(tmp_path, "agv", retention.RetentionPolicy(0, 7 * DAY), time.time(), dry_run=True)
        assert [d.name for d in dry] == [own[0].name, own[2].name] and all(p.exists() for p in own)
        deleted = retention.apply(tmp_path, "agv", retention.RetentionPolicy(0, 7 * DAY), time.time(), keep=[own[2]])
        assert [(d.name, d.reason) for d in deleted] == [(own[0].name, "age")]
    finally:
        holder.close()
    assert not own[0].exists() and own[1].exists() and own[2].exists()
    assert all(p.exists() for p in others) and (tmp_path / "agv_20250101T000009Z_009.mcap").is_dir()


def test_recorder_applies_retention_at_start_and_logs_each_deletion(tmp_path: Path):
    # A previous run's files: retention is computed from the folder, not from memory.
    stale = make_file(tmp_path, "agv_20250101T000000Z_001.mcap", 1000, age_s=9 * DAY)
    fresh = [make_file(tmp_path, f"agv_20250102T00000{k}Z_001.mcap", 50_000, age_s=DAY) for k in range(3)]
    foreign = make_file(tmp_path, "camera_20250101T000000Z_001.mcap", 10**6, age_s=30 * DAY)
    rec = McapRecorder(cfg(retention_age=7 * DAY, retention_bytes=120_000), tmp_path)
    rec.start()
    wait_for(lambda: rec.status.deleted_files == 2, what="two deletions")
    rec.record_pose(Pose2D(0, 0, 0), time.monotonic())
    status = rec.close()
    assert not stale.exists() and not fresh[0].exists() and fresh[1].exists() and fresh[2].exists()
    assert foreign.exists()
    assert status.deleted_bytes == 51_000
    assert [(d["name"], d["reason"]) for d in status.recent_deletions] == [(stale.name, "age"), (fresh[0].name, "size")]
    assert status.as_dict()["retention"]["deleted_files"] == 2
    lines = log_lines(rec.files[0])
    assert any(stale.name in line and "retention_age" in line for line in lines)
    assert any(fresh[0].name in line and "retention_bytes" in line for line in lines)


def test_size_retention_while_recording_keeps_the_newest_files_and_never_the_current(tmp_path: Path):
    budget = 600_000
    rec = McapRecorder(cfg(retention_bytes=budget, max_file_bytes=64 * 1024, chunk_size=4096, compression="none",
                           chunk_max_age=0.05), tmp_path)
    rec.start()
    t = time.monotonic()
    k = 0
    # Each file starts with the schemas (~170 KB uncompressed): the budget holds about 3 files.
    while len(rec.files) < 9:
        rec.record_scan(scan_at(t + 0.02 * k))
        k += 1
        time.sleep(0.002)
        assert time.monotonic() - t < 60, "no rotations"
    rec.close()
    left = [f.name for f in own_files(tmp_path, "agv")]
    names = [p.name for p in rec.files]
    assert left == names[len(names) - len(left):], "the survivors are the newest files"
    assert rec.files[-1].name in left
    assert sum(f.size for f in own_files(tmp_path, "agv")) <= budget + 2 * 256 * 1024  # + the last, still growing
    assert rec.status.deleted_files == len(names) - len(left) > 0


# ---------------------------------------------------------------------------------- full disk
class LimitedDisk:
    """A disk of ``capacity`` bytes over a real folder: every file in it counts; a write that does
    not fit writes what fits and raises ENOSPC, as a full filesystem does."""

    def __init__(self, directory: Path, capacity: int):
        self.directory, self.capacity = directory, capacity
        self.enospc = 0

    def used(self) -> int:
        return sum(p.stat().st_size for p in self.directory.iterdir() if p.is_file())

    def free(self, _path=None) -> int:
        return max(0, self.capacity - self.used())

    def opener(self, path: Path):
        return LimitedFile(self, path)


class LimitedFile(io.IOBase):  # not RawIOBase: mcap would wrap that in a buffer of its own
    def __init__(self, disk: LimitedDisk, path: Path):
        self.disk = disk
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)

    def writable(self):
        return True

    def write(self, b):
        b = bytes(b)
        room = self.disk.free()
        if len(b) > room:
            if room:
                os.write(self.fd, b[:room])
            self.disk.enospc += 1
            raise OSError(errno.ENOSPC, "No space left on device")
        os.write(self.fd, b)
        return len(b)

    def tell(self):
        return os.lseek(self.fd, 0, os.SEEK_CUR)

    def fileno(self):
        return self.fd

    def close(self):
        if not self.closed:
            os.close(self.fd)
        super().close()


class FakeClock:
    def __init__(self, t: float = 1000.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def _feed_until(rec: McapRecorder, cond, timeout: float = 60.0, clock: FakeClock | None = None,
                lockstep: bool = False, pace: float = 0.0) -> int:
    """Scans into the recorder until ``cond()``. ``lockstep``: wait for the writer to take each
    one (so the disk checks of ``clock`` happen at known intervals); ``pace``: s between scans."""
    t = time.monotonic()
    k = 0
    while not cond():
        before = rec.status.messages
        stamp = clock() if clock is not None else t + 0.02 * k
        ok = rec.record_scan(scan_at(stamp))
        k += 1
        if lockstep and ok:
            wait_for(lambda before=before: rec.status.messages > before or not rec.recording, what="the writer")
        elif pace > 0.0:
            time.sleep(pace)
        elif k % 4 == 0:
            time.sleep(0.002)
        if clock is not None:
            clock.t += 0.05
        assert time.monotonic() - t < timeout, "condition not reached"
    return k


def _check_gap_chain(directory: Path, rec: McapRecorder) -> int:
    """Every surviving file after a pause names the file before it; returns the files with a gap."""
    with_gap = 0
    names = [p.name for p in rec.files]
    for f in own_files(directory, "agv"):
        info = inspect(f.path)
        if info.gap is not None:
            with_gap += 1
            prev = info.gap["previous_file"]
            assert prev in names and names.index(prev) == names.index(f.name) - 1
            assert info.gap["reason"] and float(info.gap["seconds"]) >= 0.0
    return with_gap


def _small_files(**kw) -> RecorderConfig:
    return cfg(**{"max_file_bytes": 128 * 1024, "chunk_size": 4096, "compression": "none", "chunk_max_age": 0.05,
                  **kw})


def test_low_disk_deletes_the_oldest_files_before_anything_is_lost(tmp_path: Path):
    d = tmp_path / "logs"
    d.mkdir()
    foreign = make_file(d, "README.txt", 1000)
    disk = LimitedDisk(d, 2_000_000)
    alarms = []
    clock = FakeClock()
    rec = McapRecorder(_small_files(retry_seconds=0.2), d, opener=disk.opener, disk_free=disk.free,
                       on_alarm=alarms.append, clock=clock)
    floor = rec.space_floor
    assert floor < 1_000_000  # min_free_bytes 0: the room to finish a file
    rec.start()
    # The disk is checked every second of the recorder's clock: 20 scans (~110 KB) apart here.
    _feed_until(rec, lambda: rec.status.deleted_files >= 4, clock=clock, lockstep=True)
    status = rec.close()
    assert disk.enospc == 0 and not alarms and status.gaps == 0 and status.dropped_in_gap == 0
    assert disk.free() >= 0 and foreign.exists()
    assert all(x["reason"] == "disk_full" for x in status.recent_deletions)
    left = [f.name for f in own_files(d, "agv")]
    names = [p.name for p in rec.files]
    assert left == names[len(names) - len(left):]  # the oldest went first
    assert all(inspect(f.path).finished for f in own_files(d, "agv"))


def test_a_write_that_hits_a_full_disk_costs_a_truncated_file_and_old_files_not_the_recording(tmp_path: Path):
    d = tmp_path / "logs"
    d.mkdir()
    disk = LimitedDisk(d, 50_000_000)
    alarms = []
    clock = FakeClock()  # never advanced after the fill: no periodic disk check sees it coming
    rec = McapRecorder(_small_files(retry_seconds=0.2), d, opener=disk.opener, disk_free=disk.free,
                       on_alarm=alarms.append, clock=clock)
    rec.start()
    # Into the 6th file, past its first chunk (the schemas), so the cut file holds something.
    _feed_until(rec, lambda: len(rec.files) >= 6 and rec.status.file_bytes > 100_000, clock=clock, lockstep=True)
    before = list(rec.files)
    make_file(d, "ballast.bin", disk.free() - 20_000)  # another program takes the disk
    _feed_until(rec, lambda: rec.status.gaps >= 1, lockstep=True)
    n = rec.status.messages
    _feed_until(rec, lambda: rec.status.messages >= n + 5, lockstep=True)
    status = rec.close()
    assert disk.enospc >= 1 and len(alarms) == 1 and "No space left on device" in alarms[0]
    assert status.dropped_in_gap >= 1  # at least the message whose write failed
    gap = status.last_gap
    cut = d / gap["previous_file"]
    assert cut.exists() and cut.name == before[-1].name
    info = inspect(cut)
    assert not info.finished and info.damage_offset is not None  # `agv log-recover` material
    assert recover(cut, tmp_path / "rebuilt.mcap").channels > 0
    assert [x["reason"] for x in status.recent_deletions] and status.deleted_files >= 1
    deleted = {x["name"] for x in status.recent_deletions}
    assert deleted == {p.name for p in before[:len(deleted)]}  # the oldest ones
    assert metadata(d / gap["next_file"])["gap"]["previous_file"] == cut.name
    assert inspect(rec.files[-1]).finished
    assert _check_gap_chain(d, rec) == 1


def test_a_disk_full_of_other_files_pauses_until_space_returns(tmp_path: Path):
    d = tmp_path / "logs"
    d.mkdir()
    disk = LimitedDisk(d, 2_000_000)
    ballast = make_file(d, "ballast.bin", 1_700_000)
    alarms = []
    rec = McapRecorder(_small_files(retry_seconds=0.1, max_file_bytes=10**6), d, opener=disk.opener,
                       disk_free=disk.free, on_alarm=alarms.append)
    rec.start()
    _feed_until(rec, lambda: bool(alarms))
    first = rec.files[0] if rec.files else None
    wait_for(lambda: rec.status.retries >= 3, what="several retries")
    status = rec.status
    assert status.state is RecorderState.SUSPENDED and not rec.recording and len(alarms) == 1
    assert rec.health["state"] == "suspended" and rec.health["paused_since"] is not None
    assert ballast.exists() and (first is None or first.exists())  # ours: the newest is kept; theirs: never touched
    assert rec.record_pose(Pose2D(3, 0, 0), time.monotonic()) is False  # lost: /pose and /tf
    ballast.unlink()
    wait_for(lambda: rec.recording, what="resume")
    rec.record_pose(Pose2D(7, 0, 0), time.monotonic())
    status = rec.close()
    assert status.gaps == 1 and len(alarms) == 1 and rec.health["gaps"] == 1
    gap = metadata(rec.files[-1])["gap"]
    assert gap["previous_file"] == ("" if first is None or first == rec.files[-1] else first.name)
    assert "disk almost full" in gap["reason"] or "No space left on device" in gap["reason"]
    assert float(gap["seconds"]) >= 0.3 and int(gap["messages_lost"]) >= 2
    assert any("resumed" in line for line in log_lines(rec.files[-1]))


def _can_mount_tmpfs() -> bool:
    return os.geteuid() == 0 and shutil.which("mount") is not None and shutil.which("umount") is not None


@pytest.fixture
def tmpfs(tmp_path: Path):
    if not _can_mount_tmpfs():
        pytest.skip("mounting a tmpfs needs root (the fake-disk tests above cover the same logic)")
    mnt = tmp_path / "tmpfs"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m,mode=0755", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        if subprocess.run(["umount", str(mnt)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


@pytest.mark.timeout(120)
def test_a_real_tmpfs_filling_up(tmpfs: Path, capsys):
    """On a 4 MiB tmpfs: first our oldest files make room (no pause); then another program fills
    the disk: the recorder pauses, and resumes in a new file, with the gap, once space returns."""
    from agv_runtime.cli import main

    alarms = []
    rec = McapRecorder(cfg(max_file_bytes=256 * 1024, chunk_size=8192, compression="none", chunk_max_age=0.05,
                           retry_seconds=0.2), tmpfs, on_alarm=alarms.append)
    rec.start()
    _feed_until(rec, lambda: rec.status.deleted_files >= 2, timeout=90, pace=0.004)
    assert rec.status.gaps == 0 and not alarms
    # Another program takes every byte left, again and again, until the recorder has to pause.
    ballast = open(tmpfs / "ballast.bin", "wb", buffering=0)

    def fill() -> None:
        with contextlib.suppress(OSError):
            while True:
                ballast.write(b"\0" * 65536)

    deadline = time.monotonic() + 60
    while not alarms:
        fill()
        rec.record_scan(scan_at(time.monotonic()))
        time.sleep(0.01)
        assert time.monotonic() < deadline, "the recorder never paused"
    ballast.close()
    (tmpfs / "ballast.bin").unlink()
    wait_for(lambda: rec.recording, what="resume")
    _feed_until(rec, lambda: rec.status.messages > 0 and rec.status.file_bytes > 20_000, timeout=30)
    status = rec.close()
    assert status.gaps >= 1 and len(alarms) >= 1
    assert status.deleted_files >= 2
    left = [f.name for f in own_files(tmpfs, "agv")]
    names = [p.name for p in rec.files]
    assert left and left == names[len(names) - len(left):]
    assert _check_gap_chain(tmpfs, rec) >= 1
    assert inspect(rec.files[-1]).finished
    assert main(["logs", "list", "--dir", str(tmpfs), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    states = {r["name"]: r["state"] for r in out["files"]}
    assert states[rec.files[-1].name] == "finished"
    assert set(states.values()) <= {"finished", "truncated"}
    assert any(r["gap"] is not None for r in out["files"])


@pytest.mark.timeout(120)
def test_the_runtime_drives_on_through_a_full_disk_and_health_shows_the_pause(tmpfs: Path):
    """The composed runtime (`agv run`'s RuntimeApp) with its log folder on a tmpfs that another
    program fills: ticks and wheel commands go on, diagnostics and /health show the pause, and
    recording resumes in a new file (with the gap) once the space is back."""
    import asyncio

    from tests.runtime_rig import AppRig
    from tests.runtime_rig import wait_for as await_for

    async def main():
        async with AppRig(tmpfs, "recorder.retry_seconds=0.2", "recorder.min_free_bytes=0",
                          "mission.goal=[14.0, 8.0]") as rig:
            assert await await_for(lambda: rig.app.recorder is not None and rig.app.recorder.status.messages > 200, 30)
            rec = rig.app.recorder
            ballast = open(tmpfs / "ballast.bin", "wb", buffering=0)
            with contextlib.suppress(OSError):
                while True:
                    ballast.write(b"\0" * 65536)
            assert await await_for(lambda: rec.status.state is RecorderState.SUSPENDED, 20)
            ticks, t_pause = len(rig.reports), time.monotonic()
            assert await await_for(lambda: len(rig.reports) >= ticks + 10, 20)  # the loop goes on: 20 Hz in sim.yaml
            # The pause lasts at least a second (the gap's length is checked below): a lower bound
            # that load can only lengthen.
            await asyncio.sleep(max(0.0, 1.0 - (time.monotonic() - t_pause)))
            paused = rig.app.diagnostics()["recorder"]
            assert paused["state"] == "suspended" and paused["last_gap"]["end_unix"] is None
            assert rec.health["state"] == "suspended" and rec.health["paused_since"] is not None
            ballast.close()
            (tmpfs / "ballast.bin").unlink()
            assert await await_for(lambda: rec.recording, 20)
            n = rec.status.messages
            assert await await_for(lambda: rec.status.messages > n + 100, 20)
        return rig

    rig = asyncio.run(main())
    files = rig.app.recorder.files
    # The first file is finished or, when the other program took the last byte first, truncated.
    assert len(files) == 2 and files[0].exists() and inspect(files[1]).finished
    gap = metadata(files[1])["gap"]
    assert gap["previous_file"] == files[0].name and float(gap["seconds"]) >= 1.0
    with open(files[1], "rb") as f:
        healths = [json.loads(m.data) for _, c, m in make_reader(f).iter_messages() if c.topic == "/health"]
    assert healths and all(h["recorder"]["gaps"] == 1 and h["recorder"]["state"] == "recording" for h in healths)
    assert healths[0]["recorder"]["last_gap_s"] == pytest.approx(float(gap["seconds"]))
