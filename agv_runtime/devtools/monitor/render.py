"""Text views of a :class:`~agv_runtime.devtools.monitor.fleet.Fleet` (pure: strings in, strings out).

Pose in the map frame: x, y in metres, heading in degrees (CCW from +x, REP-103); speed v in
m/s, turn rate omega in rad/s.
"""

from __future__ import annotations

import math
from typing import Optional

from agv_runtime.devtools.monitor.fleet import Fleet, RobotStatus

HEADER = (f"{'ROBOT':<12} {'LINK':<7} {'X m':>8} {'Y m':>8} {'HDG°':>6} {'V m/s':>6} {'W r/s':>6} "
          f"{'MODE':<9} {'HEALTH':<8} {'AGE s':>5}  ALARMS")


def _f(v: Optional[float], fmt: str, width: int) -> str:
    return f"{'-':>{width}}" if v is None else format(v, f">{width}{fmt}")


def robot_row(r: RobotStatus, now: float) -> str:
    """One table row (fixed columns, then the alarms)."""
    pose = r.pose()
    vel = r.velocity()
    age = r.age(now)
    link = "alive" if r.alive else "gone"
    health = str(r.health().get("state", "-"))
    alarms = "; ".join(r.alarms(now)) or "-"
    return (f"{r.robot_id:<12.12} {link:<7} "
            f"{_f(None if pose is None else pose[0], '.2f', 8)} {_f(None if pose is None else pose[1], '.2f', 8)} "
            f"{_f(None if pose is None else math.degrees(pose[2]), '.0f', 6)} "
            f"{_f(None if vel is None else vel[0], '.2f', 6)} {_f(None if vel is None else vel[1], '.2f', 6)} "
            f"{(r.mode() if r.state else '-'):<9.9} {health:<8.8} {_f(age, '.1f', 5)}  {alarms}")


def table(fleet: Fleet, now: float, title: str = "") -> list[str]:
    """The full-screen view: a title line, the header and one row per robot."""
    lines = [title] if title else []
    lines.append(HEADER)
    robots = fleet.sorted()
    if not robots:
        lines.append("(no robot seen yet)" if fleet.only is None else f"(robot {fleet.only} not seen yet)")
    lines.extend(robot_row(r, now) for r in robots)
    return lines


def log_line(r: RobotStatus, now: float, wall: str = "") -> str:
    """One self-contained line per robot, for a pipe or a log file (no terminal control)."""
    pose = r.pose()
    vel = r.velocity()
    parts = [wall, r.robot_id, "alive" if r.alive else "gone"]
    if pose is not None:
        parts.append(f"pose=({pose[0]:.2f},{pose[1]:.2f},{math.degrees(pose[2]):.0f}°)")
    if vel is not None:
        parts.append(f"v={vel[0]:.2f} w={vel[1]:.2f}")
    if r.state is not None:
        status = r.planner_status()
        parts.append(f"mode={r.mode()}" + (f"/{status}" if status else "") + f" health={r.health().get('state', '-')}")
    alarms = r.alarms(now)
    parts.append("alarms=" + ("; ".join(alarms) if alarms else "none"))
    return " ".join(p for p in parts if p)
