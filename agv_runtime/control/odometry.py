"""Differential-drive dead reckoning from wheel travel (pure)."""

from __future__ import annotations

import math

from agv_runtime.types import Pose2D, wrap_angle


def integrate_wheel_travel(pose: Pose2D, d_left: float, d_right: float, track_width: float) -> Pose2D:
    """Advance ``pose`` by wheel arc increments ``d_left``/``d_right`` (m) on a track ``track_width`` (m).

    Exact for a constant-curvature arc over the increment (no small-angle approximation beyond
    the straight-line limit), so the result does not depend on how finely travel is sampled
    along a circle.
    """
    ds = 0.5 * (d_left + d_right)
    dtheta = (d_right - d_left) / track_width
    if abs(dtheta) < 1e-9:
        c, s = math.cos(pose.theta + 0.5 * dtheta), math.sin(pose.theta + 0.5 * dtheta)
        return Pose2D(pose.x + ds * c, pose.y + ds * s, float(wrap_angle(pose.theta + dtheta)))
    radius = ds / dtheta
    th1 = pose.theta + dtheta
    return Pose2D(
        pose.x + radius * (math.sin(th1) - math.sin(pose.theta)),
        pose.y - radius * (math.cos(th1) - math.cos(pose.theta)),
        float(wrap_angle(th1)),
    )
