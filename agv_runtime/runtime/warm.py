"""Load (or compile) every compiled kernel a control period needs, before the loop runs.

numba compiles a kernel on its first call and caches it on disk. On a fresh install (or after
an upgrade) the first periods of the robust profile would otherwise compile for tens of seconds
inside the control loop, with the devices up: the loop overruns, the scans go stale and the
safety layer holds the wheels. :func:`warm_up` runs a short mission on a synthetic hall through
its own :class:`RuntimeCore` (global planner, pose estimator, obstacle memory, clustering and
tracking, walkways, candidate motions, safety fields) so that cost is paid at start-up. With a
warm cache it only loads the kernels (about a second on the robot's PC).

Pure and deterministic: no I/O, no clock, nothing shared with the core that will drive.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from agv_runtime.config import Config
from agv_runtime.planning import global_planner
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.runtime.core import GoalRequest, RuntimeCore, SetPose, TickInputs
from agv_runtime.types import Pose2D, Scan, WheelOdometry

# The hall: 10 x 6 m inside walls one cell thick; the robot starts at (1, 3) facing +x.
_HALL_X, _HALL_Y, _RES = 10.0, 6.0, 0.05
_START = Pose2D(1.0, 3.0, 0.0)
_GOAL = (8.5, 3.0)
# A box the map does not have, on the path, and a person walking across the hall ahead:
# the obstacle memory, the blocked-path replan and the tracker all run.
_BOX = (3.2, 3.0, 0.3)
# A post beside the start, nearer than the local planner's near-field range (1 m by default),
# so the near-field beam check runs too.
_POST = (1.6, 3.7, 0.1)
_PERSON_X, _PERSON_Y0, _PERSON_VY, _PERSON_R = 5.0, 1.5, 0.8, 0.25
_TICKS = 12


def _hall() -> GridMap:
    ny, nx = int(round(_HALL_Y / _RES)), int(round(_HALL_X / _RES))
    occ = np.zeros((ny, nx), dtype=np.int8)
    occ[0, :] = occ[-1, :] = 100
    occ[:, 0] = occ[:, -1] = 100
    return GridMap(occ, _RES, 0.0, 0.0, name="warm-up")


def _scan(cfg: Config, pose: Pose2D, t: float) -> Scan:
    """The hall, the box and the person as the LiDAR at ``pose`` sees them at ``t`` (s)."""
    lo, hi = math.radians(-135.0), math.radians(135.0)
    beams = 541
    inc = (hi - lo) / (beams - 1)
    ang = lo + inc * np.arange(beams)
    dx, dy = np.cos(ang + pose.theta), np.sin(ang + pose.theta)
    inner_lo, inner_hi_x, inner_hi_y = _RES, _HALL_X - _RES, _HALL_Y - _RES
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(dx > 0, (inner_hi_x - pose.x) / dx, np.where(dx < 0, (inner_lo - pose.x) / dx, np.inf))
        ty = np.where(dy > 0, (inner_hi_y - pose.y) / dy, np.where(dy < 0, (inner_lo - pose.y) / dy, np.inf))
    rng = np.minimum(tx, ty)
    person = (_PERSON_X, _PERSON_Y0 + _PERSON_VY * t, _PERSON_R)
    for cx, cy, r in (_BOX, _POST, person):
        ox, oy = cx - pose.x, cy - pose.y
        along = ox * dx + oy * dy
        d2 = ox * ox + oy * oy - along * along
        hit = (along > 0) & (d2 < r * r)
        near = along - np.sqrt(np.maximum(r * r - d2, 0.0))
        rng = np.where(hit & (near < rng), near, rng)
    valid = np.isfinite(rng) & (rng >= cfg.lidar.range_min) & (rng <= cfg.lidar.range_max)
    return Scan(t, float(ang[0]), float(inc), np.where(valid, rng, 0.0), valid)


def warm_up(cfg: Config) -> None:
    """Run every compiled core a period of ``cfg`` uses once (see the module docstring)."""
    global_planner.warm_up()
    cfg = dataclasses.replace(cfg, mission=dataclasses.replace(
        cfg.mission, initial_pose=(_START.x, _START.y, _START.theta), goal=None))
    core = RuntimeCore(cfg, _hall())
    period = float(cfg.control.period)
    commands: tuple = (SetPose(_START), GoalRequest(_GOAL[0], _GOAL[1], "warm-up"))
    for k in range(_TICKS):
        t = k * period
        # The wheels stay put: the estimator, the planner and the safety layer see a robot
        # that has not yet started, which is all the kernels need.
        out = core.tick(TickInputs(now=t, scan=_scan(cfg, _START, t), scan_seq=k,
                                   odometry=WheelOdometry(t, 0.0, 0.0), odometry_seq=k, commands=commands))
        commands = ()
        if out.plan_job is not None:
            core.deliver_plan(core.compute_plan(out.plan_job))
