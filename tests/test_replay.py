"""`agv replay` on logs recorded in the test (tests/replay_rig.py: RuntimeCore in lockstep with
the simulated world, real LMS111 telegrams and CAN TPDOs, the real McapRecorder and tick record)."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from agv_runtime.cli import main
from agv_runtime.devtools.replay.engine import Replayer
from agv_runtime.devtools.replay.log import read_log
from agv_runtime.devtools.sim.world import BoxObstacle
from agv_runtime.recorder.schemas import schema_bytes, schema_json
from agv_runtime.runtime.core import EStop, GoalRequest, Release
from agv_runtime.runtime.run_metadata import config_from_metadata
from tests.replay_rig import record_run

GOAL = {0: (GoalRequest(6.5, 8.0, "zenoh"),), 60: (EStop("test"),), 75: (Release(),)}
BOX = (BoxObstacle((4.2, 8.1), (0.6, 0.8), 0.0),)


@pytest.fixture(scope="module")
def run180(tmp_path_factory):
    return record_run(tmp_path_factory.mktemp("log"), ticks=180, commands=GOAL, boxes=BOX, plan_delay=2)


def replay_json(capsys, *argv) -> tuple[int, dict]:
    capsys.readouterr()
    rc = main(["replay", *map(str, argv), "--json", "--no-progress"])
    out = capsys.readouterr()
    return rc, json.loads(out.out)


def test_replay_reproduces_every_logged_command_bit_for_bit(run180, capsys):
    assert run180.dropped == 0 and len(run180.files) == 1
    # The recorded run did something worth replaying: planned, drove, e-stopped and resumed.
    assert "driving" in run180.modes and max(v for v, _ in run180.commands) > 0.3
    assert run180.commands[62] == (0.0, 0.0)
    rc, s = replay_json(capsys, run180.files[0])
    assert rc == 0 and s["match"] is True
    assert s["ticks"] == s["replayed"] == 180 and s["ticks_differing"] == 0 and s["commands_differing"] == 0
    # The goal's plan, then the robust profile's replans around the box in its obstacle memory.
    assert s["input_differences"] == 0 and s["first_divergence"] is None
    assert s["plans_computed"] == 1 + s["replans"] and s["replans"] >= 1
    assert s["speedup"] > 1.0  # offline, faster than the run took

    # Independently of the log's own records: the replayed commands are the ones the rig's core
    # sent to the wheels, as exact doubles.
    log = read_log(run180.files)
    cfg = config_from_metadata(log.run_meta)
    res = Replayer(log, cfg, log.grid).run()
    assert [tuple(c) for c in res.replayed_commands.tolist()] == run180.commands
    assert res.match


def test_override_shows_what_other_parameters_would_have_done(run180, capsys, tmp_path):
    png = tmp_path / "cmp.png"
    rc, s = replay_json(capsys, run180.files[0], "--set", "planner.local.k_v=0.5", "--plot", png)
    assert rc == 1 and s["match"] is False and s["overrides"] == ["planner.local.k_v=0.5"]
    f = s["first_divergence"]
    assert f is not None and 0 < f["tick"] < 180
    assert f["difference"].startswith(("command:", "planner_command:"))
    assert f["inputs_differing"] == []  # same observations; the parameters made the difference
    assert s["commands_differing"] > 0 and s["max_abs_difference"]["v"] > 0.01
    assert s["path"]["replayed_m"] != s["path"]["logged_m"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and s["plot"] == str(png)
    # The text report names tick, time, both commands.
    capsys.readouterr()
    assert main(["replay", str(run180.files[0]), "--set", "planner.local.k_v=0.5", "--no-progress"]) == 1
    text = capsys.readouterr().out
    assert f"first divergence at tick {f['tick']} (t = {f['time_s']:.3f} s)" in text
    assert "the difference comes from the overrides" in text


def test_bad_override_and_bad_files_are_one_line_errors(run180, capsys, tmp_path):
    capsys.readouterr()
    assert main(["replay", str(run180.files[0]), "--set", "planner.local.k_v=-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("agv replay: config error: --set planner.local.k_v=-1: planner.local.k_v:") and "\n" not in err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert main(["replay", str(junk)]) == 2
    assert capsys.readouterr().err.strip() == f"agv replay: {junk} is not an MCAP file (bad magic at byte 0)"
    assert main(["replay", str(tmp_path / "missing.mcap")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_truncated_log_is_recovered_and_its_complete_ticks_replayed(run180, capsys, tmp_path):
    data = run180.files[0].read_bytes()
    cut = tmp_path / "crashed.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    rc, s = replay_json(capsys, cut)
    assert rc == 0 and s["match"] is True
    assert 20 < s["replayed"] < 180 and s["replayed"] == s["ticks"]
    assert any("is truncated" in n and "complete ticks recovered" in n for n in s["notes"])
    # Cut inside the first chunk: nothing to replay, one clear line.
    head = tmp_path / "head.mcap"
    head.write_bytes(data[:300])
    capsys.readouterr()
    assert main(["replay", str(head)]) == 2
    err = capsys.readouterr().err
    assert "no /runtime/tick messages" in err and "\n" == err[-1] and err.count("\n") == 1


def test_missing_can_frames_are_named_as_the_input_that_differed(tmp_path, capsys):
    lossy = record_run(tmp_path, ticks=90, commands=GOAL, boxes=BOX, drop_rx=frozenset(range(300, 420)))
    rc, s = replay_json(capsys, lossy.files[0])
    assert rc == 1
    f = s["first_divergence"]
    assert f is not None
    assert any("/can/rx frames from seq 300 are missing" in x for x in f["inputs_differing"])
    assert any("/can/rx frames 300..419 are missing" in x for x in s["input_difference_examples"])
    assert any("odometry re-decoded" in x for x in f["inputs_differing"])
    # With the logged odometry the same log replays exactly.
    rc, s = replay_json(capsys, lossy.files[0], "--logged-odometry")
    assert rc == 0 and s["match"] is True


def test_replay_is_exact_while_the_safety_fields_limit_the_speed(tmp_path, capsys):
    """The fields' laws (measured speed from the recorded odometry, warning caps) are part of
    the tick: a run where they cut the planner's speed replays bit for bit."""
    run = record_run(tmp_path, ticks=120, commands={0: (GoalRequest(6.5, 8.0, "zenoh"),)},
                     boxes=(BoxObstacle((3.2, 8.0), (0.4, 0.4), 0.0),), overrides=["safety.fields.warning_time=2.0"])
    capped = 0
    with open(run.files[0], "rb") as f:
        for _, _, m in make_reader(f).iter_messages(topics=["/runtime/tick"]):
            out = json.loads(m.data)["output"]
            capped += out["allowed"] and out["command"]["v"] < out["planner_command"]["v"]
    assert capped >= 10  # the warning field held the robot below what the planner asked for
    rc, s = replay_json(capsys, run.files[0])
    assert rc == 0 and s["match"] is True and s["replayed"] == 120 and s["commands_differing"] == 0


def test_rotated_run_replays_across_its_files(tmp_path, capsys):
    run = record_run(tmp_path, ticks=120, commands=GOAL, boxes=BOX, recorder_sets=["recorder.max_file_seconds=2.0"])
    assert len(run.files) >= 2
    rc, s = replay_json(capsys, *run.files)
    assert rc == 0 and s["match"] is True and s["replayed"] == 120
    # A later file alone cannot match (the core's earlier state is not in it), and says so.
    rc, s = replay_json(capsys, run.files[1])
    assert rc == 1 and any("starts at tick" in n for n in s["notes"])


@pytest.mark.parametrize("path", [None, "config/sim.yaml", "config/robot.yaml"])
def test_run_metadata_rebuilds_the_exact_config(path):
    from agv_runtime.config import load_config
    from agv_runtime.runtime.run_metadata import run_metadata

    repo = Path(__file__).resolve().parents[1]
    cfg = load_config(None if path is None else repo / path, [])
    meta = run_metadata(cfg)
    assert all(isinstance(v, str) for v in meta.values())
    back = config_from_metadata(meta)
    assert back == cfg and back.base_dir == cfg.base_dir
    changed = config_from_metadata(meta, ["planner.global.risk_alpha=2.5"])
    assert changed.planner.global_.risk_alpha == 2.5 and changed != cfg


def _as_single_frame_log(src: Path, dst: Path) -> int:
    """``src`` rewritten as a runtime before CAN batching recorded it: every frame of a /can/rx or
    /can/tx agv.CanFrames batch becomes its own agv.CanFrame message (log time = the frame's,
    from its stamp and the file's clock offset); everything else is copied. Returns the frames."""
    old_schema = jsonschema.Draft7Validator(schema_json("agv.CanFrame"))
    frames = 0
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        summary = reader.get_summary()
        meta = list(reader.iter_metadata())
        offset = int(next(m for m in meta if m.name == "clock").metadata["wall_minus_monotonic_ns"])
        w = Writer(out)
        w.start(profile="", library="agv-runtime before agv.CanFrames")
        schema_ids, channel_ids = {}, {}
        for cid, ch in sorted(summary.channels.items()):
            name = summary.schemas[ch.schema_id].name
            if name == "agv.CanFrames":
                name = "agv.CanFrame"
            if name not in schema_ids:
                schema_ids[name] = w.register_schema(name, "jsonschema", schema_bytes(name))
            channel_ids[cid] = w.register_channel(ch.topic, "json", schema_ids[name])
        for m in meta:
            w.add_metadata(m.name, dict(m.metadata))
        for sch, ch, msg in reader.iter_messages(log_time_order=True):
            if sch.name != "agv.CanFrames":
                w.add_message(channel_ids[ch.id], msg.log_time, msg.data, msg.publish_time)
                continue
            batch = json.loads(msg.data)
            for fr in batch["frames"]:
                t_ns = int(round(fr["stamp"] * 1e9)) + offset
                body = {"timestamp": {"sec": t_ns // 10**9, "nsec": t_ns % 10**9}, "direction": batch["direction"], **fr}
                old_schema.validate(body)
                w.add_message(channel_ids[ch.id], t_ns, json.dumps(body).encode(), t_ns)
                frames += 1
        w.finish()
    return frames


def test_can_frames_are_recorded_in_batches_and_old_single_frame_logs_still_replay(run180, capsys, tmp_path):
    log = read_log(run180.files)
    with open(run180.files[0], "rb") as f:
        summary = make_reader(f).get_summary()
    counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    # 180 ticks of 4 TPDOs every 10 ms: ~20 frames per tick, recorded as at most a few messages per tick.
    assert len(log.can_rx) > 15 * 180 and counts["/can/rx"] <= 2 * 180
    assert [c.seq for c in log.can_rx] == list(range(len(log.can_rx)))
    old = tmp_path / "before_batching.mcap"
    assert _as_single_frame_log(run180.files[0], old) == len(log.can_rx)
    old_log = read_log([old])
    assert old_log.can_rx == log.can_rx
    with open(old, "rb") as f:
        old_summary = make_reader(f).get_summary()
    assert {s.name for s in old_summary.schemas.values()} >= {"agv.CanFrame"}
    rc, s = replay_json(capsys, old)
    assert rc == 0 and s["match"] is True and s["replayed"] == 180 and s["input_differences"] == 0
