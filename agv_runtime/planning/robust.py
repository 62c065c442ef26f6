"""The robust profile's layers around the paper's planner, per period (beyond the paper).

:class:`HybridPlanner` runs the paper's method every period (key-point switching, the adaptive
window, eq. 12-17). With ``planner.profile: robust`` it then hands over to :class:`RobustLayer`,
which decides the command and when to replan:

* the static world near the robot is the scan's returns (people's beams excluded), the obstacle
  memory and the map where the scan does not see (behind the robot, occluded);
* :class:`~agv_runtime.planning.motion.MotionSelector` picks the motion (the paper's command among
  the candidates) against that world and the predicted people;
* replans on the memory: at once when the path ahead runs into remembered obstacles, and every
  ``recovery.replan_period`` when the memory changed;
* :class:`~agv_runtime.planning.recovery.RecoveryManager` turns a stall into recoveries and, past
  the budget, a failed goal with its reason.

Deterministic: every input is a parameter, state lives in this object and is a function of the
inputs so far. Frames: map frame (metres, radians, REP-103); scans in the robot frame.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
from numba import njit
from scipy.ndimage import minimum_filter1d
from scipy.spatial import cKDTree

from agv_runtime.planning.grid_map import GridMap
from agv_runtime.planning.motion import MotionChoice, MotionInputs, MotionSelector, people_rows
from agv_runtime.planning.obstacle_memory import points_within
from agv_runtime.planning.recovery import Recovery, RecoveryManager, RecoveryStep
from agv_runtime.planning.velocity import goal_braking_speed
from agv_runtime.planning.walker_bands import LANE_SPACING, WalkerBands, choose_band_lane, near_corner
from agv_runtime.types import STOP, Pose2D, Scan, VelocityCommand

_EMPTY = np.zeros((0, 2), dtype=np.float64)
_NO_BEAMS = np.zeros(0, dtype=np.bool_)
# Path ahead (m) checked against the memory, and given to the motion layer.
PATH_CHECK_AHEAD = 6.0
PATH_LOCAL_AHEAD = 4.0
# Minimum time (s) between two replans of the path-blocked kind.
BLOCKED_REPLAN_INTERVAL = 0.5
# A remembered cell this near the robot (m beyond its radius) is left out of replans and checks.
KEEP_CLEAR = 0.15
# The memory gained or lost this many cells since the last plan: worth a periodic replan (edge
# cells of a seen obstacle flicker between scans; they are no reason to plan again).
MEMORY_REPLAN_CELLS = 8
# Static points farther than this (m) do not matter to any candidate motion.
STATIC_REACH = 4.0


# m: the motions keep this much more than the protective field's lateral margin at creep speed.
FIELD_CONTACT_SLACK = 0.005
ALONG_COS = 0.7  # |cos| between a person's walk and the path above which they walk along it
ALONG_MIN_SPEED = 0.2  # m/s: slower, a person's walkway tells which way they walk
LANE_SWEEP_TIME = 4.0  # s: how far ahead a person's walk blocks a lane (see RobustLayer._lane_gap)
LANE_GAP_HYSTERESIS = 0.1  # m: with no lane clear, a lane this much farther from people replaces the current
WALKWAY_CHECK_AHEAD = 3.0  # m of path ahead checked for walkways that a waiting robot would cross
WALKWAY_REPLAN = "walkway"  # the replan reason of a detour around a walkway
LANE_SIDE_HYSTERESIS = 0.3  # m: ... and a lane on the other side of the path, this much farther
LANE_CHECK_STEP = LANE_SPACING  # m: spacing of the path points a lane is checked at
LANE_GOAL_CLEAR = 2.0  # m: this near the goal along the path, the robot leaves its lane for the path
LANE_SMOOTH = 1.0  # m: the path's course is averaged this far each way for the lanes' normals
CENTRE_REACH = 3.0  # m: free space is looked for this far each side of the path (lanes, centre line)
CENTRE_WINDOW = 1.0  # m: a wall's nearest point within this along the path counts (doorways are no room)
GOAL_ARC_RANGE = 1.5  # m: within this of the goal, the speed is capped so the tightest arc reaches it
GOAL_ARC_SLACK = 0.8  # of omega_max: the arc to the goal leaves this much turn rate to spare


def _smooth_normals(base: np.ndarray, half: int) -> np.ndarray:
    """Unit left normals (N, 2) of the polyline ``base`` from its tangents averaged over
    ``half`` points each way."""
    tang = np.gradient(base, axis=0) if base.shape[0] > 1 else np.array([[1.0, 0.0]])
    norm = np.hypot(tang[:, 0], tang[:, 1])
    tang = tang / np.maximum(norm, 1e-12)[:, None]
    c = np.cumsum(np.vstack([np.zeros((1, 2)), tang]), axis=0)
    idx = np.arange(base.shape[0])
    lo, hi = np.maximum(idx - half, 0), np.minimum(idx + half + 1, base.shape[0])
    avg = c[hi] - c[lo]
    n = np.hypot(avg[:, 0], avg[:, 1])
    avg = np.where(n[:, None] > 1e-9, avg / np.maximum(n, 1e-12)[:, None], tang)
    return np.stack([-avg[:, 1], avg[:, 0]], axis=1)


def _along_path(people: np.ndarray, base: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Which people (bool per row) walk along the path ``base`` (left ``normals``): their
    velocity, or their walkway's axis when they are slow, within ALONG_COS of the path's
    direction at the path point nearest to them."""
    if people.shape[0] == 0 or base.shape[0] == 0:
        return np.zeros(people.shape[0], dtype=bool)
    near = np.argmin(np.hypot(base[:, 0][None, :] - people[:, 0][:, None],
                              base[:, 1][None, :] - people[:, 1][:, None]), axis=1)
    tx, ty = normals[near, 1], -normals[near, 0]  # tangent = normal turned right
    vx, vy = people[:, 2], people[:, 3]
    speed = np.hypot(vx, vy)
    ux, uy = people[:, 7] - people[:, 5], people[:, 8] - people[:, 6]
    length = np.hypot(ux, uy)
    walking = speed >= ALONG_MIN_SPEED
    dx = np.where(walking, vx, ux)
    dy = np.where(walking, vy, uy)
    norm = np.where(walking, speed, length)
    cos = np.abs(dx * tx + dy * ty) / np.maximum(norm, 1e-9)
    along: np.ndarray = (norm > 1e-9) & (cos >= ALONG_COS)
    return along


@njit(nogil=True, cache=True)
def _static_points(ranges: np.ndarray, valid: np.ndarray, beam_angles: np.ndarray, range_min: float,
                   angle_min: float, angle_inc: float, moving: np.ndarray, use_moving: bool, x: float, y: float,
                   theta: float, cand: np.ndarray, dx: np.ndarray, dy: np.ndarray,
                   bearing: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """:meth:`RobustLayer.static_points` after the bearings: the scan's returns nearer than
    STATIC_REACH (map frame; beams of ``moving`` left out when ``use_moving``), then the
    candidates ``cand`` (M, 2; offsets ``dx, dy`` from the robot, map-frame ``bearing`` rad)
    that the scan does not see, in order: a candidate is seen when the beam nearest its bearing
    is valid and reaches to within 0.1 m of it (the scan's own returns already say what is
    there). The arithmetic is the former numpy version's, per element."""
    n = ranges.shape[0]
    m = cand.shape[0]
    out = np.empty((n + m, 2))
    p = 0
    for k in range(n):
        r = ranges[k]
        if valid[k] and r >= range_min and r < STATIC_REACH and not (use_moving and moving[k]):
            a = beam_angles[k] + theta
            out[p, 0] = x + r * math.cos(a)
            out[p, 1] = y + r * math.sin(a)
            p += 1
    two_pi = 2.0 * math.pi
    for q in range(m):
        d = math.hypot(dx[q], dy[q])
        b = bearing[q] - theta
        b = (b + math.pi) % two_pi - math.pi
        k = int(np.rint((b - angle_min) / angle_inc))
        seen = 0 <= k < n and valid[k] and ranges[k] >= d - 0.1
        if not seen:
            out[p, 0] = cand[q, 0]
            out[p, 1] = cand[q, 1]
            p += 1
    return out[:p].copy()


@njit(nogil=True, cache=True)
def _nearest_vertex(path: np.ndarray, lo: int, hi: int, x: float, y: float) -> tuple[int, float]:  # pragma: no cover
    """(k, distance): the vertex ``lo + k`` of ``path[lo:hi]`` nearest (x, y) by hypot, the first
    of equals (and the first NaN), as np.argmin."""
    best = 0
    bd = math.inf
    for i in range(lo, hi):
        d = math.hypot(path[i, 0] - x, path[i, 1] - y)
        if i == lo or d < bd:
            best = i - lo
            bd = d
        if d != d:
            return i - lo, d
    return best, bd


@njit(nogil=True, cache=True)
def _blocked_by(pts: np.ndarray, ahead: np.ndarray, x: float, y: float, has_clear: bool, cx: float, cy: float,
                keep: float, far: float, radius: float) -> bool:  # pragma: no cover - compiled
    """:func:`_any_within` of the points farther than ``keep`` (m) from (cx, cy) (all of them
    when not ``has_clear``) and the path points farther than ``far`` from the robot (x, y):
    hypot distances, strictly greater, as the numpy masks of :meth:`RobustLayer.path_blocked`."""
    n = pts.shape[0]
    sel = np.empty((n, 2))
    k = 0
    for p in range(n):
        if not has_clear or math.hypot(pts[p, 0] - cx, pts[p, 1] - cy) > keep:
            sel[k, 0] = pts[p, 0]
            sel[k, 1] = pts[p, 1]
            k += 1
    m = ahead.shape[0]
    path = np.empty((m, 2))
    q = 0
    for a in range(m):
        if math.hypot(ahead[a, 0] - x, ahead[a, 1] - y) > far:
            path[q, 0] = ahead[a, 0]
            path[q, 1] = ahead[a, 1]
            q += 1
    return _any_within(sel[:k], path[:q], radius)


@njit(nogil=True, cache=True)
def _any_within(pts: np.ndarray, ahead: np.ndarray, radius: float) -> bool:  # pragma: no cover - compiled
    """Whether some point of ``pts`` (N, 2) is nearer than ``radius`` (m, strictly) to some
    point of ``ahead`` (M, 2): what a cKDTree query with ``distance_upper_bound=radius`` finds,
    with its arithmetic (squared distance dx^2 + dy^2 against radius^2), without building a tree
    every period. Points outside the bounding box of ``ahead`` grown by the radius (and a
    micrometre, so rounding never rejects a hit) are skipped before any pair is compared."""
    m = ahead.shape[0]
    if m == 0 or pts.shape[0] == 0:
        return False
    lo_x = hi_x = ahead[0, 0]
    lo_y = hi_y = ahead[0, 1]
    for a in range(1, m):
        lo_x = min(lo_x, ahead[a, 0])
        hi_x = max(hi_x, ahead[a, 0])
        lo_y = min(lo_y, ahead[a, 1])
        hi_y = max(hi_y, ahead[a, 1])
    grow = radius + 1e-6
    r2 = radius * radius
    for p in range(pts.shape[0]):
        x = pts[p, 0]
        y = pts[p, 1]
        if x < lo_x - grow or x > hi_x + grow or y < lo_y - grow or y > hi_y + grow:
            continue
        for a in range(m):
            dx = x - ahead[a, 0]
            dy = y - ahead[a, 1]
            if dx * dx + dy * dy < r2:
                return True
    return False


def _point_segment_distance(pts: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, J) distances (m) from points (N, 2) to the segments a[j] -> b[j] ((J, 2) each)."""
    ab = b - a
    L2 = np.maximum((ab * ab).sum(axis=1), 1e-12)
    rel = pts[:, None, :] - a[None, :, :]
    f = np.clip((rel * ab[None, :, :]).sum(axis=2) / L2[None, :], 0.0, 1.0)
    closest = a[None, :, :] + f[:, :, None] * ab[None, :, :]
    dist: np.ndarray = np.hypot(pts[:, None, 0] - closest[:, :, 0], pts[:, None, 1] - closest[:, :, 1])
    return dist


@dataclass(frozen=True, eq=False)
class Perception:
    """What perception hands the planner for one period: ``people`` (K, 11) tracked people as
    [x, y, vx, vy, radius, ax, ay, bx, by, half_width, walk_speed] (map frame, m, m/s; their
    walkway a -> b, walk_speed 0: none; K x 5 rows: no walkways); ``moving_beams`` (bool per beam of the scan):
    returns of those people, which are not static obstacles; ``held``: the wheels were held last
    period for a cause outside the planner (a device, the e-stop, localization; not an obstacle),
    so no progress then is no stall; ``moving`` (bool per people row, None: all): the tracker
    has confirmed that the person moves (only their disks are cleared from the obstacle memory,
    so a false track on a post does not erase the post)."""

    people: np.ndarray
    moving_beams: Optional[np.ndarray] = None
    held: bool = False
    moving: Optional[np.ndarray] = None


NO_PERCEPTION = Perception(np.zeros((0, 11), dtype=np.float64))


@dataclass(frozen=True)
class RobustOutcome:
    """The layer's decision: the command (before the acceleration limit), a replan reason ("" =
    none) with the blocked disks to add, and what diagnostics show."""

    command: VelocityCommand
    replan: str = ""
    motion: str = ""
    admissible: int = 0
    people_ttc: float = math.inf
    recovery: str = ""
    recovery_reason: str = ""
    failed: str = ""
    remaining: float = math.nan


def boundary_points(grid: GridMap, unknown_is_obstacle: bool) -> np.ndarray:
    """bool [ny, nx]: obstacle cells of the map with a free 4-neighbour (the walls' faces)."""
    mask = grid.obstacle_mask(unknown_is_obstacle)
    padded = np.pad(mask, 1, constant_values=True)
    inner = padded[1:-1, 1:-1]
    all_nb = padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
    faces: np.ndarray = inner & ~all_nb
    return faces


class _FaceIndex:
    """The map's obstacle faces (cell centres, map frame) bucketed in square tiles, so the faces
    near the robot are found without scanning the map each period."""

    TILE = 1.0  # m

    def __init__(self, grid: GridMap, faces: np.ndarray):
        jj, ii = np.nonzero(faces)
        x, y = grid.cell_to_world(ii, jj)
        self.origin = (grid.origin_x, grid.origin_y)
        tx = np.floor((x - grid.origin_x) / self.TILE).astype(np.int64)
        ty = np.floor((y - grid.origin_y) / self.TILE).astype(np.int64)
        self.tiles: dict[tuple[int, int], np.ndarray] = {}
        self._span: tuple[int, int, int, int] = (0, -1, 0, -1)  # tile range of _gathered
        self._gathered = _EMPTY
        if x.size:
            key = tx * 100003 + ty
            order = np.argsort(key, kind="stable")
            pts = np.stack([x[order], y[order]], axis=1)
            k_sorted = key[order]
            starts = np.flatnonzero(np.concatenate([[True], k_sorted[1:] != k_sorted[:-1]]))
            ends = np.concatenate([starts[1:], [k_sorted.size]])
            for a, b in zip(starts, ends):
                i = int(order[a])
                self.tiles[(int(tx[i]), int(ty[i]))] = pts[a:b]

    def near(self, x: float, y: float, radius: float) -> np.ndarray:
        ox, oy = self.origin
        t0x, t1x = int(math.floor((x - radius - ox) / self.TILE)), int(math.floor((x + radius - ox) / self.TILE))
        t0y, t1y = int(math.floor((y - radius - oy) / self.TILE)), int(math.floor((y + radius - oy) / self.TILE))
        span = (t0x, t1x, t0y, t1y)
        if span != self._span:
            # The robot stays within the same tiles for many periods: gather them only on a change.
            parts = [self.tiles[(i, j)] for i in range(t0x, t1x + 1) for j in range(t0y, t1y + 1)
                     if (i, j) in self.tiles]
            self._span = span
            self._gathered = (np.concatenate(parts, axis=0) if len(parts) > 1 else parts[0]) if parts else _EMPTY
        pts = self._gathered
        if pts.shape[0] == 0:
            return _EMPTY
        return points_within(pts, float(x), float(y), float(radius))


class RobustLayer:
    """See the module docstring. ``cfg``: the whole Config; ``memory``: the obstacle memory (an
    :class:`~agv_runtime.planning.obstacle_memory.ObstacleMemory` or None)."""

    def __init__(self, grid: GridMap, cfg: Any, memory: Any = None, risk_map: Any = None):
        self.grid = grid
        self.risk_map = risk_map  # the map's RiskMap (C-space distances), for the lanes
        self.cfg = cfg
        self.memory = memory
        r = cfg.robot
        self.radius = float(r.radius)
        contact = cfg.planner.motion.contact_margin
        fields = cfg.safety.fields
        if fields.enabled and fields.lateral_margins:
            contact = max(contact, float(fields.lateral_margins[0]) + FIELD_CONTACT_SLACK)
        self.motion = MotionSelector(cfg.planner.motion, r.radius, r.v_max, r.omega_max, r.acc_max, r.alpha_max,
                                     contact_margin=contact)
        self.recovery = RecoveryManager(cfg.planner.recovery)
        self.rcfg = cfg.planner.recovery
        self._faces = _FaceIndex(grid, boundary_points(grid, cfg.planner.global_.unknown_is_obstacle))
        self._trail: deque[tuple[float, float]] = deque(maxlen=400)
        self._blocked: list[tuple[float, float, float, float]] = []  # x, y, radius, until
        self._last_request_t = -math.inf
        self._planned_count = 0
        self._path_index = 0
        self._cum = np.zeros(1)
        self._path = _EMPTY
        self._last_theta: Optional[float] = None
        self._last_choice: Optional[MotionChoice] = None
        self._failed = ""
        self._behaviour_from = (0.0, 0.0)
        self._retry_after = -math.inf
        self._blocked_key: tuple[int, ...] = ()
        self.lane = 0.0  # lateral offset (m, + left) of the reference from the path, for people
        # Since when (s) the path has crossed a walkway, and the path then left to drive (m).
        self._walkway_wait_since: Optional[tuple[float, float]] = None
        self._lane_since = -math.inf
        self._lane_start = 0.0  # bands: the robot's lateral offset (m) now, where the lane's ramp starts
        # bands: the free space's centre line, as offsets (m, + left) from the path points ahead,
        # one per lane check point (LANE_CHECK_STEP apart); lanes are offsets from it.
        self._centre = np.zeros(0)
        self._lane_normals = np.zeros((0, 2))
        self._walls = grid.obstacle_mask(cfg.planner.global_.unknown_is_obstacle)
        self._bands = WalkerBands(cfg.planner.motion.lane_memory)
        # Where the last replan was asked from, and where the installed plan was: the memory
        # cells near that spot were left out of the plan (KEEP_CLEAR), so they are left out of
        # the path's block check too (else a plan is "blocked" by what it was told to ignore,
        # and the next replan flips back to the other route).
        self._request_xy: Optional[tuple[float, float]] = None
        self._plan_clear_xy: Optional[tuple[float, float]] = None
        self._held: list[tuple[np.ndarray, float]] = []  # cells that blocked a path, held until
        self._people_seen = False  # the last period tracked someone

    # ------------------------------------------------------------------ plan hand-over
    def new_plan(self, path_xy: np.ndarray, new_goal: bool, t: float) -> None:
        """A plan was installed (a new goal, or a replan of the current one)."""
        self._path = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
        seg = np.hypot(*np.diff(self._path, axis=0).T) if self._path.shape[0] > 1 else np.zeros(0)
        self._cum = np.concatenate([[0.0], np.cumsum(seg)])
        self._path_index = 0
        remaining = float(self._cum[-1])
        self._plan_clear_xy = None if new_goal else self._request_xy
        if new_goal:
            self.recovery.reset(t, remaining)
            self._blocked.clear()
            self._held.clear()
            self._trail.clear()
            self._bands.clear()
            self._failed = ""
        else:
            self.recovery.new_plan(remaining)
        self._planned_count = self.memory.occupied_count if self.memory is not None else 0

    def keeps_route(self, path_xy: np.ndarray, reason: str, pose: Optional[Pose2D], t: float) -> bool:
        """Whether a replan's new path is dropped and the current route kept (hysteresis): only
        for a periodic replan (reason "memory"; a blocked path or a recovery always takes the new
        one) while nobody is tracked, when the rest of the current path is still clear of what a replan stamps (a longer
        new path may only mean the current one is blocked out of the block check's reach) and
        the new path is not shorter by ``recovery.route_hysteresis`` of what is left to drive. Without it, cells
        that come and go at the edge of what the LiDAR sees flip the route between two gaps."""
        frac = self.rcfg.route_hysteresis
        if reason != "memory" or frac <= 0.0 or self._path.shape[0] < 2 or self.memory is None or pose is None:
            return False
        if self._people_seen:
            return False  # with people about, a new route is how the robot gets out of their way
        new = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
        new_len = float(np.hypot(*np.diff(new, axis=0).T).sum()) if new.shape[0] > 1 else 0.0
        left = self._advance(pose)
        if new_len < (1.0 - frac) * left or not self._route_clear(pose, t):
            return False
        self._planned_count = self.memory.occupied_count  # the memory as it is now was considered
        self._last_request_t = t
        return True

    def replan_failed(self, t: float) -> None:
        """The shell could not plan around what the robot saw (no path): keep the current plan,
        and ask again only after ``recovery.replan_period`` (the memory may clear meanwhile)."""
        self._last_request_t = t
        self._retry_after = t + self.rcfg.replan_period

    # ------------------------------------------------------------------ per period
    def step(self, scan: Scan, pose: Pose2D, t: float, nominal: VelocityCommand, previous: VelocityCommand,
             carrot_distance: float, dist_goal: float, perception: Perception) -> RobustOutcome:
        cfg = self.cfg
        self._record_trail(pose)
        remaining = self._advance(pose)
        people = people_rows(perception.people)
        self._people_seen = people.shape[0] > 0
        points = self.static_points(scan, pose, perception.moving_beams)
        v_cap = goal_braking_speed(dist_goal, cfg.planner.local.goal_tolerance, cfg.robot.acc_max) \
            if cfg.planner.local.goal_braking else math.inf
        v_cap = min(v_cap, self._goal_arc_speed(pose, dist_goal))
        self._choose_lane(pose, people, points, t, perception.moving)
        reference = self.path_ahead()
        if self.lane != 0.0:
            reference = self._offset(reference, pose, self.lane, self._lane_start, self._centre, self._lane_normals)
        inputs = MotionInputs(pose, previous.v, previous.omega, points, people, reference,
                              carrot_distance, nominal, v_cap, nominal_weight=1.0 if self.lane == 0.0 else 0.0)
        yielding = self._last_choice is not None and people.shape[0] > 0 and (
            self._last_choice.kind == "escape" or self._last_choice.people_ttc < cfg.planner.motion.horizon)
        rec = self.recovery.step(t, remaining, yielding, held=perception.held)
        if rec.failed:
            self._failed = rec.failed
            return RobustOutcome(STOP, failed=rec.failed, remaining=remaining)
        replan = ""
        if rec.block:
            self._block_ahead(pose, t)
        if rec.replan:
            replan = rec.replan
        elif self._walkway_detour(rec.active is Recovery.NONE, people, remaining, t):
            replan = WALKWAY_REPLAN
        cmd, motion, choice = self._behaviour(rec, inputs, pose, t)
        if not replan:
            replan = self._replan_trigger(pose, t)
        if replan:
            self._last_request_t = t
        self._last_choice = choice
        self._last_theta = pose.theta
        return RobustOutcome(cmd, replan, motion, choice.admissible if choice else 0,
                             choice.people_ttc if choice else math.inf, rec.active.value if rec.active else "",
                             rec.reason, "", remaining)

    def _goal_arc_speed(self, pose: Pose2D, dist_goal: float) -> float:
        """Near the goal, the speed (m/s) at which an arc the robot can turn still runs through
        it: a goal beside or behind the robot, inside its turning circle at speed, is reached by
        turning first (at speed the robot would circle it, each arc missing it). inf: no cap."""
        if dist_goal > GOAL_ARC_RANGE or self._path.shape[0] == 0:
            return math.inf
        dx, dy = float(self._path[-1, 0]) - pose.x, float(self._path[-1, 1]) - pose.y
        c, sn = math.cos(pose.theta), math.sin(pose.theta)
        fx, fy = c * dx + sn * dy, -sn * dx + c * dy  # the goal in the robot frame
        if fx <= 0.0:
            return 0.0
        if abs(fy) < 1e-6:
            return math.inf
        radius = (fx * fx + fy * fy) / (2.0 * abs(fy))  # the circle through the goal, tangent to the heading
        return GOAL_ARC_SLACK * float(self.cfg.robot.omega_max) * radius

    # ------------------------------------------------------------------ behaviours
    def _behaviour(self, rec: RecoveryStep, inputs: MotionInputs, pose: Pose2D,
                   t: float) -> tuple[VelocityCommand, str, Optional[MotionChoice]]:
        kind = self.recovery.active
        if kind is Recovery.NONE:
            choice = self.motion.select(inputs)
            return choice.command, choice.kind, choice
        if rec.started:
            self._behaviour_from = (pose.x, pose.y)
        elif kind is Recovery.ROTATE and self._last_theta is not None:
            self.recovery.turned += abs((pose.theta - self._last_theta + math.pi) % (2.0 * math.pi) - math.pi)
        elif kind is Recovery.BACKUP:
            self.recovery.backed = max(self.recovery.backed, math.hypot(pose.x - self._behaviour_from[0],
                                                                        pose.y - self._behaviour_from[1]))
        if self.recovery.behaviour_done(t):
            self.recovery.finish(t)
            self._last_request_t = -math.inf  # replan at once after the behaviour
            choice = self.motion.select(inputs)
            return choice.command, choice.kind, choice
        if kind is Recovery.ROTATE:
            cmd = VelocityCommand(0.0, 0.6 * self.cfg.robot.omega_max)
        elif kind is Recovery.BACKUP:
            cmd = self._backup_command(pose)
        else:
            cmd = STOP
        # A behaviour never runs into people or, backing up, into what is behind.
        check = self.motion.evaluate(inputs, cmd)
        if check.admissible == 0:
            if kind is Recovery.BACKUP:
                self.recovery.backed = self.rcfg.backup_distance  # no room behind: end it
            choice = self.motion.select(inputs)
            return choice.command, choice.kind, choice
        return cmd, kind.value, check

    def _backup_command(self, pose: Pose2D) -> VelocityCommand:
        """Reverse along the trail: steer the robot's rear toward the trail point ~0.3 m back."""
        speed = self.rcfg.backup_speed
        target = None
        for x, y in reversed(self._trail):
            if math.hypot(x - pose.x, y - pose.y) >= 0.3:
                target = (x, y)
                break
        if target is None:
            return VelocityCommand(-speed, 0.0)
        bearing = math.atan2(target[1] - pose.y, target[0] - pose.x) - pose.theta
        err = (bearing - math.pi + math.pi) % (2.0 * math.pi) - math.pi  # rear direction error
        omega = max(-0.5 * self.cfg.robot.omega_max, min(0.5 * self.cfg.robot.omega_max, 1.5 * err))
        return VelocityCommand(-speed, omega)

    # ------------------------------------------------------------------ replanning
    def _replan_trigger(self, pose: Pose2D, t: float) -> str:
        mem = self.memory
        if mem is None or self._path.shape[0] == 0:
            return ""
        since = t - self._last_request_t
        if t < self._retry_after:
            return ""
        if since >= BLOCKED_REPLAN_INTERVAL and self.path_blocked(pose, t):
            return "blocked"
        if since >= self.rcfg.replan_period and abs(mem.occupied_count - self._planned_count) >= MEMORY_REPLAN_CELLS:
            return "memory"
        return ""

    def path_blocked(self, pose: Pose2D, t: float) -> bool:
        """Whether the path ahead (``PATH_CHECK_AHEAD`` m) passes within robot.radius of a
        remembered obstacle (i.e. through the memory's C-space) or a cell held from an earlier
        block, beyond the robot's own spot, at time ``t`` (s). Checked again only when the
        memory, the plan or the robot's place on it changed."""
        key = (self.memory.version, id(self._path), self._path_index // 4)
        if key == self._blocked_key:
            return False  # unchanged since a check that found nothing (a found block replans)
        self._blocked_key = key
        ahead = self._path_slice(PATH_CHECK_AHEAD)
        if ahead.shape[0] == 0:
            return False
        pts = self.memory.points_near(pose.x, pose.y, PATH_CHECK_AHEAD + self.radius)
        held = self._held_points(t)
        if held.shape[0]:
            pts = np.concatenate([pts, held], axis=0)
        if pts.shape[0] == 0:
            return False
        # Cells near where the installed plan was asked from were left out of it (KEEP_CLEAR);
        # remembered cells within radius + KEEP_CLEAR of the robot are left out of replans (its
        # own spot), so path points that only those cells could block are not checked either.
        clear = self._plan_clear_xy
        cx, cy = clear if clear is not None else (0.0, 0.0)
        if not _blocked_by(np.ascontiguousarray(pts), np.ascontiguousarray(ahead), float(pose.x), float(pose.y),
                           clear is not None, float(cx), float(cy), self.radius + KEEP_CLEAR,
                           2.0 * self.radius + KEEP_CLEAR, self.radius):
            return False
        if clear is not None:
            pts = pts[np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) > self.radius + KEEP_CLEAR]
        ahead = ahead[np.hypot(ahead[:, 0] - pose.x, ahead[:, 1] - pose.y) > 2.0 * self.radius + KEEP_CLEAR]
        hold = self.rcfg.blocked_hold_time
        if hold > 0.0:
            # What blocked this path is held for the replans to come: a cell the memory drops soon
            # after (cleared by a beam past its edge, or by a false track on it) must not send the
            # robot straight back into the passage it just turned away from.
            db, _ = cKDTree(ahead).query(pts, distance_upper_bound=self.radius)
            self._held.append((pts[np.isfinite(db)].copy(), t + hold))
        return True

    def _held_points(self, t: float) -> np.ndarray:
        """(M, 2) cells that blocked a path within the last ``recovery.blocked_hold_time`` s."""
        self._held = [h for h in self._held if h[1] > t]
        if not self._held:
            return _EMPTY
        return np.concatenate([h[0] for h in self._held], axis=0)

    def _route_clear(self, pose: Pose2D, t: float) -> bool:
        """Whether the whole rest of the current path keeps robot.radius from everything a
        replan would stamp (memory, held cells, passages marked blocked), beyond the robot's spot."""
        rest = self._path[self._path_index:]
        pts = self._stamped(pose, t)
        far = np.hypot(rest[:, 0] - pose.x, rest[:, 1] - pose.y) > 2.0 * self.radius + KEEP_CLEAR
        rest = rest[far]
        if rest.shape[0] == 0 or pts.shape[0] == 0:
            return True
        d, _ = cKDTree(pts).query(rest, distance_upper_bound=self.radius)
        return not bool(np.isfinite(d).any())

    def replan_obstacles(self, pose: Pose2D, t: float) -> np.ndarray:
        """(M, 2) map-frame points to stamp into the map for a replan: the remembered obstacles
        (except those at the robot's own spot) and the passages marked blocked."""
        self._request_xy = (float(pose.x), float(pose.y))
        return self._stamped(pose, t)

    def _stamped(self, pose: Pose2D, t: float) -> np.ndarray:
        self._blocked = [b for b in self._blocked if b[3] > t]
        parts = []
        if self.memory is not None:
            pts = self.memory.occupied_xy()
            held = self._held_points(t)
            if held.shape[0]:
                pts = np.concatenate([pts, held], axis=0)
            if pts.shape[0]:
                keep = np.hypot(pts[:, 0] - pose.x, pts[:, 1] - pose.y) > self.radius + KEEP_CLEAR
                parts.append(pts[keep])
        res = self.grid.resolution
        for bx, by, br, _ in self._blocked:
            k = int(math.ceil(br / res))
            off = np.arange(-k, k + 1) * res
            gx, gy = np.meshgrid(bx + off, by + off)
            inside = (gx - bx) ** 2 + (gy - by) ** 2 <= br * br
            disk = np.stack([gx[inside], gy[inside]], axis=1)
            disk = disk[np.hypot(disk[:, 0] - pose.x, disk[:, 1] - pose.y) > self.radius + KEEP_CLEAR]
            parts.append(disk)
        return np.concatenate(parts, axis=0) if parts else _EMPTY

    def _walkway_detour(self, free: bool, people: np.ndarray, remaining: float, t: float) -> bool:
        """Whether to replan around a walkway: for ``walkway_detour_time`` s the path ahead
        (WALKWAY_CHECK_AHEAD m) has crossed the walkway of a tracked person and the robot got no
        nearer the goal than ``recovery.stall_distance`` (it waits for them); that walkway is then
        marked blocked for ``block_time``. A person pacing across the only aisle to the goal
        keeps the robot waiting (the replan finds no way round and the plan stays); one pacing
        across an aisle with another way round is detoured. ``free``: no recovery behaviour runs."""
        limit = self.rcfg.walkway_detour_time
        crossed = self._crossed_walkways(people) if free and limit > 0.0 else []
        since = self._walkway_wait_since
        if not crossed or (since is not None and since[1] - remaining > self.rcfg.stall_distance):
            self._walkway_wait_since = None
            return False
        if since is None:
            self._walkway_wait_since = (t, remaining)
            return False
        if t - since[0] < limit:
            return False
        self._walkway_wait_since = None  # the next detour only after another full wait
        until = t + self.rcfg.block_time
        for ax, ay, bx, by, reach in crossed:
            n = max(1, int(math.ceil(math.hypot(bx - ax, by - ay) / (0.5 * reach))))
            for k in range(n + 1):
                f = k / n
                self._blocked.append((ax + f * (bx - ax), ay + f * (by - ay), reach, until))
        self._blocked_key = ()
        return True

    def _crossed_walkways(self, people: np.ndarray) -> list[tuple[float, float, float, float, float]]:
        """The walkways (a, b, reach: person radius + half-width, m) across the path ahead: it
        passes within robot.radius of them, and they do not run along it (people who walk along
        the path are passed in a lane, not detoured)."""
        if people.shape[0] == 0:
            return []
        walk = people[people[:, 10] > 0.0]
        ahead = self._path_slice(WALKWAY_CHECK_AHEAD)
        if walk.shape[0] < 1 or ahead.shape[0] < 2:
            return []
        d = _point_segment_distance(ahead, walk[:, 5:7], walk[:, 7:9])  # (N, K)
        reach = walk[:, 4] + walk[:, 9]
        near = np.argmin(d, axis=0)
        tangent = ahead[np.minimum(near + 1, ahead.shape[0] - 1)] - ahead[np.maximum(near - 1, 0)]
        axis = walk[:, 7:9] - walk[:, 5:7]
        cos = np.abs((tangent * axis).sum(axis=1)) / np.maximum(
            np.hypot(*tangent.T) * np.hypot(*axis.T), 1e-9)
        hit = (d < (reach + self.radius)[None, :]).any(axis=0) & (cos < ALONG_COS)
        return [(float(r[5]), float(r[6]), float(r[7]), float(r[8]), float(r[4] + r[9])) for r in walk[hit]]

    def _block_ahead(self, pose: Pose2D, t: float) -> None:
        """Mark the passage the robot is stuck at: the path point ~0.6 m ahead, for block_time."""
        ahead = self._path_slice(1.2)
        if ahead.shape[0] == 0:
            return
        d = np.hypot(ahead[:, 0] - pose.x, ahead[:, 1] - pose.y)
        k = int(np.argmin(np.abs(d - (self.radius + self.rcfg.block_radius + 0.05))))
        gx, gy = self._path[-1]
        if math.hypot(ahead[k, 0] - gx, ahead[k, 1] - gy) <= self.rcfg.block_radius + self.radius:
            return  # the goal itself is there: blocking it would only make the goal unreachable
        self._blocked.append((float(ahead[k, 0]), float(ahead[k, 1]), self.rcfg.block_radius,
                              t + self.rcfg.block_time))

    # ------------------------------------------------------------------ lanes for people
    def _choose_lane(self, pose: Pose2D, people: np.ndarray, points: np.ndarray, t: float,
                     moving: Optional[np.ndarray] = None) -> None:
        """Pick the lateral offset of the reference (``planner.motion.lane_offsets``, in order)
        whose lane no moving person is predicted to cross near the robot, and that stays clear of
        the map and the memory; keep a lane ``lane_hold`` s before going back."""
        mc = self.cfg.planner.motion
        offsets = tuple(mc.lane_offsets)
        if not offsets:
            self.lane = 0.0
            return
        if mc.lane_mode == "bands":
            self._choose_band_lane(pose, people, points, t, moving)
            return
        if people.shape[0] == 0:
            if t - self._lane_since >= mc.lane_hold:
                self.lane = 0.0
            return
        ahead = self._path_slice(mc.lane_lookahead)
        if ahead.shape[0] < 2:
            self.lane = 0.0
            return
        step = max(1, int(round(0.2 / max(self.grid.resolution, 1e-3))))
        base, normals = ahead[::step], self._normals(ahead)[::step]
        # Lanes are for people who walk along the path (towards the robot or with it); one who
        # crosses it is waited for by the motion layer, whichever lane the robot is in.
        people = people[_along_path(people, base, normals)]
        if people.shape[0] == 0:
            if t - self._lane_since >= mc.lane_hold:
                self.lane = 0.0
            return
        seg = np.hypot(*np.diff(np.vstack([[pose.x, pose.y], base]), axis=0).T)
        times = np.cumsum(seg) / max(0.8 * self.cfg.robot.v_max, 1e-3)
        ramp = np.clip(np.concatenate([[0.0], np.cumsum(seg[1:])]) / 1.0, 0.0, 1.0)[:, None]
        lanes = base[None, :, :] + np.array(offsets)[:, None, None] * ramp[None, :, :] * normals[None, :, :]
        clear = self._lanes_clear_of_static(lanes, points)
        gaps = {o: self._lane_gap(lanes[k], o == 0.0 or bool(clear[k]), times, people)
                for k, o in enumerate(offsets)}
        free = [o for o in offsets if gaps[o] >= mc.lane_clearance]
        if not free:
            # No lane is clear: the one that keeps farthest from people, when it is clearly
            # better than the current one (the motion layer yields on whichever it is). A lane
            # is kept lane_hold s, unless the map or memory closes it; and to the other side of
            # the path (across the people's line) only by a wide margin: gaps that differ by a
            # few cm as people come closer must not swing the robot from side to side.
            best = max(offsets, key=lambda o: gaps[o])
            current = gaps.get(self.lane, -math.inf)
            margin = LANE_GAP_HYSTERESIS
            if self.lane != 0.0 and best * self.lane < 0.0:
                margin = LANE_SIDE_HYSTERESIS
            held = current > -math.inf and t - self._lane_since < mc.lane_hold
            if gaps[best] > -math.inf and gaps[best] > current + margin and not held:
                self.lane = best
                self._lane_since = t
            return
        if self.lane in free:
            # A clear lane is kept unless a preferred one has been clear long enough.
            if offsets.index(free[0]) < offsets.index(self.lane) if self.lane in offsets else True:
                if t - self._lane_since >= mc.lane_hold:
                    self.lane = free[0]
                    self._lane_since = t
            return
        self.lane = free[0]
        self._lane_since = t

    def _choose_band_lane(self, pose: Pose2D, people: np.ndarray, points: np.ndarray, t: float,
                          moving: Optional[np.ndarray] = None) -> None:
        """``lane_mode: bands`` (see :mod:`~agv_runtime.planning.walker_bands`): remember who
        walks along the path, and keep the lane clear of their bands; back on the path
        ``lane_hold`` s after no band is left. ``moving`` (bool per people row, None: all): only
        tracks the tracker has confirmed moving leave a band (a false track on a post in
        clutter would send the robot into a lane for lane_memory s)."""
        mc = self.cfg.planner.motion
        ahead = self._path_slice(mc.lane_lookahead)
        if ahead.shape[0] < 2:
            self.lane = 0.0
            return
        step = max(1, int(round(LANE_CHECK_STEP / max(self.grid.resolution, 1e-3))))
        base = ahead[::step]
        # Offsets are taken across the path's course smoothed over LANE_SMOOTH, and from the
        # centre line of the free space, not from the path: a replan that jogs the path around
        # someone's stamp would otherwise tilt and move every band and lane with it.
        normals = _smooth_normals(base, max(1, int(round(LANE_SMOOTH / LANE_CHECK_STEP))))
        self._lane_normals = normals
        walkers = people if moving is None or moving.shape[0] != people.shape[0] else people[moving]
        if walkers.shape[0]:
            self._bands.remember(walkers[_along_path(walkers, base, normals)], t)
        else:
            self._bands.remember(walkers, t)  # forgets what is older than lane_memory
        if len(self._bands) == 0 and self.lane == 0.0:
            return  # nobody walks along the path, nor did lately (and the free space is not looked at)
        self._centre = self._centre_line(base, normals)
        to_goal = float(self._cum[-1] - self._cum[self._path_index]) if self._cum.size else math.inf
        corner = near_corner(normals, LANE_CHECK_STEP)
        if corner[0] or to_goal < LANE_GOAL_CLEAR:
            # At a turn the lanes, offsets of the path, would cut across its inside or run into
            # its outside wall: the robot turns on the path and takes a lane again after it. And
            # the goal is on the path (no person's route comes near it).
            self.lane = 0.0
            self._lane_since = t
            return
        bands = self._bands.bands(base, normals, t, self._centre, corner)
        if bands.shape[0] == 0:
            if self.lane != 0.0 and t - self._lane_since >= mc.lane_hold:
                self.lane = 0.0
                self._lane_since = t
            return
        widest = max(abs(float(o)) for o in mc.lane_offsets)
        n = int(math.floor(widest / mc.lane_step + 1e-9))
        offsets = mc.lane_step * np.arange(-n, n + 1, dtype=np.float64)
        # A person's own returns are no wall for a lane (the track's disk may not cover them all).
        if points.shape[0] and people.shape[0]:
            d = np.hypot(points[:, 0, None] - people[None, :, 0], points[:, 1, None] - people[None, :, 1])
            points = points[(d > people[None, :, 4] + 0.3).all(axis=1)]
        lanes = base[None, :, :] + (offsets[:, None, None] + self._centre[None, :, None]) * normals[None, :, :]
        static_ok = self._lanes_clear_of_static(lanes, points)
        robot_offset = float((np.array([pose.x, pose.y]) - base[0]) @ normals[0]) - float(self._centre[0])
        choice = choose_band_lane(offsets, static_ok, bands, self.lane, robot_offset,
                                  self.radius + mc.lane_clearance, LANE_GAP_HYSTERESIS)
        if choice.offset != self.lane:
            self.lane = choice.offset
            self._lane_since = t
        # The reference leads from where the robot is to its lane (from the path, it would pull
        # a robot already in its lane back toward the walker's line).
        self._lane_start = robot_offset + float(self._centre[0])

    def _centre_line(self, base: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """(N,) offsets (m, + left) of the map's free-space centre from the path points ``base``:
        half the difference of the free extents to each side along ``normals`` (each the nearest
        wall within CENTRE_WINDOW along the path, at most CENTRE_REACH)."""
        g = self.grid
        steps = np.arange(1, int(CENTRE_REACH / g.resolution) + 1) * g.resolution
        extents = []
        for side in (1.0, -1.0):
            pts = base[:, None, :] + side * steps[None, :, None] * normals[:, None, :]
            i, j = g.world_to_cell(pts[..., 0], pts[..., 1])
            inside = g.in_bounds(i, j)
            wall = ~inside
            wall[inside] = self._walls[j[inside], i[inside]]
            first = np.where(wall.any(axis=1), np.argmax(wall, axis=1), steps.size - 1)
            extents.append(minimum_filter1d(steps[first], size=2 * int(CENTRE_WINDOW / LANE_CHECK_STEP) + 1,
                                            mode="nearest"))
        centre: np.ndarray = 0.5 * (extents[0] - extents[1])
        return centre

    def _lane_gap(self, lane: np.ndarray, static_clear: bool, times: np.ndarray, people: np.ndarray) -> float:
        """The smallest gap (m) between the robot driving the lane (points reached at ``times``
        s) and a person: their predicted disk then, where they will walk in the next
        LANE_SWEEP_TIME s, and their walkway; -inf for a lane that does not stay clear of the
        map and memory (``static_clear``; the path itself always is)."""
        if not static_clear:
            return -math.inf
        qx = people[:, 0][None, :] + people[:, 2][None, :] * times[:, None]
        qy = people[:, 1][None, :] + people[:, 3][None, :] * times[:, None]
        gap = np.hypot(lane[:, 0][:, None] - qx, lane[:, 1][:, None] - qy) - people[:, 4][None, :]
        # The robot's own speed is no promise of when it gets somewhere: where a person will
        # walk soon, and where they have been walking, is no lane to wait or meet them in.
        sweep = min(float(times[-1]) if times.size else 0.0, LANE_SWEEP_TIME)
        ends = people[:, :2] + people[:, 2:4] * sweep
        d = np.minimum(gap, _point_segment_distance(lane, people[:, :2], ends) - people[:, 4][None, :])
        walk = people[:, 10] > 0.0
        if walk.any():
            dw = _point_segment_distance(lane, people[walk, 5:7], people[walk, 7:9])
            d[:, walk] = np.minimum(d[:, walk], dw - people[walk, 4][None, :] - people[walk, 9][None, :])
        return float(d.min()) - self.radius if d.size else math.inf

    def _lanes_clear_of_static(self, lanes: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(L,) bool: which of the lanes (L, N, 2) keep ``lane_wall_clearance`` beyond the robot's
        radius from the map (its C-space distances) and from the static ``points`` (P, 2)."""
        need = self.radius + self.cfg.planner.motion.lane_wall_clearance
        flat = lanes.reshape(-1, 2)
        ok = np.ones(flat.shape[0], dtype=bool)
        rm = self.risk_map
        if rm is not None:
            g = self.grid
            i, j = g.world_to_cell(flat[:, 0], flat[:, 1])
            inside = g.in_bounds(i, j)
            ok &= inside
            ok[inside] = rm.distance[j[inside], i[inside]] * g.resolution >= need - self.radius
        if points.shape[0]:
            lo, hi = flat.min(axis=0) - need, flat.max(axis=0) + need
            near = points[((points >= lo) & (points <= hi)).all(axis=1)]
            if near.shape[0]:
                d, _ = cKDTree(near).query(flat, distance_upper_bound=need)
                ok &= ~np.isfinite(np.asarray(d))
        out = np.asarray(ok.reshape(lanes.shape[:2]).all(axis=1), dtype=bool)
        return out

    @staticmethod
    def _normals(ahead: np.ndarray) -> np.ndarray:
        """Unit left normals (N, 2) of a polyline."""
        tang = np.gradient(ahead, axis=0)
        norm = np.hypot(tang[:, 0], tang[:, 1])
        norm[norm == 0.0] = 1.0
        return np.stack([-tang[:, 1] / norm, tang[:, 0] / norm], axis=1)

    def _offset(self, ahead: np.ndarray, pose: Pose2D, offset: float, start: float = 0.0,
                centre: Optional[np.ndarray] = None, normals: Optional[np.ndarray] = None) -> np.ndarray:
        """The path points shifted ``offset`` (m, + left) along their normals, ramping in over the
        first metre ahead of the robot from ``start`` (m, the robot's offset from the path; 0:
        the path) so the reference does not jump sideways. ``centre`` (bands): the offset is
        from the free space's centre line, given at the lane check points (LANE_CHECK_STEP)."""
        if ahead.shape[0] < 2 or offset == 0.0:
            return ahead
        seg = np.hypot(*np.diff(ahead, axis=0).T)
        along = np.concatenate([[0.0], np.cumsum(seg)])
        ramp = np.clip(along / 1.0, 0.0, 1.0)[:, None]
        target: float | np.ndarray = offset
        n = self._normals(ahead)
        if centre is not None and centre.size:
            at = LANE_CHECK_STEP * np.arange(centre.size)
            target = offset + np.interp(along, at, centre)[:, None]
            if normals is not None and normals.shape[0] == centre.size:
                n = np.column_stack([np.interp(along, at, normals[:, 0]), np.interp(along, at, normals[:, 1])])
                n /= np.maximum(np.hypot(n[:, 0], n[:, 1]), 1e-9)[:, None]
        lateral = start + (target - start) * ramp
        shifted: np.ndarray = ahead + lateral * n
        return shifted

    # ------------------------------------------------------------------ world and path
    def static_points(self, scan: Scan, pose: Pose2D, moving_beams: Optional[np.ndarray]) -> np.ndarray:
        """(P, 2) map-frame static obstacle points near the robot: the scan's returns (people's
        beams left out), and memory cells and map faces the scan does not see right now."""
        unseen = [self._faces_near(pose, STATIC_REACH * 0.75)]
        if self.memory is not None:
            unseen.append(self.memory.points_near(pose.x, pose.y, self.cfg.planner.memory.local_radius))
        cand = np.concatenate(unseen, axis=0)
        # The bearings stay numpy's arctan2 (numba's math.atan2 can differ in the last bit).
        dx, dy = cand[:, 0] - pose.x, cand[:, 1] - pose.y
        bearing = np.arctan2(dy, dx)
        moving = _NO_BEAMS if moving_beams is None else np.asarray(moving_beams, dtype=bool)
        return _static_points(scan.ranges, scan.valid, scan.angles, float(scan.range_min), float(scan.angle_min),
                              float(scan.angle_increment), moving, moving_beams is not None, float(pose.x),
                              float(pose.y), float(pose.theta), cand, dx, dy, bearing)

    def _faces_near(self, pose: Pose2D, radius: float) -> np.ndarray:
        return self._faces.near(pose.x, pose.y, radius)

    def _advance(self, pose: Pose2D) -> float:
        """Move the progress index to the nearest path vertex ahead; the path still to drive (m)."""
        path = self._path
        if path.shape[0] == 0:
            return math.inf
        lo = self._path_index
        hi = min(path.shape[0], lo + 200)
        k, dk = _nearest_vertex(path, lo, hi, float(pose.x), float(pose.y))
        self._path_index = lo + k
        return float(self._cum[-1] - self._cum[self._path_index] + dk)

    def _path_slice(self, length: float) -> np.ndarray:
        path = self._path
        if path.shape[0] == 0:
            return _EMPTY
        i = self._path_index
        j = int(np.searchsorted(self._cum, self._cum[i] + length, side="right"))
        return path[i:max(j, i + 1)]

    def path_ahead(self) -> np.ndarray:
        return self._path_slice(PATH_LOCAL_AHEAD)

    def _record_trail(self, pose: Pose2D) -> None:
        if not self._trail or math.hypot(pose.x - self._trail[-1][0], pose.y - self._trail[-1][1]) >= 0.05:
            if self.recovery.active is not Recovery.BACKUP:
                self._trail.append((pose.x, pose.y))
