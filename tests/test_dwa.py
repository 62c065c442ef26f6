"""The textbook DWA reference: window, roll-out and choices on hand-made scans."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agv_runtime.planning.dwa import DwaPlanner
from agv_runtime.types import STOP, Scan, VelocityCommand

DEG = math.pi / 180.0


def planner():
    return DwaPlanner(0.25, 0.5, 0.8, 1.0, 2.0, 0.05)


def scan_of(ranges):
    return Scan.from_ranges(0.0, -135 * DEG, 0.5 * DEG, np.asarray(ranges, float), range_max=20.0)


def test_window_and_rollout():
    p = planner()
    v, w = p.window(VelocityCommand(0.3, 0.0))
    assert v.size == 99 and v.min() == pytest.approx(0.25) and v.max() == pytest.approx(0.35)
    assert w.min() == pytest.approx(-0.1) and w.max() == pytest.approx(0.1)
    x, y, th = p.rollout(np.array([0.5, 0.5]), np.array([0.0, 0.5]))
    assert x[0, -1] == pytest.approx(1.0) and y[0, -1] == 0.0  # 2 s straight at 0.5 m/s
    r = 1.0  # v / omega = 1 m: 1 rad along that circle after 2 s
    assert x[1, -1] == pytest.approx(r * math.sin(1.0)) and y[1, -1] == pytest.approx(r * (1 - math.cos(1.0)))


def test_choices():
    p = planner()
    free = scan_of(np.full(541, 30.0))
    cmd = p.plan(free, (5.0, 0.0), VelocityCommand(0.3, 0.0))
    assert cmd.v == pytest.approx(0.35) and abs(cmd.omega) < 1e-9  # fastest, straight at the goal
    left = p.plan(free, (0.0, 5.0), VelocityCommand(0.3, 0.0))
    assert left.omega == pytest.approx(0.1)  # turns toward a goal on the left as hard as allowed
    boxed = scan_of(np.full(541, 0.3))  # everything 5 cm from the disk: no admissible arc
    assert p.plan(boxed, (5.0, 0.0), VelocityCommand(0.3, 0.0)) == STOP
