import math

from agv_runtime.control.odometry import integrate_wheel_travel
from agv_runtime.types import Pose2D


def test_straight_and_turn_in_place():
    p = integrate_wheel_travel(Pose2D(0, 0, 0), 1.0, 1.0, 0.5)
    assert math.isclose(p.x, 1.0) and abs(p.y) < 1e-12 and p.theta == 0
    q = integrate_wheel_travel(Pose2D(1, 2, 0), -0.25 * math.pi / 2, 0.25 * math.pi / 2, 0.5)
    assert math.isclose(q.x, 1) and math.isclose(q.y, 2) and math.isclose(q.theta, math.pi / 2)


def test_quarter_circle_left_is_exact_and_step_independent():
    track, radius = 0.4, 2.0
    arc = math.pi / 2
    dl, dr = (radius - track / 2) * arc, (radius + track / 2) * arc
    one = integrate_wheel_travel(Pose2D(0, 0, 0), dl, dr, track)
    many = Pose2D(0, 0, 0)
    for _ in range(100):
        many = integrate_wheel_travel(many, dl / 100, dr / 100, track)
    for p in (one, many):
        assert math.isclose(p.x, radius, abs_tol=1e-9)
        assert math.isclose(p.y, radius, abs_tol=1e-9)  # +omega turns left (REP-103)
        assert math.isclose(p.theta, math.pi / 2, abs_tol=1e-12)
