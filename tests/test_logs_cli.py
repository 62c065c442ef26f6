"""`agv logs list|prune`: the folder as the recorder left it (finished, truncated, recovered,
being written, after a gap), retention by hand, and one-line errors on a bad folder."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from agv_runtime.cli import main
from agv_runtime.config.sections.recorder import RecorderConfig
from agv_runtime.recorder import McapRecorder, recover
from agv_runtime.types import Pose2D, Scan


def cfg(**kw) -> RecorderConfig:
    base = dict(min_free_bytes=0, fsync=False, retention_bytes=0, retention_age=0.0)
    base.update(kw)
    return RecorderConfig(**base)


def wait_for(cond, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.01)


def scan_at(stamp: float) -> Scan:
    return Scan.from_ranges(stamp, -2.356194490192345, np.deg2rad(0.5), np.linspace(0.5, 8.0, 541))


class Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


@pytest.fixture
def folder(tmp_path: Path):
    """A log folder with two finished files, one after a gap, a truncated and a recovered one,
    other people's files, and a recorder still writing its file (closed at the end)."""
    d = tmp_path / "logs"
    clock = Clock()
    free = [10**12]
    rec = McapRecorder(cfg(min_free_bytes=10**6, retry_seconds=1.0), d, clock=clock, disk_free=lambda p: free[0])
    rec.start()
    rec.record_pose(Pose2D(0, 0, 0), clock())
    clock.t += 2.0
    rec.record_pose(Pose2D(1, 0, 0), clock())
    wait_for(lambda: rec.status.messages >= 4)
    free[0] = 0  # a full disk: pause ...
    clock.t += 2.0
    wait_for(lambda: rec.status.error is not None)
    free[0] = 10**12  # ... and resume in a new file
    clock.t += 2.0
    wait_for(lambda: rec.recording)
    rec.record_pose(Pose2D(2, 0, 0), clock())
    rec.close()
    finished, after_gap = rec.files
    # A crash copy (no footer) and its recovery, named like ours.
    cut = d / "agv_20200101T000000Z_001.mcap"
    cut.write_bytes(finished.read_bytes()[:-200])
    rebuilt = d / "agv_20200101T000001Z_001.mcap"
    recover(cut, rebuilt)
    for p, age in ((cut, 3 * 86400), (rebuilt, 2 * 86400)):
        t = time.time() - age
        os.utime(p, (t, t))
    (d / "notes.txt").write_text("not ours")
    (d / "cam_20200101T000000Z_001.mcap").write_bytes(b"x" * 10)
    live = McapRecorder(cfg(), d)
    live.start()
    live.record_scan(scan_at(time.monotonic()))
    wait_for(lambda: live.status.messages >= 1)
    try:
        yield {"dir": d, "finished": finished, "after_gap": after_gap, "cut": cut, "rebuilt": rebuilt,
               "writing": live.files[0]}
    finally:
        live.close()


def run_json(capsys, *argv) -> tuple[int, dict]:
    rc = main(list(argv) + ["--json"])
    out = capsys.readouterr().out
    return rc, json.loads(out)


def test_list_shows_state_span_size_and_gap_of_every_own_file(folder, capsys):
    rc, out = run_json(capsys, "logs", "list", "--dir", str(folder["dir"]))
    assert rc == 0
    rows = {r["name"]: r for r in out["files"]}
    assert list(rows) == sorted(rows)  # oldest first (the names carry the UTC time)
    assert rows[folder["cut"].name]["state"] == "truncated" and rows[folder["cut"].name]["damage_offset"] > 0
    assert rows[folder["rebuilt"].name]["state"] == "recovered"
    assert rows[folder["rebuilt"].name]["recovered"]["source"] == folder["cut"].name
    assert rows[folder["finished"].name]["state"] == "finished"
    assert rows[folder["writing"].name]["state"] == "writing"
    fin = rows[folder["finished"].name]
    assert fin["messages"] == 4 and fin["span_s"] == pytest.approx(2.0, abs=0.01) and fin["start"] < fin["end"]
    assert fin["size"] == folder["finished"].stat().st_size
    gap = rows[folder["after_gap"].name]["gap"]
    assert gap["previous_file"] == folder["finished"].name and "disk almost full" in gap["reason"]
    assert gap["seconds"] == pytest.approx(2.0, abs=0.01)
    assert rows[folder["finished"].name]["gap"] is None
    assert sorted(out["other_files"]) == ["cam_20200101T000000Z_001.mcap", "notes.txt"]
    assert out["total_bytes"] == sum(r["size"] for r in out["files"])
    assert out["would_delete"] == []  # default limits: 32 GiB, 7 days; the oldest here is 3 days old
    main(["logs", "list", "--dir", str(folder["dir"])])
    text = capsys.readouterr().out
    assert "truncated" in text and "agv log-recover" in text and "recovered" in text and "writing" in text
    assert "gap before it" in text and "never touched" in text


def test_prune_by_hand_deletes_the_oldest_and_never_the_file_being_written(folder, capsys):
    d = folder["dir"]
    before = {p.name for p in d.iterdir()}
    rc, out = run_json(capsys, "logs", "prune", "--dir", str(d), "--dry-run", "--set", "recorder.retention_bytes=1")
    assert rc == 0 and out["dry_run"] and {p.name for p in d.iterdir()} == before
    planned = [x["name"] for x in out["deleted"]]
    assert folder["writing"].name not in planned and len(planned) == 4
    rc, out = run_json(capsys, "logs", "prune", "--dir", str(d), "--set", "recorder.retention_age=86400")
    assert rc == 0 and [(x["name"], x["reason"]) for x in out["deleted"]] == [
        (folder["cut"].name, "age"), (folder["rebuilt"].name, "age")]
    assert not folder["cut"].exists() and not folder["rebuilt"].exists()
    total = sum(p.stat().st_size for p in (folder["finished"], folder["after_gap"], folder["writing"]))
    budget = folder["writing"].stat().st_size + folder["after_gap"].stat().st_size
    rc, out = run_json(capsys, "logs", "prune", "--dir", str(d), "--set", f"recorder.retention_bytes={budget}")
    assert [x["name"] for x in out["deleted"]] == [folder["finished"].name]
    assert out["freed_bytes"] == total - budget and out["kept_files"] == 2
    assert folder["writing"].exists() and (d / "notes.txt").exists() and (d / "cam_20200101T000000Z_001.mcap").exists()
    main(["logs", "prune", "--dir", str(d), "--set", "recorder.retention_bytes=1"])
    text = capsys.readouterr().out
    assert f"deleted {folder['after_gap'].name}" in text and "kept 1 file(s)" in text
    assert folder["writing"].exists()


def test_the_folder_comes_from_the_config(tmp_path: Path, capsys):
    (tmp_path / "logs").mkdir()
    (tmp_path / "robot.yaml").write_text("recorder:\n  dir: logs\n  prefix: r7\n")
    (tmp_path / "logs" / "r7_20250101T000000Z_001.mcap").write_bytes(b"\x89MCAP0\r\n")
    (tmp_path / "logs" / "agv_20250101T000000Z_001.mcap").write_bytes(b"\x89MCAP0\r\n")
    rc, out = run_json(capsys, "logs", "list", "--config", str(tmp_path / "robot.yaml"))
    assert rc == 0 and out["dir"] == str(tmp_path / "logs") and out["prefix"] == "r7"
    assert [r["name"] for r in out["files"]] == ["r7_20250101T000000Z_001.mcap"]
    assert out["files"][0]["state"] == "truncated" and out["other_files"] == ["agv_20250101T000000Z_001.mcap"]


@pytest.mark.parametrize("make, expected", [
    (lambda p: None, "no such folder"),
    (lambda p: p.write_text("x"), "not a folder"),
])
def test_a_bad_folder_is_one_line_and_exit_2(tmp_path: Path, capsys, make, expected):
    p = tmp_path / "x"
    make(p)
    for action in ("list", "prune"):
        assert main(["logs", action, "--dir", str(p)]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and expected in err and str(p) in err and "Traceback" not in err


def test_dry_run_only_goes_with_prune(tmp_path: Path, capsys):
    assert main(["logs", "list", "--dir", str(tmp_path), "--dry-run"]) == 2
    assert "--dry-run goes with prune" in capsys.readouterr().err
