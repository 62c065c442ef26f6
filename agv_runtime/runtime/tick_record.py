"""The `/runtime/tick` record: everything one control tick used and produced (pure codec).

One record per tick, written by the live runtime to MCAP (schema ``agv.RuntimeTick``) so that
offline replay can rebuild the exact :class:`~agv_runtime.runtime.core.TickInputs` of every
tick from the raw log and check the outputs bit for bit:

* the scan is referenced, not copied: ``scan.telegram_seq`` is the ``seq`` of the raw
  ``/lidar/telegram`` message it was decoded from, ``scan.stamp`` the :class:`Scan` stamp the
  live decoder gave it (replay calls ``agv_runtime.drivers.lms111.decode_frame(raw, dialect, mount,
  stamp=scan.stamp)``). The core's ``scan_seq`` is the telegram sequence number.
* the odometry value is stored whole (stamp, cumulative wheel arc lengths in m) with the
  core's ``odometry_seq`` and ``can_rx_seq``: the ``seq`` of the last ``/can/rx`` frame the
  drive controller had processed when the tick read its feedback (the value is a function of
  all ``/can/rx`` frames up to and including it).
* ``delivered``: plan outcomes handed to the core with ``deliver_plan`` just before this tick,
  in order (job id, ok or the planner's error). Replay recomputes the plan of each job with
  ``RuntimeCore.compute_plan`` (deterministic) and delivers it at the same place.
* ``commands``: the core commands given to this tick, in order (goal, estop, release, set_pose,
  cancel, pause, resume; a goal's optional heading, tolerances and speed caps only when set).
* ``output``: what the tick returned (planner command, final command, wheel speeds, safety
  verdict, mode, the plan job it asked for, events).

Floats survive the JSON round trip exactly (Python writes the shortest repr that reads back to
the same double), so a decoded record compares with ``==``. Units: seconds on the runtime's
monotonic clock, metres, radians, wheel rad/s (+ = robot forward); map frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Optional

from agv_runtime.runtime.core import (
    CancelGoal,
    CoreCommand,
    EStop,
    GoalRequest,
    Pause,
    PlanOutcome,
    Release,
    Resume,
    SetPose,
    TickInputs,
    TickOutput,
)
from agv_runtime.types import Pose2D, Scan, WheelOdometry

TOPIC = "/runtime/tick"
SCHEMA = "agv.RuntimeTick"
VERSION = 1


class TickRecordError(ValueError):
    """A `/runtime/tick` body that does not decode; the message names the field."""


@dataclass(frozen=True)
class ScanRef:
    """The scan a tick used: ``telegram_seq`` = ``seq`` of its ``/lidar/telegram`` message,
    ``stamp`` = the Scan's stamp (s), ``received_at`` = when the telegram was complete (s)."""

    telegram_seq: int
    stamp: float
    received_at: float


@dataclass(frozen=True)
class OdometryRef:
    """The odometry a tick used: the value, the core's ``seq`` and the ``seq`` of the last
    ``/can/rx`` frame processed before it was read (-1 before any frame)."""

    odometry: WheelOdometry
    seq: int
    can_rx_seq: int


@dataclass(frozen=True)
class Delivered:
    """A plan outcome delivered just before the tick."""

    job_id: int
    ok: bool
    error: str = ""
    error_type: str = ""

    @classmethod
    def of(cls, outcome: PlanOutcome) -> Delivered:
        return cls(int(outcome.job_id), outcome.plan is not None, outcome.error, outcome.error_type)


@dataclass(frozen=True)
class JobRef:
    """The plan job a tick asked for (start/goal m, map frame; obstacle point count)."""

    job_id: int
    reason: str
    start_xy: tuple[float, float]
    goal_xy: tuple[float, float]
    obstacles: int


@dataclass(frozen=True)
class TickResult:
    """The outputs replay must reproduce exactly."""

    planner_command: tuple[float, float]  # (v m/s, omega rad/s) before safety
    command: tuple[float, float]  # after safety: what went to the wheels
    wheels: tuple[float, float]  # (left, right) rad/s at the wheel
    health: str
    allowed: bool
    reasons: tuple[str, ...]
    mode: str
    plan_job: Optional[JobRef]
    events: tuple[str, ...]

    @classmethod
    def of(cls, out: TickOutput) -> TickResult:
        job = out.plan_job
        ref = None
        if job is not None:
            n = 0 if job.obstacles_xy is None else int(len(job.obstacles_xy))
            ref = JobRef(int(job.job_id), str(job.reason), (float(job.start_xy[0]), float(job.start_xy[1])),
                         (float(job.goal_xy[0]), float(job.goal_xy[1])), n)
        return cls(
            planner_command=(float(out.planner_command.v), float(out.planner_command.omega)),
            command=(float(out.command.v), float(out.command.omega)),
            wheels=(float(out.wheels[0]), float(out.wheels[1])),
            health=out.safety.health.value,
            allowed=bool(out.safety.allowed),
            reasons=tuple(out.safety.reason_names()),
            mode=str(out.mode),
            plan_job=ref,
            events=tuple(str(e) for e in out.events),
        )


@dataclass(frozen=True)
class TickRecord:
    """One tick: index, time ``now`` (s), inputs by reference and the outputs."""

    tick: int
    now: float
    scan: Optional[ScanRef]
    odometry: Optional[OdometryRef]
    drive_fault: bool
    lidar_connected: bool
    overrun_streak: int
    commands: tuple[CoreCommand, ...]
    delivered: tuple[Delivered, ...]
    result: TickResult

    def inputs(self, scan: Optional[Scan]) -> TickInputs:
        """The exact TickInputs of this tick, given the scan decoded from the referenced
        telegram (``None`` when the record has no scan)."""
        if (scan is None) != (self.scan is None):
            raise TickRecordError("inputs(): a scan must be given exactly when the record references one")
        return TickInputs(
            now=self.now,
            scan=scan,
            scan_seq=-1 if self.scan is None else self.scan.telegram_seq,
            odometry=None if self.odometry is None else self.odometry.odometry,
            odometry_seq=-1 if self.odometry is None else self.odometry.seq,
            drive_fault=self.drive_fault,
            lidar_connected=self.lidar_connected,
            overrun_streak=self.overrun_streak,
            commands=self.commands,
        )


# ----------------------------------------------------------------------------- build
def make_record(tick: int, inp: TickInputs, out: TickOutput, *, scan: Optional[ScanRef],
                odometry_can_rx_seq: int, delivered: Sequence[PlanOutcome] = ()) -> TickRecord:
    """The record of a tick that ran ``core.tick(inp) -> out``. ``scan`` must reference the
    telegram whose sequence number is ``inp.scan_seq``."""
    if (scan is None) != (inp.scan is None):
        raise TickRecordError("make_record: scan reference and TickInputs.scan disagree")
    if scan is not None and scan.telegram_seq != inp.scan_seq:
        raise TickRecordError(f"make_record: scan_seq {inp.scan_seq} != telegram_seq {scan.telegram_seq}")
    odo = None
    if inp.odometry is not None:
        odo = OdometryRef(inp.odometry, int(inp.odometry_seq), int(odometry_can_rx_seq))
    return TickRecord(
        tick=int(tick), now=float(inp.now), scan=scan, odometry=odo, drive_fault=bool(inp.drive_fault),
        lidar_connected=bool(inp.lidar_connected), overrun_streak=int(inp.overrun_streak),
        commands=tuple(inp.commands), delivered=tuple(Delivered.of(o) for o in delivered),
        result=TickResult.of(out),
    )


# ----------------------------------------------------------------------------- encode
# The optional GoalRequest fields (heading, tolerances, speed caps), in the record as numbers.
GOAL_OPTIONS = ("theta", "tolerance", "theta_tolerance", "max_speed", "max_omega")


def _f(v: float) -> Optional[float]:
    v = float(v)
    return v if math.isfinite(v) else None


def encode_command(cmd: CoreCommand) -> dict[str, Any]:
    if isinstance(cmd, GoalRequest):
        body = {"type": "goal", "x": float(cmd.x), "y": float(cmd.y), "source": str(cmd.source)}
        for name in GOAL_OPTIONS:  # written only when set, so plain goals read as before
            value = getattr(cmd, name)
            if value is not None:
                body[name] = float(value)
        return body
    if isinstance(cmd, EStop):
        return {"type": "estop", "reason": str(cmd.reason)}
    if isinstance(cmd, Release):
        return {"type": "release"}
    if isinstance(cmd, SetPose):
        return {"type": "set_pose", "x": float(cmd.pose.x), "y": float(cmd.pose.y), "theta": float(cmd.pose.theta),
                "rough": bool(cmd.rough)}
    if isinstance(cmd, CancelGoal):
        return {"type": "cancel"}
    if isinstance(cmd, Pause):
        return {"type": "pause"}
    if isinstance(cmd, Resume):
        return {"type": "resume"}
    raise TickRecordError(f"unknown core command {type(cmd).__name__}")


def encode(rec: TickRecord) -> dict[str, Any]:
    """JSON-ready body (without ``timestamp``, which the recorder adds)."""
    r = rec.result
    body: dict[str, Any] = {
        "version": VERSION,
        "tick": rec.tick,
        "now": rec.now,
        "scan": None if rec.scan is None else {
            "telegram_seq": rec.scan.telegram_seq, "stamp": rec.scan.stamp, "received_at": rec.scan.received_at},
        "odometry": None if rec.odometry is None else {
            "stamp": float(rec.odometry.odometry.stamp), "left_m": float(rec.odometry.odometry.left_m),
            "right_m": float(rec.odometry.odometry.right_m), "seq": rec.odometry.seq,
            "can_rx_seq": rec.odometry.can_rx_seq},
        "drive_fault": rec.drive_fault,
        "lidar_connected": rec.lidar_connected,
        "overrun_streak": rec.overrun_streak,
        "commands": [encode_command(c) for c in rec.commands],
        "delivered": [{"job_id": d.job_id, "ok": d.ok, "error": d.error, "error_type": d.error_type}
                      for d in rec.delivered],
        "output": {
            "planner_command": {"v": r.planner_command[0], "omega": r.planner_command[1]},
            "command": {"v": r.command[0], "omega": r.command[1]},
            "wheels": {"left": r.wheels[0], "right": r.wheels[1]},
            "health": r.health,
            "allowed": r.allowed,
            "reasons": list(r.reasons),
            "mode": r.mode,
            "plan_job": None if r.plan_job is None else {
                "job_id": r.plan_job.job_id, "reason": r.plan_job.reason,
                "start": [_f(r.plan_job.start_xy[0]), _f(r.plan_job.start_xy[1])],
                "goal": [_f(r.plan_job.goal_xy[0]), _f(r.plan_job.goal_xy[1])],
                "obstacles": r.plan_job.obstacles},
            "events": list(r.events),
        },
    }
    return body


# ----------------------------------------------------------------------------- decode
def _get(d: Mapping[str, Any], key: str, where: str, kind: type | tuple[type, ...]) -> Any:
    if not isinstance(d, Mapping) or key not in d:
        raise TickRecordError(f"/runtime/tick: missing field {where}{key}")
    v = d[key]
    if kind is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise TickRecordError(f"/runtime/tick: {where}{key} must be a number, got {v!r}")
        return float(v)
    if kind is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise TickRecordError(f"/runtime/tick: {where}{key} must be an integer, got {v!r}")
        return v
    if not isinstance(v, kind):
        raise TickRecordError(f"/runtime/tick: {where}{key} has the wrong type ({type(v).__name__})")
    return v


def decode_command(d: Mapping[str, Any]) -> CoreCommand:
    kind = _get(d, "type", "commands[].", str)
    w = f"commands[{kind}]."
    if kind == "goal":
        options = {name: _get(d, name, w, float) for name in GOAL_OPTIONS if d.get(name) is not None}
        return GoalRequest(_get(d, "x", w, float), _get(d, "y", w, float), _get(d, "source", w, str), **options)
    if kind == "estop":
        return EStop(_get(d, "reason", w, str))
    if kind == "release":
        return Release()
    if kind == "set_pose":
        return SetPose(Pose2D(_get(d, "x", w, float), _get(d, "y", w, float), _get(d, "theta", w, float)),
                       _get(d, "rough", w, bool))
    if kind == "cancel":
        return CancelGoal()
    if kind == "pause":
        return Pause()
    if kind == "resume":
        return Resume()
    raise TickRecordError(f"/runtime/tick: unknown command type {kind!r}")


def _xy(v: Any, where: str) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        raise TickRecordError(f"/runtime/tick: {where} must be [x, y]")
    return (math.nan if v[0] is None else float(v[0]), math.nan if v[1] is None else float(v[1]))


def decode(body: Mapping[str, Any]) -> TickRecord:
    """A :class:`TickRecord` from a decoded JSON body; :class:`TickRecordError` names the field."""
    version = _get(body, "version", "", int)
    if version != VERSION:
        raise TickRecordError(f"/runtime/tick: version {version} is not supported (this build reads {VERSION})")
    s = body.get("scan")
    scan = None
    if s is not None:
        scan = ScanRef(_get(s, "telegram_seq", "scan.", int), _get(s, "stamp", "scan.", float),
                       _get(s, "received_at", "scan.", float))
    o = body.get("odometry")
    odo = None
    if o is not None:
        odo = OdometryRef(
            WheelOdometry(_get(o, "stamp", "odometry.", float), _get(o, "left_m", "odometry.", float),
                          _get(o, "right_m", "odometry.", float)),
            _get(o, "seq", "odometry.", int), _get(o, "can_rx_seq", "odometry.", int))
    out = _get(body, "output", "", Mapping)
    pc = _get(out, "planner_command", "output.", Mapping)
    cc = _get(out, "command", "output.", Mapping)
    wh = _get(out, "wheels", "output.", Mapping)
    pj = out.get("plan_job")
    job = None
    if pj is not None:
        job = JobRef(_get(pj, "job_id", "output.plan_job.", int), _get(pj, "reason", "output.plan_job.", str),
                     _xy(pj.get("start"), "output.plan_job.start"), _xy(pj.get("goal"), "output.plan_job.goal"),
                     _get(pj, "obstacles", "output.plan_job.", int))
    result = TickResult(
        planner_command=(_get(pc, "v", "output.planner_command.", float), _get(pc, "omega", "output.planner_command.", float)),
        command=(_get(cc, "v", "output.command.", float), _get(cc, "omega", "output.command.", float)),
        wheels=(_get(wh, "left", "output.wheels.", float), _get(wh, "right", "output.wheels.", float)),
        health=_get(out, "health", "output.", str),
        allowed=_get(out, "allowed", "output.", bool),
        reasons=tuple(_get(out, "reasons", "output.", list)),
        mode=_get(out, "mode", "output.", str),
        plan_job=job,
        events=tuple(_get(out, "events", "output.", list)),
    )
    delivered = tuple(
        Delivered(_get(d, "job_id", "delivered[].", int), _get(d, "ok", "delivered[].", bool),
                  _get(d, "error", "delivered[].", str), _get(d, "error_type", "delivered[].", str))
        for d in _get(body, "delivered", "", list))
    return TickRecord(
        tick=_get(body, "tick", "", int),
        now=_get(body, "now", "", float),
        scan=scan,
        odometry=odo,
        drive_fault=_get(body, "drive_fault", "", bool),
        lidar_connected=_get(body, "lidar_connected", "", bool),
        overrun_streak=_get(body, "overrun_streak", "", int),
        commands=tuple(decode_command(c) for c in _get(body, "commands", "", list)),
        delivered=delivered,
        result=result,
    )


def first_difference(recorded: TickResult, replayed: TickResult) -> Optional[str]:
    """None when the outputs are identical (bit for bit), else the first field that differs
    with both values. ``events`` are compared too (they carry the planner's decisions)."""
    for name in ("command", "wheels", "planner_command", "health", "allowed", "reasons", "mode", "plan_job", "events"):
        a, b = getattr(recorded, name), getattr(replayed, name)
        if name == "plan_job" and a is not None and b is not None:
            # NaN never equals itself; compare the job's identity fields.
            a = (a.job_id, a.reason, a.obstacles, repr(a.start_xy), repr(a.goal_xy))
            b = (b.job_id, b.reason, b.obstacles, repr(b.start_xy), repr(b.goal_xy))
        if a != b:
            return f"{name}: recorded {getattr(recorded, name)!r}, replayed {getattr(replayed, name)!r}"
    return None
