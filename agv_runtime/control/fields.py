"""Speed-dependent protective and warning fields (pure; robot frame, metres, seconds, REP-103).

After SICK's speed-switched field sets and Nav2's collision monitor. ``safety.fields.speed_ranges``
splits speed into ranges; range k covers speeds up to its bound ``v_k`` and has, per direction
(front for v >= 0, rear for v < 0), two convex fields sized for ``v_k``:

* **protective** (stop): the robot disk widened by the range's lateral margin ``l_k``
  (half-width ``w_k = robot.radius + l_k``) swept straight ahead over the stopping distance
  ``D_k = v_k^2 / (2 brake_decel) + reaction_time v_k + margin``, front half only (x >= 0): a
  stadium cap, ``w_k + D_k`` = ``robot.radius + l_k + D_k`` long on the axis;
* **warning** (slow down): the same, swept ``warning_time v_k`` further.

Explicit polygons per range may replace either (``*_polygons``); the rear fields are the front
ones mirrored (x -> -x) unless given. The active range of a direction is chosen by
``max(measured speed, commanded speed)`` in that direction, like a speed-switched field set.

:meth:`FieldSet.evaluate` is the supervisor's per-tick reading, in this order:

1. **warning** law: the cap in a direction is the bound of the highest range whose warning field,
   and every lower range's, holds fewer than ``min_points`` points (never below the first
   range's bound: the warning slows, the protective field stops); no cap when all are clear;
2. **approach** (Nav2's model, ω kept): the warning-capped command's arc (v, ω) is simulated in
   ``simulation_time_step`` steps over ``time_before_collision``; if the disk of
   ``robot.radius + lateral_margins[0]`` reaches ``min_points`` points (that it did not already
   touch) at step k, |v| is scaled to the last free time over ``time_before_collision`` (and the
   arc re-checked, a few rounds), so the robot stays that long away from contact along its arc;
3. **protective**: with the capped command, the active range's protective field per direction;
   ``min_points`` inside violates it. While latched (violated in the previous tick) its
   forward-facing edges move out by ``clear_hysteresis`` (a longer, not wider field).

All arrays are built once; :class:`FieldSet` is immutable and thread-safe to read.
"""

from __future__ import annotations

import bisect
import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
from numba import njit

from agv_runtime.config.loader import ConfigError
from agv_runtime.config.sections.safety import FieldsConfig
from agv_runtime.control.polygons import ConvexPolygon, PolygonStack, as_points
from agv_runtime.types import VelocityCommand

# Segments of the half-disk cap of a formula field (inscribed: at most 0.5 % of w_k short).
ARC_SEGMENTS = 16
# Refinement rounds of the approach cap with omega kept (the arc changes with v).
_APPROACH_ROUNDS = 4


class Direction(str, enum.Enum):
    """Which way the robot translates: FORWARD (v >= 0, front fields) or REVERSE (v < 0)."""

    FORWARD = "forward"
    REVERSE = "reverse"


@dataclass(frozen=True)
class FieldState:
    """The fields' reading of one tick (JSON-ready through ``to_jsonable``; ``inf`` = none).

    ``range_index`` / ``rear_range_index``: active range per direction; ``range_speed``: the
    front active range's bound (m/s). ``measured_v`` / ``measured_omega``: the body speed from
    wheel odometry the range choice used. ``*_points``: points inside the active field
    (protective ones lengthened while latched). ``warning_cap_*``: the warning law's |v| cap per
    direction; ``ttc``: time (s) until the commanded arc touches a point (``inf``: not within
    ``time_before_collision``); ``approach_cap``: the |v| cap from it; ``cap_forward`` /
    ``cap_reverse``: the combined |v| limit per direction, 0 where the protective field is violated.
    """

    range_index: int
    rear_range_index: int
    range_speed: float
    measured_v: float
    measured_omega: float
    protective_points: int
    rear_protective_points: int
    protective_violated: bool
    rear_violated: bool
    warning_points: int
    rear_warning_points: int
    warning_violated: bool
    rear_warning_violated: bool
    warning_cap_forward: float
    warning_cap_reverse: float
    ttc: float
    approach_cap: float
    cap_forward: float
    cap_reverse: float


def stopping_distance(speed: float, brake_decel: float, reaction_time: float, margin: float) -> float:
    """``v^2 / (2 a) + t_r v + margin`` (m) for speed ``v`` (m/s, sign ignored)."""
    v = abs(float(speed))
    return v * v / (2.0 * brake_decel) + reaction_time * v + margin


def swept_disk_front(half_width: float, travel: float, segments: int = ARC_SEGMENTS) -> np.ndarray:
    """Vertices (CCW, robot frame) of the front half (x >= 0) of a disk of radius ``half_width``
    swept from the origin ``travel`` m straight ahead: a rectangle and a half-disk cap."""
    w, c = float(half_width), max(float(travel), 0.0)
    a = np.linspace(-0.5 * math.pi, 0.5 * math.pi, segments + 1)
    cap = np.stack([c + w * np.cos(a), w * np.sin(a)], axis=1)
    cap[0] = (c, -w)
    cap[-1] = (c, w)  # exact ends, so the sides are straight at |y| = w
    if c <= 1e-9:
        return np.vstack([[[0.0, -w]], cap[1:-1], [[0.0, w]]])
    return np.vstack([[[0.0, -w]], cap, [[0.0, w]]])


class FieldSet:
    """The field sets of a robot: polygons per range and direction, their stacks, and the
    per-tick :meth:`evaluate`. Build with :meth:`from_config`."""

    def __init__(self, cfg: FieldsConfig, robot_radius: float, v_max: Optional[float] = None,
                 hysteresis: float = 0.0):
        bounds = tuple(float(b) for b in cfg.speed_ranges)
        if v_max is not None and bounds[-1] < v_max:
            raise ConfigError("safety.fields.speed_ranges",
                              f"the last range must reach robot.v_max ({v_max:g} m/s), got {bounds[-1]:g}")
        self.cfg = cfg
        self.radius = float(robot_radius)
        self.bounds = np.asarray(bounds, dtype=np.float64)
        self._bounds = bounds  # the same, for bisect (per tick, cheaper than numpy on scalars)
        self.lateral = np.asarray(cfg.lateral_margins, dtype=np.float64)
        self.min_points = int(cfg.min_points)
        self.hysteresis = float(hysteresis)
        self.footprint_radius = self.radius + float(self.lateral[0])
        k = len(bounds)
        travel = [stopping_distance(v, cfg.brake_decel, cfg.reaction_time, cfg.margin) for v in bounds]
        self.stopping = np.asarray(travel)

        def front(explicit: Any, extra: Sequence[float], key: str) -> list[ConvexPolygon]:
            if explicit is not None:
                return [_polygon(p, f"safety.fields.{key}[{i}]") for i, p in enumerate(explicit)]
            return [ConvexPolygon.from_vertices(swept_disk_front(self.radius + self.lateral[i], travel[i] + extra[i]))
                    for i in range(k)]

        def rear(explicit: Any, mirror_of: list[ConvexPolygon], key: str) -> list[ConvexPolygon]:
            if explicit is not None:
                return [_polygon(p, f"safety.fields.{key}[{i}]") for i, p in enumerate(explicit)]
            return [p.mirrored() for p in mirror_of]

        fwd, rev = Direction.FORWARD, Direction.REVERSE
        prot_f = front(cfg.protective_polygons, [0.0] * k, "protective_polygons")
        warn_f = front(cfg.warning_polygons, [cfg.warning_time * v for v in bounds], "warning_polygons")
        self.protective = {fwd: prot_f, rev: rear(cfg.rear_protective_polygons, prot_f, "rear_protective_polygons")}
        self.warning = {fwd: warn_f, rev: rear(cfg.rear_warning_polygons, warn_f, "rear_warning_polygons")}
        h = self.hysteresis
        self.protective_latched = {
            fwd: [p.shifted_edges(h) for p in self.protective[fwd]] if h > 0 else self.protective[fwd],
            rev: [p.shifted_edges(-h) for p in self.protective[rev]] if h > 0 else self.protective[rev],
        }
        self._warn_stack = {d: PolygonStack.of(self.warning[d]) for d in (fwd, rev)}
        self._prot_stack = {d: PolygonStack.of(self.protective[d]) for d in (fwd, rev)}
        self._prot_latched_stack = {d: PolygonStack.of(self.protective_latched[d]) for d in (fwd, rev)}
        self.time_before_collision = float(cfg.time_before_collision)
        self.time_step = float(cfg.simulation_time_step)
        steps = int(math.floor(self.time_before_collision / self.time_step + 1e-9))
        self._times = self.time_step * np.arange(1, steps + 1, dtype=np.float64)

    @classmethod
    def from_config(cls, cfg: Any) -> FieldSet:
        """From the root config: ``safety.fields``, ``robot.radius`` / ``v_max``, ``safety.clear_hysteresis``."""
        return cls(cfg.safety.fields, cfg.robot.radius, cfg.robot.v_max, cfg.safety.clear_hysteresis)

    # ------------------------------------------------------------------ geometry (planner API)
    @property
    def ranges(self) -> int:
        return int(self.bounds.size)

    def range_index(self, speed: float) -> int:
        """Index of the range covering ``|speed|`` (m/s): the first whose bound is >= it; the
        last range also covers anything above its bound."""
        return min(bisect.bisect_left(self._bounds, abs(float(speed))), len(self._bounds) - 1)

    def protective_polygon(self, speed: float, direction: Direction = Direction.FORWARD) -> np.ndarray:
        """Vertices (M, 2; CCW, robot frame, m) of the protective field used at ``speed`` (m/s)
        when driving in ``direction``."""
        return self.protective[Direction(direction)][self.range_index(speed)].vertices

    def warning_polygon(self, speed: float, direction: Direction = Direction.FORWARD) -> np.ndarray:
        """Vertices (M, 2; CCW, robot frame, m) of the warning field used at ``speed`` (m/s)."""
        return self.warning[Direction(direction)][self.range_index(speed)].vertices

    def max_field_speed(self, points_xy: np.ndarray, direction: Direction = Direction.FORWARD,
                        latched: bool = False) -> float:
        """The highest speed (m/s, >= 0) in ``direction`` whose protective field holds fewer than
        ``min_points`` of ``points_xy`` (N, 2; robot frame): the bound of the range below the
        first violated one, 0 when the first range is violated, the last bound when none is.
        Monotone: every lower speed is allowed too. ``latched``: test the fields lengthened by
        the release hysteresis (what the supervisor checks after a protective stop)."""
        d = Direction(direction)
        stack = (self._prot_latched_stack if latched else self._prot_stack)[d]
        j = self._first_violated(stack.counts(points_xy).tolist())
        if j < 0:
            return self._bounds[-1]
        return 0.0 if j == 0 else self._bounds[j - 1]

    def drawn(self, state: FieldState) -> tuple[tuple[str, np.ndarray, bool], ...]:
        """What to draw for a reading: (entity id, vertices (M, 2) in the robot frame, violated)
        for the active front and rear protective and warning fields (nominal size)."""
        fwd, rev = Direction.FORWARD, Direction.REVERSE
        kf, kr = state.range_index, state.rear_range_index
        return (("protective_field", self.protective[fwd][kf].vertices, state.protective_violated),
                ("warning_field", self.warning[fwd][kf].vertices, state.warning_violated),
                ("rear_protective_field", self.protective[rev][kr].vertices, state.rear_violated),
                ("rear_warning_field", self.warning[rev][kr].vertices, state.rear_warning_violated))

    # ------------------------------------------------------------------ the tick's reading
    def evaluate(self, points_xy: Optional[np.ndarray], measured: VelocityCommand, command: VelocityCommand,
                 front_latched: bool = False, rear_latched: bool = False) -> FieldState:
        """The fields' reading for obstacle points ``points_xy`` (N, 2; robot frame, m; None or
        empty: none), the measured body velocity and the command to be limited (see the module
        docstring for the order of the three laws)."""
        pts = as_points(points_xy)
        fwd, rev = Direction.FORWARD, Direction.REVERSE
        warn_f = self._warn_stack[fwd].counts(pts).tolist()
        warn_r = self._warn_stack[rev].counts(pts).tolist()
        cap_wf = self._warning_cap(warn_f)
        cap_wr = self._warning_cap(warn_r)
        v = float(command.v)
        v1 = min(v, cap_wf) if v > 0.0 else (max(v, -cap_wr) if v < 0.0 else 0.0)
        ttc, cap_a = self.approach(pts, v1, float(command.omega))
        v2 = min(v1, cap_a) if v1 > 0.0 else (max(v1, -cap_a) if v1 < 0.0 else 0.0)
        mv = float(measured.v)
        kf = self.range_index(max(mv, v2, 0.0))
        kr = self.range_index(max(-mv, -v2, 0.0))
        pf = (self.protective_latched if front_latched else self.protective)[fwd][kf]
        pr = (self.protective_latched if rear_latched else self.protective)[rev][kr]
        nf, nr = pf.count(pts), pr.count(pts)
        front_bad, rear_bad = nf >= self.min_points, nr >= self.min_points
        cap_f = 0.0 if front_bad else min(cap_wf, cap_a if v1 > 0.0 else math.inf)
        cap_r = 0.0 if rear_bad else min(cap_wr, cap_a if v1 < 0.0 else math.inf)
        return FieldState(
            range_index=kf, rear_range_index=kr, range_speed=self._bounds[kf],
            measured_v=mv, measured_omega=float(measured.omega),
            protective_points=nf, rear_protective_points=nr,
            protective_violated=front_bad, rear_violated=rear_bad,
            warning_points=int(warn_f[kf]), rear_warning_points=int(warn_r[kr]),
            warning_violated=bool(warn_f[kf] >= self.min_points), rear_warning_violated=bool(warn_r[kr] >= self.min_points),
            warning_cap_forward=cap_wf, warning_cap_reverse=cap_wr,
            ttc=ttc, approach_cap=cap_a, cap_forward=cap_f, cap_reverse=cap_r,
        )

    def _first_violated(self, counts: Sequence[int]) -> int:
        """Index of the first range whose count (a sequence) reaches min_points; -1: none."""
        for j, n in enumerate(counts):
            if n >= self.min_points:
                return j
        return -1

    def _warning_cap(self, counts: Sequence[int]) -> float:
        j = self._first_violated(counts)
        return math.inf if j < 0 else self._bounds[max(j - 1, 0)]

    def approach(self, points_xy: np.ndarray, v: float, omega: float) -> tuple[float, float]:
        """``(ttc, cap)`` for command (v m/s, omega rad/s): the time (s) at which the footprint
        disk on the command's arc first holds ``min_points`` points it did not hold at the
        start (``inf`` if not within ``time_before_collision``), and the |v| cap (m/s, ``inf`` =
        none) that keeps the arc of (cap, omega) free for that long. Points already inside
        the footprint are the protective field's concern, so backing away is never capped by them."""
        horizon = self.time_before_collision
        if horizon <= 0.0 or v == 0.0 or self._times.size == 0:
            return math.inf, math.inf
        pts = as_points(points_xy)
        r2 = self.footprint_radius ** 2
        if pts.shape[0] < self.min_points:
            return math.inf, math.inf
        k = self._first_hit(pts, v, omega, r2)
        if k == 0:
            return math.inf, math.inf
        ttc = k * self.time_step
        speed, sign = abs(v), 1.0 if v > 0.0 else -1.0
        for _ in range(_APPROACH_ROUNDS):
            # Known free arc length: (k - 1) steps; none known (k = 1): try half a step's length.
            free = (k - 1) * self.time_step * speed if k > 1 else 0.5 * self.time_step * speed
            speed = free / horizon
            if speed <= 1e-6:
                return ttc, 0.0
            k = self._first_hit(pts, sign * speed, omega, r2)
            if k == 0:
                return ttc, speed
        return ttc, 0.0

    def _first_hit(self, pts: np.ndarray, v: float, omega: float, r2: float) -> int:
        """1-based step of the first pose on the arc whose footprint holds min_points of those
        ``pts`` that are outside it at the start and within reach of the arc; 0: none."""
        t = self._times
        if abs(omega) < 1e-9:
            x, y = v * t, np.zeros_like(t)
        else:
            rho = v / omega
            x, y = rho * np.sin(omega * t), rho * (1.0 - np.cos(omega * t))
        reach = self.footprint_radius + abs(v) * float(t[-1])
        return int(_first_hit(pts, x, y, r2, reach * reach, self.min_points))


def _polygon(vertices: Any, key: str) -> ConvexPolygon:
    try:
        return ConvexPolygon.from_vertices(vertices)
    except ValueError as exc:
        raise ConfigError(key, f"polygon {exc}") from None


@njit("int64(float64[:, ::1], float64[::1], float64[::1], float64, float64, int64)", nogil=True, cache=True)
def _first_hit(pts: np.ndarray, xs: np.ndarray, ys: np.ndarray, r2: float, reach2: float,
               min_points: int) -> int:  # pragma: no cover - compiled
    steps = xs.shape[0]
    hits = np.zeros(steps, dtype=np.int64)
    for i in range(pts.shape[0]):
        px = pts[i, 0]
        py = pts[i, 1]
        d0 = px * px + py * py
        if d0 <= r2 or d0 > reach2:  # touching already (the protective field's case) or out of reach
            continue
        for k in range(steps):
            dx = px - xs[k]
            dy = py - ys[k]
            if dx * dx + dy * dy <= r2:
                hits[k] += 1
    for k in range(steps):
        if hits[k] >= min_points:
            return k + 1
    return 0
