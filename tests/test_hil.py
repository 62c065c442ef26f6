"""HIL in real time: the unmodified runtime against the mocks fed by the world simulator reaches a
goal around an unknown post; its MCAP log holds every channel with valid JSON and the Foxglove
schema names, and the /runtime/tick records replay every command bit for bit."""

from __future__ import annotations

import base64
import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from agv_runtime.control.safety import StopReason
from agv_runtime.devtools.sim.hil import HilError, hil_config, run_hil
from agv_runtime.devtools.sim.scenario import load_scenario, scenario_config
from agv_runtime.drivers.lms111 import MountPose, decode_frame
from agv_runtime.planning.map_io import load_map
from agv_runtime.recorder import CHANNELS
from agv_runtime.runtime import tick_record as tr
from agv_runtime.runtime.core import RuntimeCore
from agv_runtime.runtime.device_settings import lidar_settings

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "tests" / "data" / "hil_short.yaml"


@pytest.mark.timeout(90)
def test_hil_reaches_goal_and_the_log_replays_exactly(tmp_path):
    seen = []
    result = run_hil(SCENARIO, out_dir=tmp_path, progress=seen.append)
    s = result.summary
    assert s.reached and not s.collision, s.to_json()
    assert s.min_clearance_m > 0.0 and s.path_length_m > 4.5 and s.ticks > 100
    assert seen and seen[-1].dist_to_goal < 1.0
    assert result.png_path is not None and result.png_path.stat().st_size > 10_000
    assert len(result.mcap_paths) == 1

    # Every channel, valid JSON against its schema, Foxglove names.
    with open(result.mcap_paths[0], "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        assert {t: s.name for t, s in schemas.items()} == {c.topic: c.schema for c in CHANNELS}
        telegrams, ticks, counts = {}, [], {}
        validators = {t: jsonschema.Draft7Validator(json.loads(s.data)) for t, s in schemas.items()}
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            body = json.loads(message.data)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if counts[channel.topic] <= 20 or channel.topic == "/runtime/tick":
                validators[channel.topic].validate(body)
            if channel.topic == "/lidar/telegram":
                telegrams[body["seq"]] = base64.b64decode(body["data"])
            elif channel.topic == "/runtime/tick":
                ticks.append(tr.decode(body))
    assert set(counts) == {c.topic for c in CHANNELS}, "every channel has messages"
    assert schemas["/scan"].name == "foxglove.LaserScan" and schemas["/tf"].name == "foxglove.FrameTransform"
    assert len(ticks) == s.ticks and sorted(r.tick for r in ticks) == list(range(s.ticks))
    assert sorted(telegrams) == list(range(len(telegrams))), "telegram seq has no gaps"

    # Replay: a fresh core fed the decoded raw telegrams and the recorded odometry/commands.
    scn = load_scenario(SCENARIO)
    cfg = hil_config(scenario_config(scn, REPO / "config" / "sim.yaml"), scn, lidar_port=1, can_interface="virtual",
                     can_channel="x", zenoh_port=1, out_dir=tmp_path)
    core = RuntimeCore(cfg, load_map(scn.map_path))
    mount = MountPose.from_settings(lidar_settings(cfg.lidar))
    jobs = {}
    obstacle_stops = 0
    ticks.sort(key=lambda r: r.tick)
    for rec in ticks:
        for d in rec.delivered:
            outcome = core.compute_plan(jobs.pop(d.job_id))
            assert (outcome.plan is not None) == d.ok
            core.deliver_plan(outcome)
        scan = None
        if rec.scan is not None:
            scan = decode_frame(telegrams[rec.scan.telegram_seq], cfg.lidar.dialect, mount, rec.scan.stamp,
                                cfg.lidar.range_min, cfg.lidar.range_max).scan
        out = core.tick(rec.inputs(scan))
        if out.plan_job is not None:
            jobs[out.plan_job.job_id] = out.plan_job
        assert tr.first_difference(rec.result, tr.TickResult.of(out)) is None, f"tick {rec.tick}"
        obstacle_stops += StopReason.OBSTACLE in out.safety.reasons
    assert any(r.delivered for r in ticks) and any(r.result.command[0] > 0.3 for r in ticks)
    # The planner passes the post with its own margin: the protective stop never fires.
    assert obstacle_stops == 0

    # The operator's tool on the same log: `agv replay` re-decodes the telegrams and the CAN
    # frames itself (no recorded odometry), takes the config from the log, and matches exactly.
    proc = subprocess.run([sys.executable, "-m", "agv_runtime", "replay", str(result.mcap_paths[0]), "--json",
                           "--no-progress"], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads(proc.stdout)
    assert report["match"] and report["ticks"] == s.ticks and report["input_differences"] == 0, report


def test_vcan_mode_refuses_clearly_without_vcan0(tmp_path):
    if Path("/sys/class/net/vcan0").exists():
        pytest.skip("vcan0 exists here; the refusal path is for machines without it")
    with pytest.raises(HilError, match="vcan0"):
        run_hil(SCENARIO, can_mode="vcan", out_dir=tmp_path)


def test_bad_arguments(tmp_path):
    with pytest.raises(HilError, match="unknown can mode"):
        run_hil(SCENARIO, can_mode="udp", out_dir=tmp_path)
    with pytest.raises(ValueError, match="real time"):
        run_hil(SCENARIO, out_dir=tmp_path, realtime=False)
