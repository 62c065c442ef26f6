"""MCAP recorder: every channel with Foxglove schema names and valid JSON, chunk bounds,
crash loss <= 1 s and recovery, rotation by size and time, write errors never raise."""

from __future__ import annotations

import base64
import dataclasses
import errno
import io
import json
import logging
import shutil
import threading
import time
from pathlib import Path

import can
import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.exceptions import McapError
from mcap.reader import make_reader

from agv_runtime.cli import main as cli_main
from agv_runtime.config.sections.recorder import RecorderConfig
from agv_runtime.config.sections.safety import SafetyConfig
from agv_runtime.control.fields import FieldSet
from agv_runtime.control.safety import SafetyInputs, SafetySupervisor
from agv_runtime.perception import Track
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.recorder import CHANNELS, McapRecorder, RecorderLogHandler, RecorderState, recover
from agv_runtime.recorder import messages as msgs
from agv_runtime.recorder.schemas import schema_bytes, schema_json
from agv_runtime.recorder.writer import CAN_BATCH_MAX_FRAMES
from agv_runtime.runtime import tick_record
from agv_runtime.runtime.core import GoalRequest
from agv_runtime.types import Pose2D, Scan, VelocityCommand

FOXGLOVE_DIR = Path(__file__).resolve().parents[1] / "agv_runtime" / "recorder" / "schemas" / "foxglove"


@dataclasses.dataclass(frozen=True)
class Feedback:  # the shape of agv_runtime.drivers.cia402's WheelFeedback
    stamp: float
    left_rad_s: float
    right_rad_s: float
    left_pos_rad: float
    right_pos_rad: float
    state: str
    fault: object


@dataclasses.dataclass(frozen=True)
class Diag:  # planner diagnostics are a dataclass with numpy fields
    status: str
    subgoal_index: int
    r_win: float
    window: np.ndarray


class FakeClock:
    def __init__(self, t: float = 1000.0):
        self.t = t
        self.lock = threading.Lock()

    def __call__(self) -> float:
        with self.lock:
            return self.t

    def advance(self, dt: float) -> None:
        with self.lock:
            self.t += dt


def cfg(**kw) -> RecorderConfig:
    base = dict(min_free_bytes=0, fsync=False)
    base.update(kw)
    return RecorderConfig(**base)


def small_map() -> GridMap:
    occ = np.zeros((20, 30), dtype=np.int8)
    occ[5:8, 10:12] = 100
    occ[0, 0] = -1
    return GridMap(occ, 0.1, -1.0, -0.5, name="test")


def scan_at(stamp: float) -> Scan:
    r = np.linspace(0.5, 8.0, 541)
    r[10] = np.nan
    return Scan.from_ranges(stamp, -2.356194490192345, np.deg2rad(0.5), r)


def record_everything(rec: McapRecorder, t: float) -> None:
    rec.set_map(small_map(), t)
    rec.record_lidar_telegram(b"\x02sSN LMDscandata 1 ...\x03", t, seq=0)
    rec.record_can_frame("rx", can.Message(arbitration_id=0x181, data=bytes([1, 2, 3, 4]), is_extended_id=False), t, seq=0)
    rec.record_can_frame("tx", can.Message(arbitration_id=0x201, data=bytes(8), is_extended_id=False), t)
    rec.record_tick(tick_record.encode(tick_record.TickRecord(
        tick=0, now=t, scan=tick_record.ScanRef(0, t - 0.003, t), odometry=None, drive_fault=False,
        lidar_connected=True, overrun_streak=0, commands=(GoalRequest(1.0, 2.0, "zenoh"),), delivered=(),
        result=tick_record.TickResult((0.0, 0.0), (0.0, 0.0), (0.0, 0.0), "stopped", False, ("no_odometry",),
                                      "planning", None, ()))), t)
    rec.record_scan(scan_at(t))
    rec.record_pose(Pose2D(1.5, -0.5, 0.7), t)
    rec.record_plan(np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 1.0]]), np.array([[0.0, 0.0], [2.0, 1.0]]), t)
    rec.record_window((1.5, -0.5), 1.2, t, subgoal_xy=(2.0, 1.0))
    rec.record_tracks((Track(7, 3.0, 1.0, 0.6, -0.8, 0.25, True, True, 2.0, 20, 0, t, 0.03, 0.1, (9e-4, 0.0, 9e-4)),
                       Track(8, 4.0, 2.0, 0.0, 0.01, 0.3, False, False, 0.1, 2, 1, t, 0.05, 0.5, (2e-3, 0.0, 2e-3))),
                      t, lifetime_s=0.24)
    rec.record_command(VelocityCommand(0.0, 0.0), t, planner_cmd=VelocityCommand(0.4, 0.1), wheels=(0.0, 0.0),
                       allowed=False)
    rec.record_wheel_feedback(Feedback(t, 1.0, 1.1, 10.0, 11.0, "operation_enabled", None))
    rec.record_diagnostics(Diag("tracking", 3, 1.2, np.array([0.1, np.inf])), t)
    fields = FieldSet(SafetyConfig().fields, 0.25, 0.5, 0.05)
    sup = SafetySupervisor(SafetyConfig(), fields)
    decision = sup.step(SafetyInputs(t, None, 0.02, t, False, True, 0, 2.0, points_xy=np.array([[0.3, 0.0]] * 3),
                                     command=VelocityCommand(0.3, 0.0)))
    rec.record_health(decision, t, extra={"recorder": rec.status.as_dict(), "scan_age_ms": np.float64(4.0)})
    rec.record_fields(fields.drawn(decision.fields), t)
    rec.log(msgs.LOG_WARNING, "a warning", t, name="test", file="x.py", line=7)


def read_all(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        items = [(s, c, m) for s, c, m in reader.iter_messages(log_time_order=False)]
    return summary, items


def test_vendored_schemas_are_the_foxglove_package_files():
    for name in ("LaserScan", "PoseInFrame", "FrameTransform", "Grid", "SceneUpdate", "Log"):
        data = (FOXGLOVE_DIR / f"{name}.json").read_bytes()
        assert schema_bytes(f"foxglove.{name}") == data
        schema = json.loads(data)
        assert schema["title"] == f"foxglove.{name}"
        assert "$ref" not in data.decode()
        jsonschema.Draft7Validator.check_schema(schema)
    assert "@foxglove/schemas" in (FOXGLOVE_DIR / "README.md").read_text()


def test_file_holds_every_channel_with_valid_json(tmp_path: Path):
    clock = FakeClock()
    rec = McapRecorder(cfg(), tmp_path, robot_id="r1", clock=clock, wall_clock=lambda: 1.7e9)
    rec.start()
    record_everything(rec, clock())
    status = rec.close()
    assert status.state is RecorderState.CLOSED and status.dropped == 0 and status.encode_errors == 0
    assert len(rec.files) == 1
    summary, items = read_all(rec.files[0])
    topics = {c.topic: c for c in summary.channels.values()}
    expected = {c.topic: c.schema for c in CHANNELS}
    assert set(topics) == set(expected)
    for topic, ch in topics.items():
        schema = summary.schemas[ch.schema_id]
        assert schema.name == expected[topic]
        assert schema.encoding == "jsonschema" and ch.message_encoding == "json"
        assert schema.data == schema_bytes(schema.name)
    seen = {}
    for schema, channel, message in items:
        body = json.loads(message.data)
        jsonschema.validate(body, json.loads(schema.data))
        seen.setdefault(channel.topic, []).append(body)
    assert set(seen) == set(expected), "every channel has a message"
    assert len(seen["/map"]) == 1
    # Spot checks of content and units.
    scan = seen["/scan"][0]
    assert len(scan["ranges"]) == 541 and scan["ranges"][10] == 0.0
    assert scan["start_angle"] == pytest.approx(-2.356194490192345)
    assert scan["end_angle"] == pytest.approx(2.356194490192345)
    tf = seen["/tf"][0]
    assert tf["parent_frame_id"] == "map" and tf["child_frame_id"] == "base_link"
    assert tf["rotation"]["z"] == pytest.approx(np.sin(0.35)) and tf["translation"]["x"] == 1.5
    grid = seen["/map"][0]
    occ = np.frombuffer(base64.b64decode(grid["data"]), dtype=np.int8).reshape(20, 30)
    assert np.array_equal(occ, small_map().occupancy) and grid["column_count"] == 30
    rx, tx = seen["/can/rx"][0], seen["/can/tx"][0]
    assert rx["direction"] == "rx" and len(rx["frames"]) == 1
    assert base64.b64decode(rx["frames"][0]["data"]) == bytes([1, 2, 3, 4]) and rx["frames"][0]["id"] == 0x181
    assert rx["frames"][0]["seq"] == 0 and rx["frames"][0]["dlc"] == 4 and rx["frames"][0]["extended"] is False
    assert tx["direction"] == "tx" and tx["frames"][0]["id"] == 0x201 and "seq" not in tx["frames"][0]
    assert rx["timestamp"] == seen["/scan"][0]["timestamp"]  # the first frame's time, like any message's
    diag = seen["/planner/diagnostics"][0]
    assert diag["status"] == "tracking" and diag["window"] == [0.1, None]
    health = seen["/health"][0]
    assert health["state"] == "stopped" and health["reasons"] == ["no_scan", "obstacle"] and health["allowed"] is False
    assert health["scan_age_ms"] == 4.0 and health["recorder"]["state"] == "recording"
    # The fields' reading: three points 5 cm ahead of the disk violate the creep range's field.
    f = health["fields"]
    assert f["range_index"] == 0 and f["protective_points"] == 3 and f["protective_violated"] is True
    assert f["cap_forward"] == 0.0 and f["cap_reverse"] is None  # inf -> null
    assert f["warning_cap_forward"] == 0.1 and f["ttc"] == pytest.approx(0.3)  # 3 cm at the creep speed
    scene = seen["/safety/fields"][0]
    ents = {e["id"]: e for e in scene["entities"]}
    assert set(ents) == {"protective_field", "warning_field", "rear_protective_field", "rear_warning_field"}
    prot = ents["protective_field"]
    assert prot["frame_id"] == "base_link" and prot["frame_locked"] is True
    line = prot["lines"][0]
    assert line["color"]["r"] == 1.0 and line["color"]["g"] < 0.2 and line["color"]["a"] == 1.0  # red, violated
    assert max(p["x"] for p in line["points"]) == pytest.approx(0.25 + 0.02 + 0.07)
    assert ents["warning_field"]["lines"][0]["color"]["g"] > 0.8  # yellow
    assert min(p["x"] for p in ents["rear_protective_field"]["lines"][0]["points"]) == pytest.approx(-0.34)
    assert seen["/log"][0]["level"] == 3 and seen["/log"][0]["message"] == "a warning"
    assert seen["/cmd"][0]["planner_v"] == 0.4 and seen["/cmd"][0]["allowed"] is False
    scene = seen["/tracks"][0]
    assert [d["type"] for d in scene["deletions"]] == [1]  # all earlier track entities go first
    moving, tentative = scene["entities"]
    assert moving["id"] == "track_7" and moving["frame_id"] == "map"
    assert moving["lifetime"] == {"sec": 0, "nsec": 240_000_000}
    assert moving["cylinders"][0]["size"]["x"] == 0.5 and moving["cylinders"][0]["pose"]["position"]["x"] == 3.0
    arrow = moving["arrows"][0]  # 1 m/s along -53 deg: 1 m long, yaw atan2(-0.8, 0.6)
    assert arrow["shaft_length"] == pytest.approx(1.0)
    assert 2 * np.arctan2(arrow["pose"]["orientation"]["z"], arrow["pose"]["orientation"]["w"]) == pytest.approx(np.arctan2(-0.8, 0.6))
    assert moving["texts"][0]["text"] == "7" and {"key": "moving", "value": "true"} in moving["metadata"]
    assert tentative["arrows"] == [] and tentative["cylinders"][0]["color"]["a"] < moving["cylinders"][0]["color"]["a"]
    # Log times are wall clock: wall offset + monotonic stamp.
    sec = seen["/scan"][0]["timestamp"]["sec"]
    assert abs(sec - 1.7e9) < 2
    metadata = {}
    with open(rec.files[0], "rb") as f:
        for m in make_reader(f).iter_metadata():
            metadata[m.name] = m.metadata
    assert metadata["clock"]["robot_id"] == "r1"
    assert int(metadata["clock"]["wall_minus_monotonic_ns"]) == round((1.7e9 - 1000.0) * 1e9)


def test_chunks_are_bounded_by_size(tmp_path: Path):
    rec = McapRecorder(cfg(chunk_size=8192), tmp_path)
    rec.start()
    t = time.monotonic()
    for k in range(150):
        rec.record_scan(scan_at(t + 0.02 * k))
    rec.close()
    summary, items = read_all(rec.files[0])
    assert len(items) == 150
    biggest = max(len(m.data) for _, _, m in items)
    assert len(summary.chunk_indexes) > 10
    # The first chunk also carries the schema and channel records (the SceneUpdate schema alone is
    # ~50 KB); after that, a chunk closes once it passes chunk_size: at most one message over.
    preamble = sum(len(s.data) + len(s.name) + 64 for s in summary.schemas.values()) + 128 * len(summary.channels)
    first, *rest = sorted(summary.chunk_indexes, key=lambda ci: ci.chunk_start_offset)
    assert first.uncompressed_size <= 8192 + biggest + preamble
    for ci in rest:
        assert ci.uncompressed_size <= 8192 + biggest + 64


def test_crash_loses_at_most_one_second_and_is_recovered(tmp_path: Path):
    """Big chunks (never full), so only the age limit flushes; snapshot the file as a crash would.
    On the injected clock, in lock-step with the writer (each pose written before the clock moves
    on 20 ms), so chunk ages are exact however slowly the writer thread runs."""
    clock = FakeClock()
    rec = McapRecorder(cfg(chunk_size=64 * 1024 * 1024, chunk_max_age=0.5), tmp_path / "rec", clock=clock)
    rec.start()
    t0 = clock()
    stamps = []
    for _ in range(80):  # 1.6 s at 50 Hz
        t = clock()
        before = rec.status.messages
        rec.record_pose(Pose2D(t - t0, 0.0, 0.0), t)
        stamps.append(t)
        wait_until(lambda before=before: rec.status.messages >= before + 2)  # /pose and /tf written
        clock.advance(0.02)
    crash_at = clock()
    crashed = tmp_path / "crashed.mcap"
    shutil.copyfile(rec.files[0], crashed)  # what the disk holds at the crash
    rec.close()
    with pytest.raises(McapError):  # no footer yet: the reader stops at the end of the file
        with open(crashed, "rb") as f:
            list(make_reader(f).iter_messages())
    out = tmp_path / "recovered.mcap"
    report = recover(crashed, out)
    assert not report.complete and report.damage_offset is not None
    _, items = read_all(out)
    got = {json.loads(m.data)["pose"]["position"]["x"] for _, c, m in items if c.topic == "/pose"}
    must_have = [t - t0 for t in stamps if t <= crash_at - 1.0]
    assert must_have, "the run must be longer than the loss bound"
    assert all(any(abs(x - g) < 1e-9 for g in got) for x in must_have)
    assert report.topics["/pose"] == len(got)


def test_truncated_in_the_middle_is_recovered(tmp_path: Path):
    rec = McapRecorder(cfg(chunk_size=4096), tmp_path)
    rec.start()
    t = time.monotonic()
    for k in range(30):
        record_everything(rec, t + 0.08 * k)
    rec.close()
    full = rec.files[0].read_bytes()
    _, original = read_all(rec.files[0])
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full[: len(full) // 2])
    out = tmp_path / "fixed.mcap"
    assert cli_main(["log-recover", str(cut), str(out)]) == 0
    summary, items = read_all(out)
    assert 0 < len(items) < len(original)
    assert {c.topic for c in summary.channels.values()} == {c.topic for c in CHANNELS}
    # Recovered messages are an exact prefix-in-order subset of the original ones.
    orig = [(c.topic, m.log_time, m.data) for _, c, m in original]
    rec_items = [(c.topic, m.log_time, m.data) for _, c, m in items]
    assert rec_items == orig[: len(rec_items)]
    checked = set()
    for schema, c, m in items:
        if c.topic not in checked:
            jsonschema.validate(json.loads(m.data), json.loads(schema.data))
            checked.add(c.topic)


def test_recover_a_complete_file_keeps_everything(tmp_path: Path):
    rec = McapRecorder(cfg(), tmp_path)
    rec.start()
    record_everything(rec, time.monotonic())
    rec.close()
    out = tmp_path / "copy.mcap"
    report = recover(rec.files[0], out)
    assert report.complete and report.messages == 17 and report.metadata == 1  # one per record_everything call
    assert [m.data for _, _, m in read_all(out)[1]] == [m.data for _, _, m in read_all(rec.files[0])[1]]


def test_log_recover_cli_errors_are_one_line(tmp_path: Path, capsys):
    assert cli_main(["log-recover", str(tmp_path / "missing.mcap"), str(tmp_path / "o.mcap")]) == 2
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file")
    assert cli_main(["log-recover", str(bad), str(tmp_path / "o.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "not an MCAP file" in err[1] and "Traceback" not in "".join(err)


def test_rotation_by_size_puts_map_and_channels_in_every_file(tmp_path: Path):
    rec = McapRecorder(cfg(chunk_size=16 * 1024, max_file_bytes=64 * 1024, compression="none"), tmp_path)
    rec.start()
    t = time.monotonic()
    rec.set_map(small_map(), t)
    for k in range(400):
        rec.record_scan(scan_at(t + 0.02 * k))
        if k % 50 == 49:  # let the writer take these (its housekeeping, the size check, follows)
            wait_until(lambda: len(rec._queue) == 0)
    rec.close()
    assert len(rec.files) >= 2
    total_scans = 0
    for path in rec.files:
        summary, items = read_all(path)
        assert {c.topic for c in summary.channels.values()} == {c.topic for c in CHANNELS}
        maps = [m for _, c, m in items if c.topic == "/map"]
        assert len(maps) == 1
        total_scans += sum(1 for _, c, _ in items if c.topic == "/scan")
    assert total_scans == 400


def test_rotation_by_time(tmp_path: Path):
    clock = FakeClock()
    rec = McapRecorder(cfg(max_file_seconds=10.0), tmp_path, clock=clock)
    rec.start()
    rec.record_pose(Pose2D(0, 0, 0), clock())
    wait_until(lambda: rec.status.messages >= 2)  # the first file is open
    clock.advance(11.0)
    wait_until(lambda: len(rec.files) >= 2)
    rec.record_pose(Pose2D(1, 0, 0), clock())
    rec.close()
    assert len(rec.files) == 2
    first = [json.loads(m.data) for _, c, m in read_all(rec.files[0])[1] if c.topic == "/pose"]
    second = [json.loads(m.data) for _, c, m in read_all(rec.files[1])[1] if c.topic == "/pose"]
    assert [p["pose"]["position"]["x"] for p in first] == [0.0]
    assert [p["pose"]["position"]["x"] for p in second] == [1.0]


class FailingFile(io.RawIOBase):
    """A file that accepts ``limit`` bytes, then fails like a full disk."""

    def __init__(self, limit: int):
        self.limit = limit
        self.n = 0

    def writable(self):
        return True

    def write(self, b):
        if self.n + len(b) > self.limit:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.n += len(b)
        return len(b)

    def tell(self):
        return self.n

    def fileno(self):
        raise OSError(errno.EBADF, "no fd")


def test_write_error_pauses_recording_with_one_alarm_and_never_raises(tmp_path: Path):
    alarms = []
    clock = FakeClock()
    rec = McapRecorder(cfg(chunk_size=2048, chunk_max_age=0.05, retry_seconds=5.0), tmp_path,
                       on_alarm=alarms.append, clock=clock, opener=lambda p: FailingFile(20_000))
    rec.start()
    t = clock()
    deadline = time.monotonic() + 5.0
    k = 0
    while rec.recording and time.monotonic() < deadline:
        rec.record_scan(scan_at(t + 0.02 * k))  # must never raise
        k += 1
        time.sleep(0.002)
        clock.advance(0.01)  # chunks age out; stays below retry_seconds for the whole loop
    assert not rec.recording
    assert rec.record_scan(scan_at(t)) is False  # refused while paused, counted for the gap
    time.sleep(0.3)  # a negative check over several writer polls: no retry before retry_seconds, so no second alarm
    status = rec.status
    assert status.state is RecorderState.SUSPENDED
    assert rec.health["state"] == "suspended" and rec.health["paused_since"] is not None
    assert status.last_gap is not None and status.last_gap["end_unix"] is None
    assert status.last_gap["messages_lost"] >= 1
    assert len(alarms) == 1 and "No space left on device" in alarms[0] and status.error in alarms[0]
    assert rec.close().state is RecorderState.CLOSED


def test_low_disk_space_pauses_finishes_the_file_and_resumes_in_a_new_file_with_the_gap(tmp_path: Path):
    alarms = []
    free = [10**9]
    clock = FakeClock()
    rec = McapRecorder(cfg(min_free_bytes=10**6, retry_seconds=5.0), tmp_path, on_alarm=alarms.append, clock=clock,
                       wall_clock=lambda: 1.7e9 + 1000.0, disk_free=lambda p: free[0])
    rec.start()
    rec.record_pose(Pose2D(0, 0, 0), clock())
    wait_until(lambda: rec.status.messages >= 2)
    free[0] = 10
    clock.advance(2.0)  # the disk is checked once a second
    wait_until(lambda: alarms)
    assert rec.status.state is RecorderState.SUSPENDED and "disk almost full" in alarms[0] and not rec.recording
    _, items = read_all(rec.files[0])  # still a complete, indexed file
    assert [c.topic for _, c, _ in items] == ["/pose", "/tf"]
    assert rec.record_pose(Pose2D(9, 9, 0), clock()) is False  # lost in the gap: two messages
    clock.advance(3.0)
    time.sleep(0.3)  # a negative check: the retry at +5 s is not due, the state stays (load only weakens it)
    assert rec.status.state is RecorderState.SUSPENDED  # the retry found the disk still full
    free[0] = 10**9
    clock.advance(5.0)
    wait_until(lambda: rec.recording)
    rec.record_pose(Pose2D(1, 0, 0), clock())
    status = rec.close()
    assert len(alarms) == 1 and status.gaps == 1 and status.error is None
    assert len(rec.files) == 2
    gap = status.last_gap
    assert gap["reason"].startswith("disk almost full") and gap["previous_file"] == rec.files[0].name
    assert gap["next_file"] == rec.files[1].name and gap["messages_lost"] == 2  # /pose and /tf refused
    assert 5.0 <= gap["seconds"] <= 8.0 + 1e-6
    with open(rec.files[1], "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["gap"]["previous_file"] == rec.files[0].name and meta["gap"]["reason"] == gap["reason"]
    assert float(meta["gap"]["end_unix"]) - float(meta["gap"]["start_unix"]) == pytest.approx(gap["seconds"], abs=0.01)
    logs = [json.loads(m.data)["message"] for _, c, m in read_all(rec.files[1])[1] if c.topic == "/log"]
    assert any("resumed" in line and rec.files[1].name in line for line in logs)
    poses = [json.loads(m.data) for _, c, m in read_all(rec.files[1])[1] if c.topic == "/pose"]
    assert [p["pose"]["position"]["x"] for p in poses] == [1.0]
    assert rec.health["gaps"] == 1 and rec.health["last_gap_s"] == gap["seconds"]


def test_unwritable_directory_alarms_and_records_once_it_can(tmp_path: Path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    alarms = []
    rec = McapRecorder(cfg(retry_seconds=0.1), blocker / "logs", on_alarm=alarms.append)
    rec.start()
    wait_until(lambda: alarms)
    rec.record_pose(Pose2D(0, 0, 0), 0.0)
    assert not rec.recording and len(alarms) == 1
    blocker.unlink()
    blocker.mkdir()  # now the folder can be made: the next retry records
    wait_until(lambda: rec.recording)
    rec.record_pose(Pose2D(2, 0, 0), time.monotonic())
    status = rec.close()
    assert status.state is RecorderState.CLOSED and status.gaps == 1 and len(alarms) == 1
    assert status.retries >= 1
    _, items = read_all(rec.files[-1])
    poses = [json.loads(m.data)["pose"]["position"]["x"] for _, c, m in items if c.topic == "/pose"]
    assert len(rec.files) == 1 and poses == [2.0]


def wait_until(cond, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.01)


def test_full_queue_drops_without_blocking(tmp_path: Path):
    gate = threading.Event()

    def slow_open(path):
        gate.wait(5.0)
        return open(path, "xb")

    rec = McapRecorder(cfg(queue_size=16), tmp_path, opener=slow_open)
    rec.start()
    results = [rec.record_pose(Pose2D(0, 0, 0), float(k)) for k in range(40)]
    assert not all(results) and rec.status.dropped > 0
    gate.set()
    status = rec.close()
    assert status.messages + status.dropped == 80  # pose + tf per call


def test_disabled_recorder_writes_nothing(tmp_path: Path):
    rec = McapRecorder(cfg(enabled=False), tmp_path / "logs")
    rec.start()
    assert rec.record_pose(Pose2D(0, 0, 0), 0.0) is False
    assert rec.close().state is RecorderState.DISABLED
    assert not (tmp_path / "logs").exists()


def test_encode_errors_are_counted_not_fatal(tmp_path: Path):
    rec = McapRecorder(cfg(), tmp_path)
    rec.start()
    rec.record_wheel_feedback(Feedback(0.0, "fast", 0.0, 0.0, 0.0, "x", None))  # not a number
    rec.record_pose(Pose2D(0, 0, 0), 0.0)
    status = rec.close()
    assert status.encode_errors == 1 and status.state is RecorderState.CLOSED
    assert [c.topic for _, c, _ in read_all(rec.files[0])[1]] == ["/pose", "/tf"]


def test_log_handler_records_log_lines(tmp_path: Path):
    rec = McapRecorder(cfg(), tmp_path)
    rec.start()
    logger = logging.getLogger("agv.test.recorder")
    handler = RecorderLogHandler(rec)
    logger.addHandler(handler)
    try:
        logger.error("drive %s lost", "left")
    finally:
        logger.removeHandler(handler)
    rec.close()
    lines = [json.loads(m.data) for _, c, m in read_all(rec.files[0])[1] if c.topic == "/log"]
    assert lines[0]["message"] == "drive left lost" and lines[0]["level"] == msgs.LOG_ERROR
    assert lines[0]["name"] == "agv.test.recorder" and lines[0]["line"] > 0


def test_empty_plan_deletes_the_path_entities():
    body = msgs.plan_scene(np.zeros((0, 2)), None, 5)
    jsonschema.validate(body, schema_json("foxglove.SceneUpdate"))
    assert body["entities"] == [] and {d["id"] for d in body["deletions"]} == {"global_path", "key_points"}


def test_kicked_recorder_writes_everything_in_order_and_a_lazy_tick_body(tmp_path: Path):
    # wake_per_message=False (the runtime): nothing wakes the writer but kick() and its poll;
    # every message still lands, in order, and a callable /runtime/tick body is built by it.
    rec = McapRecorder(cfg(), tmp_path, wake_per_message=False)
    rec.start()
    built = []

    def body():
        built.append(threading.current_thread().name)
        return tick_record.encode(tick_record.TickRecord(
            tick=7, now=1.0, scan=None, odometry=None, drive_fault=False, lidar_connected=True, overrun_streak=0,
            commands=(), delivered=(), result=tick_record.TickResult((0.0, 0.0), (0.0, 0.0), (0.0, 0.0), "ok", True,
                                                                      (), "idle", None, ())))

    for k in range(300):
        rec.record_can_frame("rx", can.Message(arbitration_id=0x181, data=bytes([k % 256]), is_extended_id=False),
                             float(k), seq=k)
    assert rec.record_tick(body, 1.0)
    rec.kick()
    status = rec.close()
    _, items = read_all(Path(rec.files[0]))
    batches = [json.loads(m.data)["frames"] for _, c, m in items if c.topic == "/can/rx"]
    assert status.messages == len(batches) + 1 and status.dropped == 0 and status.can_frames == 300
    assert 2 <= len(batches) and all(len(b) <= CAN_BATCH_MAX_FRAMES for b in batches)
    frames = [f for b in batches for f in b]
    assert [f["seq"] for f in frames] == list(range(300))
    assert [base64.b64decode(f["data"])[0] for f in frames] == [k % 256 for k in range(300)]
    ticks = [json.loads(m.data) for _, c, m in items if c.topic == "/runtime/tick"]
    assert [t["tick"] for t in ticks] == [7] and built == ["mcap-writer"]


# ---- raw CAN frames in batches ------------------------------------------------------------------
class GatedOpener:
    """Opens files only when the test lets it: the writer blocks in ``open`` while the test
    queues frames, so what one drain sees is exactly what was queued meanwhile."""

    def __init__(self, files: int):
        self.asked = [threading.Event() for _ in range(files)]
        self.go = [threading.Event() for _ in range(files)]
        self.n = 0

    def __call__(self, path: Path):
        k = self.n
        self.n += 1
        self.asked[k].set()
        assert self.go[k].wait(5.0), "the test never let the file open"
        return open(path, "xb")


def frame(k: int, node: int = 0x181) -> can.Message:
    return can.Message(arbitration_id=node, data=bytes([k % 256, k // 256, 0x37, 0x06]), is_extended_id=False)


def wait_for(cond, timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(0.005)
    return cond()


def can_batches(path: Path, topic: str) -> list[dict]:
    """The topic's agv.CanFrames messages of one file, each validated against its schema."""
    schema = schema_json("agv.CanFrames")
    out = []
    for sch, c, m in read_all(path)[1]:
        if c.topic == topic:
            assert sch.name == "agv.CanFrames"
            body = json.loads(m.data)
            jsonschema.validate(body, schema)
            assert m.log_time == body["timestamp"]["sec"] * 10**9 + body["timestamp"]["nsec"]
            out.append(body)
    return out


def test_can_batch_holds_the_frames_of_one_drain_in_order_and_never_spans_a_rotation(tmp_path: Path):
    clock = FakeClock()
    opener = GatedOpener(2)
    rec = McapRecorder(cfg(max_file_seconds=10.0), tmp_path, clock=clock, wall_clock=lambda: 1.7e9,
                       opener=opener, wake_per_message=False)
    rec.start()
    assert opener.asked[0].wait(5.0)
    # Drain 1 (into file 1): 40 rx and 4 tx frames, interleaved as on the bus.
    for k in range(40):
        rec.record_can_frame("rx", frame(k), clock() + 0.002 * k, seq=k)
        if k % 10 == 9:
            rec.record_can_frame("tx", frame(k, 0x201), clock() + 0.002 * k, seq=k // 10)
    opener.go[0].set()
    rec.kick()
    assert wait_for(lambda: rec.status.can_frames == 44)
    # Rotation is due; the writer blocks opening file 2 while drain 2's frames queue up.
    clock.advance(11.0)
    assert opener.asked[1].wait(5.0)
    for k in range(40, 70):
        rec.record_can_frame("rx", frame(k), clock() + 0.002 * k, seq=k)
    opener.go[1].set()
    rec.kick()
    status = rec.close()
    assert status.state is RecorderState.CLOSED and status.dropped == 0 and status.encode_errors == 0
    assert len(rec.files) == 2 and status.can_frames == 74
    first, second = (can_batches(p, "/can/rx") for p in rec.files)
    assert len(first) == 1 and len(second) == 1, "one message per drain"
    assert [f["seq"] for f in first[0]["frames"]] == list(range(40))
    assert [f["seq"] for f in second[0]["frames"]] == list(range(40, 70))
    got = [f for b in first + second for f in b["frames"]]
    assert [base64.b64decode(f["data"]) for f in got] == [bytes(frame(k).data) for k in range(70)]
    assert [f["stamp"] for f in got] == [1000.0 + 0.002 * k for k in range(40)] + [1011.0 + 0.002 * k for k in range(40, 70)]
    # The message's time is its first frame's (wall offset 1.7e9 - 1000 s).
    assert first[0]["timestamp"] == msgs.time_of(round(1.7e9 * 1e9))
    tx = can_batches(rec.files[0], "/can/tx")
    assert len(tx) == 1 and [f["seq"] for f in tx[0]["frames"]] == [0, 1, 2, 3]
    assert {f["id"] for f in tx[0]["frames"]} == {0x201} and can_batches(rec.files[1], "/can/tx") == []


def test_can_batch_is_closed_at_the_frame_limit(tmp_path: Path):
    opener = GatedOpener(1)
    rec = McapRecorder(cfg(), tmp_path, opener=opener, wake_per_message=False)
    rec.start()
    n = 2 * CAN_BATCH_MAX_FRAMES + 88
    for k in range(n):
        rec.record_can_frame("rx", frame(k), 1.0 + 0.001 * k, seq=k)
    opener.go[0].set()
    status = rec.close()
    batches = can_batches(rec.files[0], "/can/rx")
    assert [len(b["frames"]) for b in batches] == [CAN_BATCH_MAX_FRAMES, CAN_BATCH_MAX_FRAMES, 88]
    assert [f["seq"] for b in batches for f in b["frames"]] == list(range(n))
    assert status.messages == 3 and status.can_frames == n


def test_dropped_can_frames_are_counted_one_by_one(tmp_path: Path):
    opener = GatedOpener(1)
    rec = McapRecorder(cfg(queue_size=16, essential_reserve=8), tmp_path, opener=opener, wake_per_message=False)
    rec.start()
    rx = [rec.record_can_frame("rx", frame(k), 1.0, seq=k) for k in range(30)]  # 24 fit (essential)
    tx = [rec.record_can_frame("tx", frame(k, 0x201), 1.0, seq=k) for k in range(5)]  # none fit: queue past 16
    assert rx == [True] * 24 + [False] * 6 and tx == [False] * 5
    assert rec.status.dropped == 11 and dict(rec.status.dropped_by_topic) == {"/can/rx": 6, "/can/tx": 5}
    opener.go[0].set()
    status = rec.close()
    assert status.dropped == 11 and status.can_frames == 24 and status.messages == 1
    (batch,) = can_batches(rec.files[0], "/can/rx")
    assert [f["seq"] for f in batch["frames"]] == list(range(24))
    assert can_batches(rec.files[0], "/can/tx") == []


def test_can_traffic_costs_about_two_messages_per_tick_not_one_per_frame(tmp_path: Path):
    """The runtime's pattern: ~18 frames between ticks, one kick per tick."""
    rec = McapRecorder(cfg(), tmp_path, wake_per_message=False)
    rec.start()
    ticks, rx_seq, tx_seq = 40, 0, 0
    for k in range(ticks):
        t = 10.0 + 0.08 * k
        for i in range(18):
            if i % 9 == 8:
                rec.record_can_frame("tx", frame(i, 0x201), t, seq=tx_seq)
                tx_seq += 1
            else:
                rec.record_can_frame("rx", frame(i), t, seq=rx_seq)
                rx_seq += 1
        rec.record_pose(Pose2D(0.1 * k, 0.0, 0.0), t)
        rec.kick()
        assert wait_for(lambda k=k: rec.status.can_frames == (k + 1) * 18)  # this tick's drain is written
    status = rec.close()
    rx, tx = can_batches(rec.files[0], "/can/rx"), can_batches(rec.files[0], "/can/tx")
    assert status.can_frames == 18 * ticks and status.dropped == 0
    # One rx and one tx message per tick; a writer poll landing inside a tick's burst may split
    # one, it never merges two ticks (each tick's drain is waited for).
    assert ticks <= len(rx) <= ticks + 4 and ticks <= len(tx) <= ticks + 4
    assert status.messages == len(rx) + len(tx) + 2 * ticks  # + /pose and /tf
    assert [f["seq"] for b in rx for f in b["frames"]] == list(range(16 * ticks))
    assert [f["seq"] for b in tx for f in b["frames"]] == list(range(2 * ticks))


@settings(max_examples=300, deadline=None)
@given(arb=st.integers(0, 0x1FFFFFFF), extended=st.booleans(), remote=st.booleans(), error=st.booleans(),
       fd=st.booleans(), data=st.binary(max_size=64),
       stamp=st.floats(allow_nan=False, allow_infinity=False, width=64), seq=st.none() | st.integers(0, 2**40))
def test_a_can_frame_batch_holds_every_field_of_each_frame(arb, extended, remote, error, fd, data, stamp, seq):
    msg = can.Message(arbitration_id=arb, is_extended_id=extended, is_remote_frame=remote, is_error_frame=error,
                      is_fd=fd, data=data, check=False)
    entry = msgs.can_frame_entry(msg, stamp, seq)
    want = {"stamp": stamp, "id": arb, "extended": extended, "remote": remote, "error": error, "fd": fd,
            "dlc": msg.dlc, "data": base64.b64encode(bytes(msg.data)).decode("ascii")}  # a remote frame has none
    if seq is not None:
        want["seq"] = seq
    body = json.loads(msgs.encode(msgs.can_frames("tx", [entry, entry], 5 * 10**18 + 7)))
    jsonschema.validate(body, schema_json("agv.CanFrames"))
    assert body == {"timestamp": {"sec": 5 * 10**9, "nsec": 7}, "direction": "tx", "frames": [want, want]}


def test_a_non_finite_can_stamp_is_an_encode_error_of_that_frame_only(tmp_path: Path):
    rec = McapRecorder(cfg(), tmp_path)
    rec.start()
    for k, stamp in enumerate([1.0, float("nan"), 1.2]):
        rec.record_can_frame("rx", frame(k), stamp, seq=k)
    status = rec.close()
    assert status.encode_errors == 1 and status.can_frames == 2
    assert [f["seq"] for b in can_batches(rec.files[0], "/can/rx") for f in b["frames"]] == [0, 2]
