"""What the robot was doing when it first touched something: the collision split.

A contact counts as **robot-moving** when, at the first contact, the robot's true linear speed
or its commanded linear speed exceeds :data:`MOVING_SPEED`: it drove (or was driving) into the
obstacle. Otherwise it is **robot-stationary**: the obstacle (a person who does not avoid the
robot) walked into a robot standing still. Turning in place counts as stationary: the robot is
a disk, and a disk turning about its centre sweeps no new floor, so it cannot cause a contact.
Both speeds and the wheel speeds are recorded, so the split can be re-judged. Units: m/s,
rad/s, seconds (simulated), metres (map frame).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

MOVING_SPEED = 0.02  # m/s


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

    @property
    def moving(self) -> bool:
        return abs(self.true_v) > MOVING_SPEED or abs(self.cmd_v) > MOVING_SPEED

    def as_dict(self) -> dict:
        out = asdict(self)
        out["true_wheels"] = list(self.true_wheels)
        out["cmd_wheels"] = list(self.cmd_wheels)
        out["moving"] = self.moving
        return out


def body_speeds(left: float, right: float, wheel_radius: float, track_width: float) -> tuple[float, float]:
    """(v m/s, omega rad/s) of a differential drive with wheel speeds ``left``/``right`` (rad/s)."""
    return (0.5 * wheel_radius * (left + right), wheel_radius * (right - left) / track_width)


def hit_kind(field_, xy, t: float) -> str:
    """Which kind of obstacle is nearest the disk centred at ``xy`` at time ``t``: ``map``,
    ``static`` (unknown box or circle) or ``dynamic`` (see ClearanceField.distance_parts)."""
    parts = field_.distance_parts(xy, t)
    return min(("map", "static", "dynamic"), key=lambda k: parts[k])
