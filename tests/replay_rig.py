"""A lockstep stand-in for the `agv run` shell that records what the app records for replay.

Until the live runtime lands, this drives :class:`RuntimeCore` in simulated time against the
simulator's world and writes an MCAP file with the real :class:`McapRecorder`:

* ``/lidar/telegram``: real LMDscandata telegrams (``encode_scandata`` of the ray-cast ranges,
  as the mock LMS111 sends them), numbered by ``seq``; the scan the core sees is decoded from
  those bytes with ``agv_runtime.drivers.lms111.decode_frame``, as the LiDAR client does;
* ``/can/rx``: the drives' TPDO frames (statusword, velocity actual, position actual) built
  from the simulated wheels with the drive profile, numbered by ``seq`` (batched by the writer
  as in the app: it is kicked once per tick); wheel odometry is decoded from them with the
  drive driver's :class:`FeedbackDecoder`;
* ``/runtime/tick``: ``tick_record.encode(make_record(...))`` of every tick, plan outcomes
  delivered ``plan_delay`` ticks after the job was asked for (a worker thread's latency);
* the ``run`` metadata of :func:`agv_runtime.runtime.run_metadata.run_metadata` and ``/map``.

Times: simulated seconds from ``t0`` on the core's clock; wall clock fixed so files are
reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import can
import numpy as np

from agv_runtime.config import Config, load_config
from agv_runtime.devtools.sim.raycast import LidarModel, simulate_scan
from agv_runtime.devtools.sim.robot import DriveGeometry, RobotState, step_robot
from agv_runtime.devtools.sim.world import BoxObstacle, World
from agv_runtime.drivers.cia402 import codec
from agv_runtime.drivers.cia402.feedback import FeedbackDecoder
from agv_runtime.drivers.cia402.profiles import LEFT, RIGHT
from agv_runtime.drivers.lms111 import MountPose, decode_frame, encode_scandata
from agv_runtime.drivers.lms111.commands import FOV_START
from agv_runtime.drivers.lms111.scandata import Channel, ScanData
from agv_runtime.planning.map_io import load_map
from agv_runtime.recorder import McapRecorder
from agv_runtime.runtime import tick_record as tr
from agv_runtime.runtime.core import CoreCommand, GoalRequest, RuntimeCore, TickInputs
from agv_runtime.runtime.device_settings import drive_settings, lidar_settings
from agv_runtime.runtime.run_metadata import run_metadata
from agv_runtime.types import Pose2D

REPO = Path(__file__).resolve().parents[1]
HALL = REPO / "config" / "scenarios" / "maps" / "hall.yaml"
STATUS_OPERATION_ENABLED = 0x0637


@dataclass
class RecordedRun:
    files: list[Path]
    cfg: Config
    ticks: int
    commands: list[tuple[float, float]]  # (v, omega) per tick, what went to the wheels
    poses: list[Pose2D]  # true poses after each tick
    dropped: int
    modes: list[str] = field(default_factory=list)


def _telegram(ranges_sick: np.ndarray, resolution_deg: float, frequency: float, k: int, t_us: int,
              dialect: str) -> bytes:
    res = int(round(resolution_deg * 10000))
    ok = (ranges_sick > 0.0) & np.isfinite(ranges_sick)
    dist = np.where(ok, np.rint(np.where(ok, ranges_sick, 0.0) * 1000.0), 0).astype(np.uint16)
    data = ScanData(telegram_counter=k & 0xFFFF, scan_counter=k & 0xFFFF, time_since_startup_us=t_us & 0xFFFFFFFF,
                    time_of_transmission_us=(t_us + 3100) & 0xFFFFFFFF, scan_frequency=int(round(frequency * 100)),
                    channels16=(Channel("DIST1", 1.0, 0.0, FOV_START, res, dist, 16),))
    return encode_scandata(data, dialect)


def _tpdo_frames(decoder: FeedbackDecoder, state: RobotState) -> list[can.Message]:
    """The TPDOs the drives send for the wheel state (counts wrap like the drive's int32)."""
    prof, sc = decoder.profile, decoder.scaling
    counts = {side: int(math.floor(sc.polarity[side] * q * sc.encoder_cpr * sc.gear_ratio / (2.0 * math.pi)))
              for side, q in ((LEFT, state.left_pos_rad), (RIGHT, state.right_pos_rad))}
    vel = {side: int(round(sc.motor_rpm(side, w) * prof.feedback_units_per_rpm))
           for side, w in ((LEFT, state.left_rad_s), (RIGHT, state.right_rad_s))}
    out = []
    for node in prof.nodes:
        for tpdo in node.tpdos:
            values = []
            for e in tpdo.entries:
                if e.field == "statusword":
                    values.append(STATUS_OPERATION_ENABLED)
                elif e.field == "velocity":
                    values.append(vel[e.side])
                else:
                    c = (counts[e.side] + 2**31) % 2**32 - 2**31
                    values.append(c)
            out.append(can.Message(arbitration_id=tpdo.cob_id, data=codec.pack_pdo(tuple(values), tpdo.dtypes),
                                   is_extended_id=False))
    return out


def record_run(out_dir: Path, ticks: int = 200, overrides: Sequence[str] = (), plan_delay: int = 2,
               commands: Optional[dict[int, tuple[CoreCommand, ...]]] = None, t0: float = 100.0,
               tpdo_period: float = 0.01, noise_std: float = 0.01, seed: int = 3,
               boxes=(BoxObstacle((8.0, 8.0), (1.0, 2.0), 0.0),), start=Pose2D(2.0, 8.0, 0.0),
               recorder_sets: Sequence[str] = (), drop_rx: frozenset = frozenset()) -> RecordedRun:
    """Run ``ticks`` control ticks and record them to a fresh MCAP file in ``out_dir``.
    ``drop_rx``: /can/rx seqs decoded live but not recorded (a lossy recording)."""
    out_dir = Path(out_dir)
    cfg = load_config(REPO / "config" / "sim.yaml", [
        f"mission.initial_pose=[{start.x}, {start.y}, {start.theta}]", f"recorder.dir={out_dir}",
        "recorder.fsync=false", f"map.file={HALL}", *recorder_sets, *overrides])
    grid = load_map(HALL)
    core = RuntimeCore(cfg, grid)
    world = World(grid, boxes=tuple(boxes))
    T = cfg.control.period
    li = cfg.lidar
    model = LidarModel.lms111(li.resolution, li.frequency, noise_std)
    mount = MountPose.from_settings(lidar_settings(li))
    geom = DriveGeometry(cfg.drives.wheel_radius, cfg.drives.track_width, cfg.drives.max_wheel_rad_s, 40.0)
    rng = np.random.default_rng(seed)
    decoder = FeedbackDecoder.from_settings(drive_settings(cfg.drives))
    sim_now = [t0]
    rec = McapRecorder(cfg.recorder, out_dir, robot_id=cfg.telemetry.robot_id, clock=lambda: sim_now[0],
                       wall_clock=lambda: 1.7e9 + sim_now[0], metadata=run_metadata(cfg, grid),
                       wake_per_message=False)
    rec.start()
    rec.set_map(grid, t0)
    commands = dict(commands if commands is not None else {0: (GoalRequest(14.0, 8.0, "zenoh"),)})
    state = RobotState(start)
    scan_period = 1.0 / li.frequency
    next_scan = t0 - 0.5 * scan_period
    next_tpdo = t0 - 0.5 * tpdo_period
    tel_seq, rx_seq, odo_seq = 0, -1, -1
    newest_scan = None  # (seq, Scan, received_at)
    odometry, odo_frames = None, 0
    pending: list[tuple[int, object]] = []  # (deliver before this tick, outcome)
    run = RecordedRun([], cfg, ticks, [], [], 0)
    for k in range(ticks):
        now = t0 + k * T
        # Sensor traffic since the previous tick, in time order.
        while next_scan <= now or next_tpdo <= now:
            if next_scan <= next_tpdo:
                stamp = next_scan
                sim = simulate_scan(world, state.pose, stamp, model, rng)
                raw = _telegram(sim.sick_ranges, li.resolution, li.frequency, tel_seq, int(stamp * 1e6), li.dialect)
                received = stamp + 0.004
                sim_now[0] = received
                rec.record_lidar_telegram(raw, received, li.dialect, tel_seq)
                frame = decode_frame(raw, li.dialect, mount, stamp=stamp, range_min=li.range_min,
                                     range_max=li.range_max, received_at=received)
                newest_scan = (tel_seq, frame.scan, received)
                tel_seq += 1
                next_scan += scan_period
            else:
                t = next_tpdo
                sim_now[0] = t
                for msg in _tpdo_frames(decoder, state):
                    rx_seq += 1
                    if rx_seq not in drop_rx:
                        rec.record_can_frame("rx", msg, t, rx_seq)
                    decoder.on_frame(msg.arbitration_id, bytes(msg.data), t)
                next_tpdo += tpdo_period
        sim_now[0] = now
        if decoder.frames != odo_frames:
            odo_frames = decoder.frames
            odometry = decoder.odometry(cfg.drives.wheel_radius)
            odo_seq += 1
        delivered = [o for due, o in pending if due <= k]
        pending = [(due, o) for due, o in pending if due > k]
        for outcome in delivered:
            core.deliver_plan(outcome)
            if outcome.plan is not None:
                rec.record_plan(outcome.plan.path_xy, outcome.plan.key_points_xy, now)
        scan_ref = None if newest_scan is None else tr.ScanRef(newest_scan[0], newest_scan[1].stamp, newest_scan[2])
        inp = TickInputs(now=now, scan=None if newest_scan is None else newest_scan[1],
                         scan_seq=-1 if newest_scan is None else newest_scan[0], odometry=odometry,
                         odometry_seq=odo_seq, commands=tuple(commands.get(k, ())))
        out = core.tick(inp)
        if out.plan_job is not None:
            pending.append((k + plan_delay, core.compute_plan(out.plan_job)))
        record = tr.make_record(k, inp, out, scan=scan_ref, odometry_can_rx_seq=rx_seq, delivered=delivered)
        rec.record_tick(tr.encode(record), now)
        rec.record_command(out.command, now, out.planner_command, out.wheels, out.safety.allowed)
        if out.pose is not None:
            rec.record_pose(out.pose.pose, now)
        rec.kick()  # once per tick, after it, as the app does
        run.commands.append((out.command.v, out.command.omega))
        run.modes.append(out.mode)
        # The wheels follow the command until the next tick (sensor traffic in between is
        # produced from the state at its start: good enough at T = 50 ms for this rig).
        state, _ = step_robot(state, out.wheels[0], out.wheels[1], T, geom, substeps=4)
        run.poses.append(state.pose)
    sim_now[0] = t0 + ticks * T
    status = rec.close(timeout=10.0)
    run.files = list(rec.files)
    run.dropped = status.dropped
    return run
