"""What the monitor knows about each robot, from the samples it received (pure, no I/O).

Every method takes ``now``: the monitor's own monotonic clock (s). Ages are measured on it,
never from the robot's ``stamp`` (another machine's monotonic clock).
Payload fields: README "Zenoh telemetry: keys and JSON payloads".
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Optional

STALE_AFTER_S = 1.0
"""A robot that is alive but sent no state for this long is flagged (state comes every tick)."""

REJECTION_SHOWN_S = 10.0
"""How long a refused command stays in the alarms."""


@dataclass
class RobotStatus:
    robot_id: str
    alive: bool = False
    state: Optional[dict] = None  # the newest agv/<id>/state body
    state_at: Optional[float] = None  # when it arrived (monitor clock, s)
    states: int = 0
    alive_since: Optional[float] = None
    gone_at: Optional[float] = None
    last_rejection: Optional[dict] = None
    rejection_at: Optional[float] = None
    last_accepted: Optional[dict] = None
    diagnostics: Optional[dict] = None
    bad_payloads: int = 0

    # -- derived views -----------------------------------------------------------------------
    def pose(self) -> Optional[tuple[float, float, float]]:
        p: Any = (self.state or {}).get("pose")  # any shape: a bad one is None below
        try:
            return float(p["x"]), float(p["y"]), float(p["theta"])
        except (TypeError, KeyError, ValueError):
            return None

    def velocity(self) -> Optional[tuple[float, float]]:
        v: Any = (self.state or {}).get("velocity")
        try:
            return float(v["v"]), float(v["omega"])
        except (TypeError, KeyError, ValueError):
            return None

    def mode(self) -> str:
        return str((self.state or {}).get("mode", "?"))

    def health(self) -> dict:
        h = (self.state or {}).get("health")
        return h if isinstance(h, dict) else {}

    def age(self, now: float) -> Optional[float]:
        return None if self.state_at is None else max(0.0, now - self.state_at)

    def alarms(self, now: float, stale_after: float = STALE_AFTER_S) -> list[str]:
        """Short alarm texts, most serious first; empty when all is well."""
        out: list[str] = []
        if not self.alive:
            out.append("offline (liveliness lost)" if self.gone_at is not None else "no liveliness token")
        age = self.age(now)
        if self.alive and (age is None or age > stale_after):
            out.append("no state yet" if age is None else f"state stale ({age:.1f} s)")
        h = self.health()
        if h.get("estop_latched"):
            out.append("e-stop latched")
        reasons = [str(r) for r in h.get("reasons") or [] if str(r) != "estop"]
        if reasons:
            out.append("stop: " + ", ".join(reasons))
        elif h and h.get("allowed") is False and not h.get("estop_latched"):
            out.append("motion not allowed")
        out.extend(self.device_alarms())
        if self.rejection_at is not None and now - self.rejection_at <= REJECTION_SHOWN_S and self.last_rejection:
            r = self.last_rejection
            out.append(f"{r.get('command', 'command')} refused: {r.get('reason', '?')}")
        if self.bad_payloads:
            out.append(f"{self.bad_payloads} unreadable payload(s)")
        return out

    def device_alarms(self) -> list[str]:
        """From the newest ``agv/<id>/diagnostics`` (1 Hz): recorder stopped, drive fault,
        LiDAR link down."""
        d = self.diagnostics or {}
        out = []
        rec = d.get("recorder")
        if isinstance(rec, dict) and rec.get("state") == "failed":
            out.append(f"recorder: {rec.get('error') or 'failed'}")
        drives = d.get("drives")
        if isinstance(drives, dict) and drives.get("fault"):
            out.append(f"drives: {drives['fault']}")
        lidar = d.get("lidar")
        if isinstance(lidar, dict) and lidar.get("connected") is False:
            out.append("LiDAR not connected")
        return out

    def planner_status(self) -> Optional[str]:
        v = (self.state or {}).get("planner_status")
        return None if v is None else str(v)

    def snapshot(self, now: float) -> dict:
        """A JSON-ready summary (what `agv monitor --json` prints per robot)."""
        pose = self.pose()
        vel = self.velocity()
        h = self.health()
        age = self.age(now)
        return {
            "robot_id": self.robot_id,
            "alive": self.alive,
            "pose": None if pose is None else {"x": pose[0], "y": pose[1], "theta": pose[2]},
            "velocity": None if vel is None else {"v": vel[0], "omega": vel[1]},
            "mode": None if self.state is None else self.mode(),
            "planner_status": self.planner_status(),
            "subgoal": (self.state or {}).get("subgoal"),
            "goal": (self.state or {}).get("goal"),
            "health": h.get("state"),
            "confidence": (self.state or {}).get("confidence"),
            "alarms": self.alarms(now),
            "state_age_s": None if age is None else round(age, 3),
            "states": self.states,
        }


@dataclass
class Fleet:
    """All robots seen, by id. ``only`` restricts it to one robot."""

    only: Optional[str] = None
    robots: dict[str, RobotStatus] = field(default_factory=dict)

    def _robot(self, robot_id: str) -> Optional[RobotStatus]:
        if self.only is not None and robot_id != self.only:
            return None
        r = self.robots.get(robot_id)
        if r is None:
            r = self.robots[robot_id] = RobotStatus(robot_id)
        return r

    def on_alive(self, robot_id: str, alive: bool, now: float) -> None:
        r = self._robot(robot_id)
        if r is None:
            return
        if alive and not r.alive:
            r.alive_since = now
            r.gone_at = None
        elif not alive and r.alive:
            r.gone_at = now
        r.alive = alive

    def on_state(self, robot_id: str, body: Any, now: float) -> None:
        r = self._robot(robot_id)
        if r is None:
            return
        if not isinstance(body, Mapping):
            r.bad_payloads += 1
            return
        r.state = dict(body)
        r.state_at = now
        r.states += 1
        if not r.alive and r.gone_at is None:
            # State before the liveliness sample: the token's PUT follows.
            pass

    def on_rejected(self, robot_id: str, body: Any, now: float) -> None:
        r = self._robot(robot_id)
        if r is not None and isinstance(body, Mapping):
            r.last_rejection = dict(body)
            r.rejection_at = now

    def on_accepted(self, robot_id: str, body: Any, now: float) -> None:
        r = self._robot(robot_id)
        if r is not None and isinstance(body, Mapping):
            r.last_accepted = dict(body)

    def on_diagnostics(self, robot_id: str, body: Any, now: float) -> None:
        r = self._robot(robot_id)
        if r is not None and isinstance(body, Mapping):
            r.diagnostics = dict(body)

    def on_bad_payload(self, robot_id: str) -> None:
        r = self._robot(robot_id)
        if r is not None:
            r.bad_payloads += 1

    def sorted(self) -> list[RobotStatus]:
        return [self.robots[k] for k in sorted(self.robots)]

    def all_reported(self) -> bool:
        """Every alive robot has sent at least one state (and there is at least one)."""
        alive = [r for r in self.robots.values() if r.alive]
        return bool(alive) and all(r.state is not None for r in alive)


def finite(x: Any) -> Optional[float]:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None
