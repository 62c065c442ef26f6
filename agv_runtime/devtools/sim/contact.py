"""What the robot was doing when it first touched something: the collision split.

A contact counts as **robot-moving** when, at the first contact, the robot's true linear speed
or its commanded linear speed exceeds :data:`MOVING_SPEED`: it drove (or was driving) into the
obstacle. Otherwise it is **robot-stationary**: the obstacle (a person who does not avoid the
robot) walked into a robot standing still. Turning in place counts as stationary: the robot is
a disk, and a disk turning about its centre sweeps no new floor, so it cannot cause a contact.
Both speeds and the wheel speeds are recorded, so the split can be re-judged. A contact with a
moving obstacle also records which one it was (its index in the world's moving obstacles) and
its **bearing** from the robot (robot frame, REP-103: 0 ahead, + to the left); one beyond
:data:`REAR_BEARING` came from the blind sector behind the LMS111 (a 270-degree field of view
facing forward), where no scan sees who walks up. Units: m/s, rad/s, radians, seconds
(simulated), metres (map frame).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

MOVING_SPEED = 0.02  # m/s
REAR_BEARING = 0.75 * math.pi  # rad: the edge of the LMS111's 270-degree field of view


@dataclass(frozen=True)
class ContactInfo:
    """The first contact: time (s) and disk centre (m); the true wheel speeds (rad/s) at the
    contact sub-step and the robot's true linear/angular speed (m/s, rad/s) they give; the
    command in force (m/s, rad/s) and its wheel speeds (rad/s); what was hit (``map``,
    ``static`` for an unknown box or circle, ``dynamic`` for a moving obstacle)."""

    t: float
    x: float
    y: float
    true_v: float
    true_omega: float
    true_wheels: tuple[float, float]
    cmd_v: float
    cmd_omega: float
    cmd_wheels: tuple[float, float]
    hit: str
    bearing: float = math.nan
    dynamic: int = -1  # index in the world's moving obstacles of the nearest one (-1: none)

    @property
    def moving(self) -> bool:
        return abs(self.true_v) > MOVING_SPEED or abs(self.cmd_v) > MOVING_SPEED

    @property
    def from_behind(self) -> bool:
        """A moving obstacle walked into the robot from the blind sector behind the scanner."""
        return self.hit == "dynamic" and abs(self.bearing) > REAR_BEARING

    def as_dict(self) -> dict:
        out = asdict(self)
        out["true_wheels"] = list(self.true_wheels)
        out["cmd_wheels"] = list(self.cmd_wheels)
        out["moving"] = self.moving
        out["bearing"] = None if math.isnan(self.bearing) else self.bearing
        out["from_behind"] = self.from_behind
        return out


def body_speeds(left: float, right: float, wheel_radius: float, track_width: float) -> tuple[float, float]:
    """(v m/s, omega rad/s) of a differential drive with wheel speeds ``left``/``right`` (rad/s)."""
    return (0.5 * wheel_radius * (left + right), wheel_radius * (right - left) / track_width)


def nearest_dynamic(world, x: float, y: float, theta: float, t: float) -> tuple[float, int]:
    """Bearing (rad, robot frame at (x, y, theta), in [-pi, pi]) of the centre of the moving
    obstacle whose disk is nearest at time ``t`` (s), and its index in the world's moving
    obstacles; (nan, -1) when the world has none."""
    pos = world.dynamic_positions(np.array([float(t)]))[0]
    if pos.shape[0] == 0:
        return math.nan, -1
    gap = np.hypot(pos[:, 0] - x, pos[:, 1] - y) - world.dynamic_radii()
    k = int(np.argmin(gap))
    px, py = pos[k]
    a = math.atan2(py - y, px - x) - theta
    return math.atan2(math.sin(a), math.cos(a)), k


def hit_kind(field_, xy, t: float) -> str:
    """Which kind of obstacle is nearest the disk centred at ``xy`` at time ``t``: ``map``,
    ``static`` (unknown box or circle) or ``dynamic`` (see ClearanceField.distance_parts)."""
    parts = field_.distance_parts(xy, t)
    return min(("map", "static", "dynamic"), key=lambda k: parts[k])
