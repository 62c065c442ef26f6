"""The /runtime/tick record: lossless JSON round trip, schema-valid, and enough to replay a
closed-loop run's commands exactly with a fresh RuntimeCore."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from agv_runtime.config import load_config
from agv_runtime.devtools.sim.raycast import LidarModel, simulate_scan
from agv_runtime.devtools.sim.robot import DriveGeometry, RobotState, step_robot
from agv_runtime.devtools.sim.world import BoxObstacle, World
from agv_runtime.planning.map_io import load_map
from agv_runtime.recorder import messages as msgs
from agv_runtime.recorder.schemas import schema_json
from agv_runtime.runtime import tick_record as tr
from agv_runtime.runtime.core import EStop, GoalRequest, Release, RuntimeCore, SetPose, TickInputs
from agv_runtime.types import Pose2D, WheelOdometry

REPO = Path(__file__).resolve().parents[1]


def closed_loop(ticks=150):
    cfg = load_config(REPO / "config" / "sim.yaml", ["mission.initial_pose=[2.0, 8.0, 0.0]"])
    grid = load_map(REPO / "config" / "scenarios" / "maps" / "hall.yaml")
    core = RuntimeCore(cfg, grid)
    world = World(grid, boxes=(BoxObstacle((8.0, 8.0), (1.0, 2.0), 0.0),))
    geom = DriveGeometry(cfg.drives.wheel_radius, cfg.drives.track_width, cfg.drives.max_wheel_rad_s, 40.0)
    model = LidarModel.lms111(0.5, 50.0, 0.01)
    rng = np.random.default_rng(1)
    state = RobotState(Pose2D(2.0, 8.0, 0.0))
    commands = {0: (GoalRequest(14.0, 8.0, "zenoh"),), 50: (EStop("test"),), 70: (Release(),),
                100: (SetPose(Pose2D(2.1, 8.0, 0.01), rough=False),)}
    scans, records = [], []
    pending = []
    T = cfg.control.period
    for k in range(ticks):
        t = 10.0 + k * T
        sim = simulate_scan(world, state.pose, t - 0.004, model, rng)
        seq = 3 * k + 7  # telegram numbers need not be dense
        odom = WheelOdometry(t - 0.01, state.left_pos_rad * geom.wheel_radius, state.right_pos_rad * geom.wheel_radius)
        delivered = list(pending)
        for outcome in delivered:
            core.deliver_plan(outcome)
        pending = []
        inp = TickInputs(now=t, scan=sim.scan, scan_seq=seq, odometry=odom, odometry_seq=k,
                         overrun_streak=0, commands=commands.get(k, ()))
        out = core.tick(inp)
        if out.plan_job is not None:
            pending.append(core.compute_plan(out.plan_job))
        records.append(tr.make_record(k, inp, out, scan=tr.ScanRef(seq, sim.scan.stamp, t - 0.001),
                                      odometry_can_rx_seq=5 * k, delivered=delivered))
        scans.append(sim.scan)
        state, _ = step_robot(state, out.wheels[0], out.wheels[1], T, geom, substeps=2)
    return cfg, grid, records, scans


def test_round_trip_is_lossless_and_schema_valid():
    cfg, grid, records, scans = closed_loop(120)
    schema = schema_json(tr.SCHEMA)
    assert any(r.delivered for r in records) and any(r.commands for r in records)
    assert any(r.result.plan_job is not None for r in records)
    for rec in records:
        body = msgs.runtime_tick(tr.encode(rec), 1_700_000_000_000_000_000)
        wire = json.loads(msgs.encode(body))
        jsonschema.validate(wire, schema)
        back = tr.decode(wire)
        assert back == rec


def test_replay_from_records_reproduces_every_command():
    cfg, grid, records, scans = closed_loop(150)
    wire = [json.loads(msgs.encode(tr.encode(r))) for r in records]
    core = RuntimeCore(cfg, grid)
    jobs = {}
    for body, scan in zip(wire, scans):
        rec = tr.decode(body)
        for d in rec.delivered:
            outcome = core.compute_plan(jobs.pop(d.job_id))
            assert (outcome.plan is not None) == d.ok
            core.deliver_plan(outcome)
        out = core.tick(rec.inputs(scan))
        if out.plan_job is not None:
            jobs[out.plan_job.job_id] = out.plan_job
        assert tr.first_difference(rec.result, tr.TickResult.of(out)) is None, rec.tick
    moving = [r for r in records if r.result.command[0] > 0.0]
    assert moving, "the robot drove"


def test_bad_bodies_name_the_field():
    cfg, grid, records, scans = closed_loop(3)
    body = json.loads(msgs.encode(tr.encode(records[-1])))
    del body["output"]["command"]
    with pytest.raises(tr.TickRecordError, match="output.command"):
        tr.decode(body)
    body = json.loads(msgs.encode(tr.encode(records[-1])))
    body["version"] = 99
    with pytest.raises(tr.TickRecordError, match="version 99"):
        tr.decode(body)
    with pytest.raises(tr.TickRecordError, match="scan"):
        records[-1].inputs(None)
