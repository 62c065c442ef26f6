"""The simulated robot: a disk on a differential drive, driven by wheel angular speeds.

Frames and units: map frame, metres, radians, seconds; wheel speeds in rad/s, + = robot
forward on both wheels. Pure functions of their inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agv_runtime.control.odometry import integrate_wheel_travel
from agv_runtime.types import Pose2D, VelocityCommand


@dataclass(frozen=True)
class DriveGeometry:
    """Wheel radius (m), track width between wheel contacts (m), wheel speed limit (rad/s), and
    the largest change of wheel speed per second (rad/s^2; ``inf`` = the drives follow at once)."""

    wheel_radius: float = 0.085
    track_width: float = 0.40
    max_wheel_rad_s: float = math.inf
    max_wheel_accel: float = math.inf


@dataclass(frozen=True)
class RobotState:
    """Truth of the simulated robot: pose (map frame), wheel speeds (rad/s) and cumulative wheel
    angles (rad) as an encoder would report them."""

    pose: Pose2D
    left_rad_s: float = 0.0
    right_rad_s: float = 0.0
    left_pos_rad: float = 0.0
    right_pos_rad: float = 0.0


def body_to_wheels(cmd: VelocityCommand, geom: DriveGeometry) -> tuple[float, float]:
    """(v, omega) -> (left, right) wheel speeds (rad/s), scaled down together (keeping the
    curvature) when one would exceed ``max_wheel_rad_s``.

    Stand-in for agv_runtime.control.kinematics.wheel_speeds until that lands on main.
    """
    left = (cmd.v - 0.5 * geom.track_width * cmd.omega) / geom.wheel_radius
    right = (cmd.v + 0.5 * geom.track_width * cmd.omega) / geom.wheel_radius
    peak = max(abs(left), abs(right))
    if peak > geom.max_wheel_rad_s:
        k = geom.max_wheel_rad_s / peak
        left, right = left * k, right * k
    return left, right


def _approach(current: float, target: float, max_delta: float) -> float:
    return current + max(-max_delta, min(max_delta, target - current))


def step_robot(state: RobotState, left_cmd: float, right_cmd: float, dt: float, geom: DriveGeometry,
               substeps: int = 1, wheels_out: np.ndarray | None = None) -> tuple[RobotState, np.ndarray]:
    """Advance ``state`` by ``dt`` (s) with commanded wheel speeds (rad/s).

    The interval is cut into ``substeps`` equal parts; in each, wheel speeds first move toward
    the command by at most ``max_wheel_accel * dt/substeps`` and then hold, so every part is an
    exact constant-curvature arc (integrate_wheel_travel). Returns the new state and the
    (substeps + 1, 3) poses [x, y, theta] at the sub-step boundaries, first = the start pose.
    ``wheels_out`` (substeps, 2), if given, receives the wheel speeds (rad/s) held in each part.
    """
    substeps = max(1, int(substeps))
    h = dt / substeps
    lc = max(-geom.max_wheel_rad_s, min(geom.max_wheel_rad_s, left_cmd))
    rc = max(-geom.max_wheel_rad_s, min(geom.max_wheel_rad_s, right_cmd))
    dmax = geom.max_wheel_accel * h
    pose = state.pose
    wl, wr = state.left_rad_s, state.right_rad_s
    ql, qr = state.left_pos_rad, state.right_pos_rad
    poses = np.empty((substeps + 1, 3))
    poses[0] = (pose.x, pose.y, pose.theta)
    for k in range(substeps):
        wl, wr = _approach(wl, lc, dmax), _approach(wr, rc, dmax)
        if wheels_out is not None:
            wheels_out[k, 0] = wl
            wheels_out[k, 1] = wr
        pose = integrate_wheel_travel(pose, wl * h * geom.wheel_radius, wr * h * geom.wheel_radius, geom.track_width)
        ql += wl * h
        qr += wr * h
        poses[k + 1] = (pose.x, pose.y, pose.theta)
    return RobotState(pose, wl, wr, ql, qr), poses
