"""JSON payloads published on `agv/<robot_id>/...` (pure; fields documented in the README).

Units: metres, radians, seconds; map frame, REP-103. ``stamp`` is the runtime's monotonic clock
(s); ``time`` is wall-clock Unix time (s) so a dispatcher can correlate robots.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Optional

import numpy as np

from agv_runtime.recorder.messages import to_jsonable
from agv_runtime.types import Pose2D, Scan, VelocityCommand


def _num(v: Optional[float]) -> Optional[float]:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def health_fields(decision: Any) -> dict:
    """``{"state", "allowed", "reasons", "estop_latched"}`` from a SafetyDecision."""
    return {"state": decision.health.value, "allowed": bool(decision.allowed), "reasons": decision.reason_names(),
            "estop_latched": bool(decision.estop_latched)}


def fields_fields(state: Any) -> Optional[dict]:
    """The safety fields' reading (a FieldState) as JSON (``inf`` caps and ttc -> null), or
    None when the fields are off."""
    return None if state is None else to_jsonable(state)


def state_payload(robot_id: str, stamp: float, time_s: float, pose: Pose2D, velocity: VelocityCommand, mode: str,
                  health: Mapping[str, Any], subgoal: Optional[int] = None,
                  goal: Optional[tuple[float, float, Optional[float]]] = None,
                  confidence: Optional[float] = None, extra: Optional[Mapping[str, Any]] = None) -> dict:
    """`agv/<id>/state`, every tick. ``velocity`` is the command sent to the wheels; ``extra``
    fields (made JSON-safe) are added after the fixed ones (the runtime adds planner status,
    measured velocity and loop timing)."""
    out = {
        "robot_id": robot_id,
        "stamp": float(stamp),
        "time": float(time_s),
        "pose": {"x": float(pose.x), "y": float(pose.y), "theta": float(pose.theta)},
        "velocity": {"v": float(velocity.v), "omega": float(velocity.omega)},
        "mode": str(mode),
        "subgoal": None if subgoal is None else int(subgoal),
        "goal": None if goal is None else {"x": float(goal[0]), "y": float(goal[1]), "theta": _num(goal[2])},
        "health": dict(health),
        "confidence": _num(confidence),
    }
    if extra:
        out.update(to_jsonable(dict(extra)))
    return out


def tracks_field(tracks: Any) -> list[dict]:
    """The confirmed tracks of a tick as ``[{id, x, y, vx, vy, radius, moving}]`` (map frame,
    m and m/s rounded to the millimetre), for the state payload."""
    return [{"id": int(t.id), "x": round(float(t.x), 3), "y": round(float(t.y), 3), "vx": round(float(t.vx), 3),
             "vy": round(float(t.vy), 3), "radius": round(float(t.radius), 3), "moving": bool(t.moving)}
            for t in tracks if t.confirmed]


def scan_payload(robot_id: str, scan: Scan, beam_step: int = 1) -> dict:
    """`agv/<id>/scan`: every ``beam_step``-th beam; no return = null; ranges in mm precision."""
    step = max(1, int(beam_step))
    r = np.round(scan.ranges[::step], 3)
    valid = scan.valid[::step]
    ranges = [float(x) if ok else None for x, ok in zip(r.tolist(), valid.tolist())]
    return {
        "robot_id": robot_id,
        "stamp": float(scan.stamp),
        "frame": "base_link",
        "angle_min": float(scan.angle_min),
        "angle_increment": float(scan.angle_increment * step),
        "range_max": float(scan.range_max),
        "ranges": ranges,
    }


def path_payload(robot_id: str, stamp: float, path_xy: Any, key_points_xy: Any,
                 goal: Optional[tuple[float, float, Optional[float]]] = None) -> dict:
    """`agv/<id>/path`, on change: the global path and its key points (map frame, m)."""
    path = np.asarray(path_xy if path_xy is not None else np.zeros((0, 2)), dtype=float).reshape(-1, 2)
    keys = np.asarray(key_points_xy if key_points_xy is not None else np.zeros((0, 2)), dtype=float).reshape(-1, 2)
    length = float(np.hypot(*np.diff(path, axis=0).T).sum()) if len(path) > 1 else 0.0
    return {
        "robot_id": robot_id,
        "stamp": float(stamp),
        "path": np.round(path, 4).tolist(),
        "key_points": np.round(keys, 4).tolist(),
        "length_m": length,
        "goal": None if goal is None else {"x": float(goal[0]), "y": float(goal[1]), "theta": _num(goal[2])},
    }


def diagnostics_payload(robot_id: str, stamp: float, body: Mapping[str, Any]) -> dict:
    """`agv/<id>/diagnostics` at 1 Hz: whatever the runtime reports (timing, devices, recorder,
    planner), made JSON-safe."""
    out = {"robot_id": robot_id, "stamp": float(stamp)}
    out.update(to_jsonable(dict(body)))
    return out


def info_payload(robot_id: str, version: str, config_summary: Mapping[str, Any], map_id: Optional[str]) -> dict:
    """Reply of the `agv/<id>/info` queryable."""
    return {"robot_id": robot_id, "version": version, "map_id": map_id, "config": to_jsonable(dict(config_summary))}


def config_summary(cfg: Any) -> dict:
    """The handful of config values a dispatcher cares about."""
    return {
        "control_period": cfg.control.period,
        "robot_radius": cfg.robot.radius,
        "v_max": cfg.robot.v_max,
        "omega_max": cfg.robot.omega_max,
        "lidar": {"dialect": cfg.lidar.dialect, "frequency": cfg.lidar.frequency, "resolution": cfg.lidar.resolution},
        "accept_commands": cfg.telemetry.accept_commands,
        "recorder_enabled": cfg.recorder.enabled,
        "stop_distance": cfg.safety.stop_distance,
        "fields": {"enabled": cfg.safety.fields.enabled, "speed_ranges": list(cfg.safety.fields.speed_ranges)},
    }
