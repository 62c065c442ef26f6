"""Pure builders: runtime values -> JSON-ready dicts matching the channels' schemas.

Times: ``t_ns`` is wall-clock (Unix epoch) nanoseconds, what Foxglove shows; ``stamp`` is the
same instant on the runtime's monotonic clock (s), kept in our own schemas so replay sees the
exact values the loop saw. Frames: ``map`` (world) and ``base_link`` (robot, REP-103).
Binary fields are base64 strings, as the Foxglove JSON encoding requires.
"""

from __future__ import annotations

import base64
import enum
import math
from collections.abc import Mapping, Sequence
from typing import Any, Optional

import numpy as np

from agv_runtime import json_wire
from agv_runtime.json_wire import to_jsonable  # noqa: F401 (the builders' and payloads' name for it)
from agv_runtime.types import Pose2D, Scan, VelocityCommand

MAP_FRAME = "map"
ROBOT_FRAME = "base_link"

# foxglove.Log levels
LOG_DEBUG, LOG_INFO, LOG_WARNING, LOG_ERROR, LOG_FATAL = 1, 2, 3, 4, 5

_LINE_STRIP, _LINE_LOOP = 0, 1
_INT8 = 2


def time_of(t_ns: int) -> dict:
    """Foxglove ``time``: {"sec", "nsec"} from epoch nanoseconds (clamped at 0)."""
    t_ns = max(0, int(t_ns))
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _quat_yaw(theta: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2.0), "w": math.cos(theta / 2.0)}


def _pose(x: float, y: float, theta: float, z: float = 0.0) -> dict:
    return {"position": {"x": float(x), "y": float(y), "z": float(z)}, "orientation": _quat_yaw(float(theta))}


_IDENTITY = _pose(0.0, 0.0, 0.0)


def _b64(data: bytes) -> str:
    return base64.b64encode(bytes(data)).decode("ascii")


def laser_scan(scan: Scan, t_ns: int, frame_id: str = ROBOT_FRAME) -> dict:
    """foxglove.LaserScan. Beams without a return are written as 0 (JSON has no NaN or inf);
    ranges are rounded to the millimetre (the LMS111 resolves 1 mm)."""
    ranges = np.where(scan.valid, np.round(scan.ranges, 3), 0.0)
    intensities = [] if scan.intensities is None else np.asarray(scan.intensities, dtype=float).tolist()
    return {
        "timestamp": time_of(t_ns),
        "frame_id": frame_id,
        "pose": _IDENTITY,
        "start_angle": float(scan.angle_min),
        "end_angle": float(scan.angle_max),
        "ranges": ranges.tolist(),
        "intensities": intensities,
    }


def pose_in_frame(pose: Pose2D, t_ns: int, frame_id: str = MAP_FRAME) -> dict:
    """foxglove.PoseInFrame of the robot in ``frame_id``."""
    return {"timestamp": time_of(t_ns), "frame_id": frame_id, "pose": _pose(pose.x, pose.y, pose.theta)}


def frame_transform(pose: Pose2D, t_ns: int, parent: str = MAP_FRAME, child: str = ROBOT_FRAME) -> dict:
    """foxglove.FrameTransform: ``child``'s pose in ``parent``."""
    return {
        "timestamp": time_of(t_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": {"x": float(pose.x), "y": float(pose.y), "z": 0.0},
        "rotation": _quat_yaw(float(pose.theta)),
    }


def grid(grid_map: Any, t_ns: int, frame_id: str = MAP_FRAME) -> dict:
    """foxglove.Grid of a :class:`~agv_runtime.planning.grid_map.GridMap`.

    One INT8 field ``occupancy`` (0..100, -1 unknown); row j = y row from the origin, which is
    the Grid's y-major order; the pose is the map origin (cell (0, 0)'s outer corner).
    """
    occ = np.ascontiguousarray(grid_map.occupancy, dtype=np.int8)
    ny, nx = occ.shape
    res = float(grid_map.resolution)
    return {
        "timestamp": time_of(t_ns),
        "frame_id": frame_id,
        "pose": _pose(grid_map.origin_x, grid_map.origin_y, getattr(grid_map, "origin_yaw", 0.0)),
        "column_count": int(nx),
        "cell_size": {"x": res, "y": res},
        "row_stride": int(nx),
        "cell_stride": 1,
        "fields": [{"name": "occupancy", "offset": 0, "type": _INT8}],
        "data": _b64(occ.tobytes()),
    }


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict:
    return {"r": r, "g": g, "b": b, "a": a}


def _points(xy: Any, z: float = 0.02) -> list[dict]:
    arr = np.asarray(xy, dtype=float).reshape(-1, 2)
    return [{"x": float(x), "y": float(y), "z": z} for x, y in arr]


def _entity(eid: str, t_ns: int, frame_id: str, **lists: list) -> dict:
    entity = {
        "timestamp": time_of(t_ns),
        "frame_id": frame_id,
        "id": eid,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
    }
    for name in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        entity[name] = lists.get(name, [])
    return entity


def _line(kind: int, points: list[dict], thickness: float, color: dict) -> dict:
    return {"type": kind, "pose": _IDENTITY, "thickness": thickness, "scale_invariant": False,
            "points": points, "color": color, "colors": [], "indices": []}


def _sphere(x: float, y: float, size: float, color: dict) -> dict:
    return {"pose": _pose(x, y, 0.0, 0.05), "size": {"x": size, "y": size, "z": size}, "color": color}


def plan_scene(path_xy: Any, key_points_xy: Any, t_ns: int, frame_id: str = MAP_FRAME) -> dict:
    """foxglove.SceneUpdate with entities ``global_path`` (line strip) and ``key_points``
    (spheres); an empty path deletes both (no plan)."""
    path = np.asarray(path_xy if path_xy is not None else np.zeros((0, 2)), dtype=float).reshape(-1, 2)
    if path.shape[0] == 0:
        return {"deletions": [{"timestamp": time_of(t_ns), "type": 0, "id": eid} for eid in ("global_path", "key_points")],
                "entities": []}
    keys = np.asarray(key_points_xy if key_points_xy is not None else np.zeros((0, 2)), dtype=float).reshape(-1, 2)
    path_entity = _entity("global_path", t_ns, frame_id,
                          lines=[_line(_LINE_STRIP, _points(path), 0.05, _color(0.1, 0.8, 0.2))])
    key_entity = _entity("key_points", t_ns, frame_id,
                         spheres=[_sphere(x, y, 0.2, _color(1.0, 0.55, 0.0)) for x, y in keys])
    return {"deletions": [], "entities": [path_entity, key_entity]}


def window_scene(center_xy: Sequence[float], radius: float, t_ns: int, subgoal_xy: Optional[Sequence[float]] = None,
                 frame_id: str = MAP_FRAME, segments: int = 48) -> dict:
    """foxglove.SceneUpdate with entity ``planning_window``: the adaptive window (a circle of
    ``radius`` m around ``center_xy``) and the current subgoal as a sphere."""
    a = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    circle = np.stack([center_xy[0] + radius * np.cos(a), center_xy[1] + radius * np.sin(a)], axis=1)
    spheres = [] if subgoal_xy is None else [_sphere(subgoal_xy[0], subgoal_xy[1], 0.25, _color(0.2, 0.4, 1.0))]
    entity = _entity("planning_window", t_ns, frame_id,
                     lines=[_line(_LINE_LOOP, _points(circle), 0.03, _color(0.2, 0.6, 1.0, 0.8))], spheres=spheres)
    return {"deletions": [], "entities": [entity]}


def fields_scene(fields: Sequence[tuple[str, Any, bool]], t_ns: int, frame_id: str = ROBOT_FRAME) -> dict:
    """foxglove.SceneUpdate with one closed line per safety field, in the robot frame and locked
    to it (it moves with the robot): ``fields`` = (entity id, vertices (M, 2) m, violated). Ids
    containing ``protective`` are red, the others (warning) yellow; a violated field is drawn
    opaque and thicker."""
    entities = []
    for eid, vertices, violated in fields:
        rgb = (1.0, 0.1, 0.1) if "protective" in eid else (1.0, 0.85, 0.0)
        color = _color(*rgb, 1.0 if violated else 0.45)
        entity = _entity(eid, t_ns, frame_id,
                         lines=[_line(_LINE_LOOP, _points(vertices), 0.03 if violated else 0.015, color)])
        entity["frame_locked"] = True
        entities.append(entity)
    return {"deletions": [], "entities": entities}


_TRACK_HEIGHT = 1.7  # m: a person, so a track reads as one in the 3-D panel
_ARROW_SECONDS = 1.0  # s: a velocity arrow is as long as the track goes in this time


def tracks_scene(tracks: Sequence[Any], t_ns: int, lifetime_s: float = 0.5, frame_id: str = MAP_FRAME) -> dict:
    """foxglove.SceneUpdate of tracked obstacles (:class:`agv_runtime.perception.Track`,
    duck-typed): entity ``track_<id>`` per track with a cylinder of the track's radius (red
    moving, amber confirmed, grey tentative), an arrow along its velocity as long as the
    distance it covers in 1 s (when faster than 5 cm/s) and its id as text; metadata carries
    speed, moving, confirmed and misses. Every message first deletes all earlier entities of
    the topic, and each entity lives ``lifetime_s`` (s), so a lost track vanishes even if no
    further message comes."""
    ts = time_of(t_ns)
    life_ns = max(0, int(round(lifetime_s * 1e9)))
    lifetime = {"sec": life_ns // 1_000_000_000, "nsec": life_ns % 1_000_000_000}
    entities = []
    for tr in tracks:
        x, y, r = float(tr.x), float(tr.y), float(tr.radius)
        vx, vy = float(tr.vx), float(tr.vy)
        speed = math.hypot(vx, vy)
        color = (_color(0.9, 0.1, 0.1, 0.8) if tr.moving else _color(1.0, 0.7, 0.0, 0.7) if tr.confirmed
                 else _color(0.6, 0.6, 0.6, 0.4))
        cylinder = {"pose": _pose(x, y, 0.0, 0.5 * _TRACK_HEIGHT), "size": {"x": 2 * r, "y": 2 * r, "z": _TRACK_HEIGHT},
                    "bottom_scale": 1.0, "top_scale": 1.0, "color": color}
        arrows = []
        if speed > 0.05:
            arrows.append({"pose": _pose(x, y, math.atan2(vy, vx), _TRACK_HEIGHT + 0.05),
                           "shaft_length": speed * _ARROW_SECONDS, "shaft_diameter": 0.05, "head_length": 0.15,
                           "head_diameter": 0.12, "color": color})
        text = {"pose": _pose(x, y, 0.0, _TRACK_HEIGHT + 0.3), "billboard": True, "font_size": 0.3,
                "scale_invariant": False, "color": _color(1.0, 1.0, 1.0), "text": str(int(tr.id))}
        entity = _entity(f"track_{int(tr.id)}", t_ns, frame_id, cylinders=[cylinder], arrows=arrows, texts=[text])
        entity["lifetime"] = lifetime
        entity["metadata"] = [{"key": "speed", "value": f"{speed:.2f}"}, {"key": "moving", "value": str(bool(tr.moving)).lower()},
                              {"key": "confirmed", "value": str(bool(tr.confirmed)).lower()},
                              {"key": "misses", "value": str(int(tr.misses))}]
        entities.append(entity)
    return {"deletions": [{"timestamp": ts, "type": 1, "id": ""}], "entities": entities}


def log_line(level: int, message: str, t_ns: int, name: str = "agv", file: str = "", line: int = 0) -> dict:
    """foxglove.Log (level 1 DEBUG .. 5 FATAL)."""
    return {"timestamp": time_of(t_ns), "level": int(level), "message": str(message), "name": str(name),
            "file": str(file), "line": max(0, int(line))}


def lidar_telegram(raw: bytes, stamp: float, t_ns: int, dialect: str = "cola-a", seq: Optional[int] = None) -> dict:
    """agv.LidarTelegram: the bytes as received; ``seq`` numbers the telegrams (replay)."""
    out = {"timestamp": time_of(t_ns), "stamp": float(stamp), "dialect": dialect, "data": _b64(raw)}
    if seq is not None:
        out["seq"] = int(seq)
    return out


def can_frame_entry(msg: Any, stamp: float, seq: Optional[int] = None) -> dict:
    """One frame of an agv.CanFrames batch from a ``can.Message`` (duck-typed): ``stamp`` its
    receipt or send time (s, runtime clock), ``seq`` its number on the channel. Raises ValueError
    for a non-finite stamp (JSON has no NaN; the frame is counted as an encode error)."""
    stamp = float(stamp)
    if not math.isfinite(stamp):
        raise ValueError(f"CAN frame stamp {stamp!r} is not finite")
    data = bytes(msg.data or b"")
    out = {
        "stamp": stamp,
        "id": int(msg.arbitration_id),
        "extended": bool(msg.is_extended_id),
        "remote": bool(getattr(msg, "is_remote_frame", False)),
        "error": bool(getattr(msg, "is_error_frame", False)),
        "fd": bool(getattr(msg, "is_fd", False)),
        "dlc": int(getattr(msg, "dlc", len(data))),
        "data": _b64(data),
    }
    if seq is not None:
        out["seq"] = int(seq)
    return out


def can_frames(direction: str, frames: Sequence[dict], t_ns: int) -> dict:
    """agv.CanFrames: ``frames`` (from :func:`can_frame_entry`, in order) of one direction ("rx"
    or "tx"); ``t_ns`` the first frame's wall-clock time, which is also the message's log time.

    One message per batch instead of one agv.CanFrame per frame: at ~230 frames/s the MCAP
    writer's per-message cost was most of what recording raw CAN traffic cost."""
    if direction not in ("rx", "tx"):
        raise ValueError(f"CAN direction {direction!r} is not 'rx' or 'tx'")
    return {"timestamp": time_of(t_ns), "direction": direction, "frames": list(frames)}


def velocity_command(cmd: VelocityCommand, stamp: float, t_ns: int, planner_cmd: Optional[VelocityCommand] = None,
                     wheels: Optional[tuple[float, float]] = None, allowed: Optional[bool] = None) -> dict:
    """agv.VelocityCommand: what went to the wheels, and what the planner asked for."""
    out = {"timestamp": time_of(t_ns), "stamp": float(stamp), "v": float(cmd.v), "omega": float(cmd.omega),
           "planner_v": None if planner_cmd is None else float(planner_cmd.v),
           "planner_omega": None if planner_cmd is None else float(planner_cmd.omega),
           "left_rad_s": None if wheels is None else float(wheels[0]),
           "right_rad_s": None if wheels is None else float(wheels[1])}
    if allowed is not None:
        out["allowed"] = bool(allowed)
    return out


def wheel_feedback(fb: Any, t_ns: int) -> dict:
    """agv.WheelFeedback from a ``WheelFeedback`` (duck-typed; see agv_runtime.drivers.cia402)."""
    fault = getattr(fb, "fault", None)
    if not isinstance(fault, (bool, str)) and fault is not None:
        fault = str(fault)
    state = getattr(fb, "state", "")
    return {"timestamp": time_of(t_ns), "stamp": float(fb.stamp),
            "left_rad_s": float(fb.left_rad_s), "right_rad_s": float(fb.right_rad_s),
            "left_pos_rad": float(fb.left_pos_rad), "right_pos_rad": float(fb.right_pos_rad),
            "state": state.value if isinstance(state, enum.Enum) else str(state), "fault": fault}


def planner_diagnostics(diag: Any, stamp: float, t_ns: int) -> dict:
    """agv.PlannerDiagnostics from a dataclass or mapping; numpy values become lists/numbers."""
    body = to_jsonable(diag)
    if not isinstance(body, dict):
        body = {"value": body}
    body.setdefault("status", "unknown")
    body["status"] = str(body["status"])
    body["timestamp"] = time_of(t_ns)
    body["stamp"] = float(stamp)
    return body


def health(decision: Any, stamp: float, t_ns: int, extra: Optional[Mapping[str, Any]] = None) -> dict:
    """agv.Health from a :class:`~agv_runtime.control.safety.SafetyDecision` plus extra fields
    (timing, device states, recorder state...)."""
    body = dict(to_jsonable(extra)) if extra else {}
    body.update({
        "timestamp": time_of(t_ns),
        "stamp": float(stamp),
        "state": decision.health.value,
        "allowed": bool(decision.allowed),
        "reasons": decision.reason_names(),
        "estop_latched": bool(decision.estop_latched),
    })
    fields = getattr(decision, "fields", None)
    if fields is not None:  # the safety fields' reading (FieldState; inf -> null)
        body["fields"] = to_jsonable(fields)
    return body


def runtime_tick(body: Mapping[str, Any], t_ns: int) -> dict:
    """agv.RuntimeTick: ``body`` from :func:`agv_runtime.runtime.tick_record.encode`."""
    out = {"timestamp": time_of(t_ns)}
    out.update(body)
    return out


def encode(message: dict) -> bytes:
    """Compact UTF-8 JSON (:func:`agv_runtime.json_wire.dumps`); NaN/inf become null, so every
    payload stays valid JSON."""
    return json_wire.dumps(message)
