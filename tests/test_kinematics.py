"""Differential-drive kinematics signs and saturation; wrap-safe encoder odometry."""

import math

import pytest

from agv_runtime.control.kinematics import (
    EncoderOdometry,
    EncoderUnwrapper,
    body_velocity,
    int32_delta,
    saturate_wheels,
    wheel_speeds,
)
from agv_runtime.control.odometry import integrate_wheel_travel
from agv_runtime.types import Pose2D, VelocityCommand

B, R = 0.4, 0.1


def test_forward_is_both_wheels_positive_and_left_turn_speeds_up_the_right_wheel():
    left, right = wheel_speeds(VelocityCommand(0.5, 0.0), B, R, 100.0)
    assert left == pytest.approx(5.0) and right == pytest.approx(5.0)
    left, right = wheel_speeds(VelocityCommand(0.0, 1.0), B, R, 100.0)  # +omega = turn left (CCW)
    assert left == pytest.approx(-2.0) and right == pytest.approx(2.0)
    cmd = body_velocity(*wheel_speeds(VelocityCommand(0.3, -0.7), B, R, 100.0), B, R)
    assert cmd.v == pytest.approx(0.3) and cmd.omega == pytest.approx(-0.7)


def test_saturation_keeps_curvature():
    cmd = VelocityCommand(1.0, 2.0)
    left, right = wheel_speeds(cmd, B, R, 6.0)
    assert max(abs(left), abs(right)) == pytest.approx(6.0)
    out = body_velocity(left, right, B, R)
    assert out.omega / out.v == pytest.approx(cmd.omega / cmd.v)  # same path, slower
    assert out.v < cmd.v
    assert saturate_wheels(3.0, -1.0, 6.0) == (3.0, -1.0)
    assert saturate_wheels(-12.0, 6.0, 6.0) == (-6.0, 3.0)


def test_int32_unwrap_across_the_wrap():
    assert int32_delta(2**31 - 10, -(2**31) + 5) == 15
    assert int32_delta(-(2**31) + 5, 2**31 - 10) == -15
    u = EncoderUnwrapper()
    raw, total = 2**31 - 3000, 0
    assert u.update(raw) == 0
    for _ in range(10):
        nxt = ((raw + 1000 + 2**31) % 2**32) - 2**31  # int32 wrap as the drive does
        total += 1000
        assert u.update(nxt) == total
        raw = nxt


def test_odometry_on_a_known_trajectory():
    """Straight 1 m, then a quarter circle left of radius 1 m, from raw wrapping encoder counts."""
    cpr, gear = 4096, 2.0
    odo = EncoderOdometry(cpr, gear, R, left_polarity=1, right_polarity=-1)
    counts_per_m = cpr * gear / (2 * math.pi * R)
    start = 2**31 - 5000  # both counters wrap during the run
    wrap = lambda c: ((int(round(c)) + 2**31) % 2**32) - 2**31  # noqa: E731
    pose, last = Pose2D(0.0, 0.0, 0.0), odo.update(0.0, wrap(start), wrap(-start))
    segments = [(1.0, 1.0)] * 1 + [((1.0 - B / 2) * math.pi / 2, (1.0 + B / 2) * math.pi / 2)]
    sl = sr = 0.0
    t = 0.0
    for dl_total, dr_total in segments:
        for _ in range(50):
            sl += dl_total / 50
            sr += dr_total / 50
            t += 0.02
            # The right motor is mirrored: forward travel counts down.
            od = odo.update(t, wrap(start + sl * counts_per_m), wrap(-start - sr * counts_per_m))
            pose = integrate_wheel_travel(pose, od.left_m - last.left_m, od.right_m - last.right_m, B)
            last = od
    assert last.left_m == pytest.approx(sl, abs=1e-3) and last.right_m == pytest.approx(sr, abs=1e-3)
    assert pose.x == pytest.approx(2.0, abs=2e-3)
    assert pose.y == pytest.approx(1.0, abs=2e-3)
    assert pose.theta == pytest.approx(math.pi / 2, abs=1e-3)
