"""Speed-dependent protective and warning fields (issue 12): geometry, range choice, the stop,
warning and approach laws in the supervisor, the planner API, config errors, and the one-period
reaction inside RuntimeCore."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agv_runtime.cli import main as cli_main
from agv_runtime.config import ConfigError, load_config
from agv_runtime.config.sections.safety import FieldsConfig, SafetyConfig
from agv_runtime.control.fields import Direction, FieldSet, stopping_distance
from agv_runtime.control.kinematics import odometry_velocity
from agv_runtime.control.polygons import ConvexPolygon, polygon_problem
from agv_runtime.control.safety import Health, SafetyInputs, SafetySupervisor, StopReason
from agv_runtime.localization.interface import WheelOdometry
from agv_runtime.types import STOP
from agv_runtime.types import VelocityCommand as V

REPO = Path(__file__).resolve().parents[1]
R = 0.25  # robot radius of config/sim.yaml (m)
T = 0.05
FWD, REV = Direction.FORWARD, Direction.REVERSE


def fieldset(**changes) -> FieldSet:
    return FieldSet(dataclasses.replace(FieldsConfig(), **changes), R, 0.5, hysteresis=0.05)


def wall(x0: float, x1: float, y: float, step: float = 0.01) -> np.ndarray:
    x = np.arange(x0, x1 + 1e-9, step)
    return np.stack([x, np.full_like(x, y)], axis=1)


def blob(x: float, y: float = 0.0, n: int = 5, spread: float = 0.01) -> np.ndarray:
    """``n`` returns of a small object centred at (x, y), spread along y (like adjacent beams)."""
    return np.stack([np.full(n, x), y + spread * (np.arange(n) - (n - 1) / 2)], axis=1)


# ----------------------------------------------------------------------------- geometry
def test_protective_and_warning_lengths_follow_the_formula_per_range():
    cfg = FieldsConfig()
    fs = fieldset()
    for k, (v, lat) in enumerate(zip(cfg.speed_ranges, cfg.lateral_margins)):
        d = v * v / (2.0 * cfg.brake_decel) + cfg.reaction_time * v + cfg.margin
        assert fs.stopping[k] == pytest.approx(d)
        assert stopping_distance(v, cfg.brake_decel, cfg.reaction_time, cfg.margin) == pytest.approx(d)
        prot = fs.protective_polygon(v, FWD)
        # The disk widened by the range's margin, swept d ahead: tip w + d on the axis, width w.
        w = R + lat
        assert prot[:, 0].max() == pytest.approx(w + d) and prot[:, 0].min() == pytest.approx(0.0)
        assert prot[:, 1].max() == pytest.approx(w) and prot[:, 1].min() == pytest.approx(-w)
        warn = fs.warning_polygon(v, FWD)
        assert warn[:, 0].max() == pytest.approx(w + d + cfg.warning_time * v)
        assert warn[:, 1].max() == pytest.approx(w)
        # The rear fields mirror the front ones.
        rear = fs.protective_polygon(v, REV)
        assert rear[:, 0].min() == pytest.approx(-(w + d)) and rear[:, 0].max() == pytest.approx(0.0)
    # Concrete figures (default sim robot): 0.07 m of stopping distance at 0.1 m/s, 0.25 m at 0.5 m/s.
    assert fs.stopping[0] == pytest.approx(0.005 + 0.015 + 0.05)
    assert fs.stopping[3] == pytest.approx(0.125 + 0.075 + 0.05)
    # A point on the axis just inside / just outside the 0.5 m/s field.
    tip = R + 0.05 + fs.stopping[3]
    assert fs.protective[FWD][3].count(blob(tip - 0.005, n=3, spread=0.001)) == 3
    assert fs.protective[FWD][3].count(blob(tip + 0.005, n=3, spread=0.001)) == 0


@pytest.mark.parametrize("config", ["sim.yaml", "robot.yaml"])
def test_a_passage_two_radius_plus_5cm_wide_leaves_the_creep_field_clear(config):
    cfg = load_config(REPO / "config" / config)
    fs = FieldSet.from_config(cfg)
    half = cfg.robot.radius + 0.05
    walls = np.vstack([wall(-3.0, 3.0, half), wall(-3.0, 3.0, -half)])
    creep = fs.bounds[0]
    for cmd in (V(creep, 0.0), V(-creep, 0.0), STOP):
        s = fs.evaluate(walls, V(abs(cmd.v), 0.0) if cmd.v > 0 else STOP, cmd)
        assert s.range_index == 0 and s.rear_range_index == 0
        assert s.protective_points == 0 and s.rear_protective_points == 0
        assert not s.protective_violated and not s.rear_violated and not s.warning_violated
        assert s.cap_forward >= creep and s.cap_reverse >= creep
    assert fs.max_field_speed(walls, FWD) >= creep and fs.max_field_speed(walls, REV) >= creep
    # The supervisor lets the robot creep through (and the fields are honest: 1 cm narrower and
    # they are violated).
    sup = driving(fs)
    d = sup.step(inputs(1.0, walls, V(creep, 0.0), V(creep, 0.0)))
    assert d.allowed and d.limit(V(creep, 0.0)) == V(creep, 0.0)
    tight = np.vstack([wall(-3.0, 3.0, cfg.robot.radius + 0.01), wall(-3.0, 3.0, -cfg.robot.radius - 0.01)])
    assert fs.evaluate(tight, STOP, V(creep, 0.0)).protective_violated


def test_explicit_polygons_from_config_replace_the_formula():
    n = len(FieldsConfig().speed_ranges)
    rect = [[[0.0, -0.3], [0.6 + 0.1 * k, -0.3], [0.6 + 0.1 * k, 0.3], [0.0, 0.3]] for k in range(n)]
    cw = [list(reversed(p)) for p in rect]  # clockwise is accepted (stored counter-clockwise)
    cfg = load_config(None, [f"safety.fields.protective_polygons={cw}"])
    fs = FieldSet.from_config(cfg)
    prot = fs.protective_polygon(0.5, FWD)
    assert prot[:, 0].max() == pytest.approx(0.9) and prot[:, 1].max() == pytest.approx(0.3)
    assert polygon_problem(prot) is None
    area2 = np.sum(prot[:, 0] * np.roll(prot[:, 1], -1) - np.roll(prot[:, 0], -1) * prot[:, 1])
    assert area2 > 0  # counter-clockwise
    # Inside the explicit rectangle but outside the formula's stadium (a corner), and back.
    corner = blob(0.85, 0.28, n=3, spread=0.005)
    assert fs.protective[FWD][3].count(corner) == 3
    assert fieldset().protective[FWD][3].count(corner) == 0
    # The rear field mirrors the explicit front one unless given; warning stays the formula's.
    assert fs.protective_polygon(0.5, REV)[:, 0].min() == pytest.approx(-0.9)
    assert fs.warning_polygon(0.5, FWD)[:, 0].max() == pytest.approx(fieldset().warning_polygon(0.5, FWD)[:, 0].max())
    rear = [[[0.0, -0.3], [-0.2, -0.3], [-0.2, 0.3], [0.0, 0.3]]] * n
    fs2 = FieldSet.from_config(load_config(None, [f"safety.fields.rear_protective_polygons={rear}"]))
    assert fs2.protective_polygon(0.1, REV)[:, 0].min() == pytest.approx(-0.2)


@pytest.mark.parametrize("key, value, message", [
    ("safety.fields.speed_ranges", "[0.1, 0.35, 0.2, 0.5, 0.75, 1.0, 1.5]", "must be strictly increasing"),
    ("safety.fields.speed_ranges", "[0.1, 0.1, 0.2, 0.5, 0.75, 1.0, 1.5]", "must be strictly increasing"),
    ("safety.fields.lateral_margins", "[0.02, 0.03]", "one value per speed range (7)"),
    ("safety.fields.protective_polygons[2]", None, "polygon not convex"),
    ("safety.fields.warning_polygons[0]", None, "polygon self-crossing"),
    ("safety.fields.rear_warning_polygons[1]", None, "needs at least 3 vertices"),
])
def test_bad_field_config_is_refused_with_one_line_naming_the_key(key, value, message, capsys):
    good = [[0.0, -0.3], [0.5, -0.3], [0.5, 0.3], [0.0, 0.3]]
    polys = [good] * 7
    if key.endswith("[2]"):
        polys = polys[:2] + [[[0.0, -0.3], [0.5, -0.3], [0.2, 0.0], [0.5, 0.3], [0.0, 0.3]]] + polys[3:]  # notch
    elif key.endswith("[0]"):
        polys = [[[0.0, -0.3], [0.5, 0.3], [0.5, -0.3], [0.0, 0.3]]] + polys[1:]  # bow tie
    elif key.endswith("[1]"):
        polys = polys[:1] + [[[0.0, 0.0], [0.5, 0.0]]] + polys[2:]
    setting = f"{key.split('[')[0]}={value if value is not None else polys}"
    with pytest.raises(ConfigError) as exc:
        load_config(None, [setting])
    text = str(exc.value)
    assert key in text and message in text and "\n" not in text
    # The CLI: one line on stderr, exit code 2, no traceback.
    capsys.readouterr()
    assert cli_main(["sim", "--fast", "--json", "--set", setting]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0] and "Traceback" not in err[0]


def test_the_last_range_must_reach_v_max():
    with pytest.raises(ConfigError, match=r"safety\.fields\.speed_ranges: the last range must reach robot\.v_max"):
        load_config(None, ["robot.v_max=2.0"])
    # Off, the ranges do not matter.
    load_config(None, ["robot.v_max=2.0", "safety.fields.enabled=false"])


def test_polygon_checks():
    assert polygon_problem([[0, 0], [1, 0], [1, 1], [0, 1]]) is None
    assert polygon_problem([[0, 0], [0, 1], [1, 1], [1, 0]]) is None  # clockwise
    assert "self-crossing" in polygon_problem([[0, 0], [1, 1], [1, 0], [0, 1]])
    assert "not convex" in polygon_problem([[0, 0], [2, 0], [1, 0.5], [2, 1], [0, 1]])
    assert "repeats" in polygon_problem([[0, 0], [1, 0], [1, 0], [0, 1]])
    assert "no area" in polygon_problem([[0, 0], [1, 0], [2, 0]])
    assert "self-crossing" in polygon_problem([[0, 0], [2, 0], [0.5, 1.5], [1, -1], [1.5, 1.5]])  # star
    sq = ConvexPolygon.from_vertices([[0, 0], [1, 0], [1, 1], [0, 1]])
    pts = np.array([[0.5, 0.5], [1.0, 0.5], [1.01, 0.5], [-0.5, 0.5], [0.5, 1.2]])
    assert sq.contains(pts).tolist() == [True, True, False, False, False]
    assert sq.count(pts) == 2
    longer = sq.shifted_edges(0.2)  # only the edge facing +x moves
    assert longer.contains(np.array([[1.15, 0.5], [1.15, 1.1], [-0.1, 0.5]])).tolist() == [True, False, False]


# ----------------------------------------------------------------------------- range selection
def test_range_is_chosen_by_the_larger_of_measured_and_commanded_speed():
    fs = fieldset()
    assert [fs.range_index(s) for s in (0.0, 0.1, 0.1001, 0.2, 0.5, 0.51, 1.5, 9.0)] == [0, 0, 1, 1, 3, 4, 6, 6]
    assert fs.range_index(-0.3) == 2
    assert fs.evaluate(None, V(0.4, 0.0), V(0.1, 0.0)).range_index == 3  # measured wins (braking)
    assert fs.evaluate(None, V(0.0, 0.0), V(0.3, 0.0)).range_index == 2  # commanded wins (starting)
    s = fs.evaluate(None, V(-0.15, 0.0), V(0.05, 0.0))  # still rolling back, commanded forward
    assert s.range_index == 0 and s.rear_range_index == 1
    # A box 0.42 m ahead is in the 0.35 m/s field only (tips 0.34, 0.38, 0.454 m): commanded 0.3
    # from standstill the warning law caps the command to creep first, so its field is used;
    # already doing 0.3 m/s, the 0.35 m/s field is, and it is violated.
    pts = blob(0.42)
    s = fs.evaluate(pts, STOP, V(0.3, 0.0))
    assert s.warning_cap_forward == 0.1 and s.range_index == 0 and not s.protective_violated
    s = fs.evaluate(pts, V(0.3, 0.0), V(0.3, 0.0))
    assert s.range_index == 2 and s.protective_violated


# ----------------------------------------------------------------------------- supervisor laws
def inputs(now: float, points, command: V, measured: V = STOP, **kw) -> SafetyInputs:
    base = SafetyInputs(now=now, scan_stamp=now - 0.005, scan_period=0.02, odometry_stamp=now - 0.01,
                        drive_fault=False, lidar_connected=True, overrun_streak=0, nearest_obstacle=math.inf,
                        points_xy=None if points is None else np.asarray(points, float), measured=measured,
                        command=command)
    return dataclasses.replace(base, **kw)


def driving(fs: FieldSet, cfg: SafetyConfig = SafetyConfig()) -> SafetySupervisor:
    sup = SafetySupervisor(cfg, fs)
    t = 0.0
    while not sup.step(inputs(t, None, STOP)).allowed:
        t += T
        assert t < 5.0
    return sup


def test_protective_violation_stops_forward_but_allows_turning_and_backing_off():
    fs = fieldset()
    sup = driving(fs)
    ahead = blob(R + 0.02 + 0.03)  # inside the creep field (0.07 m beyond the widened disk)
    d = sup.step(inputs(1.0, ahead, V(0.3, 0.5)))
    assert not d.allowed and d.health is Health.STOPPED and d.reasons == {StopReason.OBSTACLE}
    assert d.fields.protective_violated and d.fields.protective_points == 5 and d.cap_forward == 0.0
    assert d.limit(V(0.3, 0.5)) == V(0.0, 0.5)  # turn in place
    assert d.limit(V(-0.1, 0.2)) == V(-0.1, 0.2)  # the rear is clear: back off
    # Something behind too: backing off is held, turning still allowed.
    behind = blob(-(R + 0.04))
    d = sup.step(inputs(1.0 + T, np.vstack([ahead, behind]), V(-0.1, 0.2)))
    assert d.reasons == {StopReason.OBSTACLE} and d.fields.rear_violated
    assert d.limit(V(-0.1, 0.2)) == V(0.0, 0.2) and d.limit(V(0.3, 0.2)) == V(0.0, 0.2)


def test_rear_violation_holds_reverse_only_and_forward_stays_allowed():
    fs = fieldset()
    sup = driving(fs)
    behind = blob(-(R + 0.04))
    d = sup.step(inputs(1.0, behind, V(0.3, 0.0)))
    assert d.allowed and d.health is Health.OK and d.reasons == frozenset()
    assert d.fields.rear_violated and not d.fields.protective_violated and d.cap_reverse == 0.0
    assert d.limit(V(0.3, 0.0)) == V(0.3, 0.0)
    assert d.limit(V(-0.2, 0.4)) == V(0.0, 0.4)
    # Commanded backwards into it: the same tick holds it.
    d = sup.step(inputs(1.0 + T, behind, V(-0.2, 0.0), V(-0.05, 0.0)))
    assert d.allowed and d.limit(V(-0.2, 0.0)) == V(0.0, 0.0)


def test_protective_release_needs_the_hysteresis():
    fs = fieldset()
    sup = driving(fs)
    tip = R + 0.02 + fs.stopping[0]  # creep field tip on the axis
    t = 1.0
    assert not sup.step(inputs(t, blob(tip - 0.01), STOP)).allowed
    # Beyond the field but inside the hysteresis band: still stopped.
    t += T
    d = sup.step(inputs(t, blob(tip + 0.03), STOP))
    assert d.reasons == {StopReason.OBSTACLE} and d.fields.protective_points == 5
    # Beyond field + hysteresis: released, then the resume delay, then allowed.
    t += T
    d = sup.step(inputs(t, blob(tip + 0.06), STOP))
    assert d.reasons == frozenset() and d.health is Health.RECOVERING
    while not d.allowed:
        t += T
        d = sup.step(inputs(t, blob(tip + 0.03), STOP))  # no latch any more: 3 cm beyond is clear
    assert d.allowed and not d.fields.protective_violated


def test_warning_field_limits_speed_to_the_bound_below_the_first_violated_range():
    fs = fieldset()
    sup = driving(fs)
    cfg = FieldsConfig()
    # A box beyond every protective field up to 0.5 m/s, inside the 0.5 m/s warning field only.
    prot_tip = R + 0.05 + fs.stopping[3]
    warn_tip = prot_tip + cfg.warning_time * 0.5
    x = 0.5 * (prot_tip + warn_tip)
    warn = fs._warn_stack[FWD].counts(blob(x)).tolist()
    first = next(k for k, n in enumerate(warn) if n >= cfg.min_points)
    d = sup.step(inputs(1.0, blob(x), V(0.5, 0.3), V(0.5, 0.0)))
    assert d.allowed and d.fields.warning_cap_forward == cfg.speed_ranges[first - 1]
    assert d.limit(V(0.5, 0.3)) == V(cfg.speed_ranges[first - 1], 0.3)  # v capped, omega kept
    assert d.limit(V(0.1, 0.3)) == V(0.1, 0.3)  # slower is untouched
    # Closer: the cap steps down range by range; at the creep range's warning it stays at creep.
    caps = []
    for gap in (0.6, 0.4, 0.25, 0.12, 0.08):
        s = fs.evaluate(blob(R + gap), STOP, V(0.5, 0.0))
        caps.append(s.warning_cap_forward)
    assert caps == sorted(caps, reverse=True) and caps[-1] == cfg.speed_ranges[0]
    # Nothing ahead: no cap.
    assert fs.evaluate(blob(3.0), STOP, V(0.5, 0.0)).warning_cap_forward == math.inf


def approach_only(**kw) -> FieldSet:
    """Fields whose warning never acts, to see the approach law alone."""
    return fieldset(warning_time=0.0, **kw)


def test_approach_caps_v_so_the_arc_touches_nothing_before_time_before_collision():
    fs = approach_only()
    tbc = fs.time_before_collision
    # A box 0.45 m ahead of the footprint, straight on: 0.5 m/s would touch it in 0.9 s.
    gap = 0.45
    pts = blob(fs.footprint_radius + gap, n=7, spread=0.02)
    s = fs.evaluate(pts, STOP, V(0.5, 0.0))
    assert s.ttc == pytest.approx(1.0, abs=fs.time_step + 1e-9) and s.ttc <= tbc
    assert s.approach_cap < 0.5 and s.cap_forward == s.approach_cap
    assert s.approach_cap == pytest.approx(gap / tbc, abs=0.5 * fs.time_step * 0.5 / tbc + 0.02)
    # The capped command's arc is free for the whole horizon.
    assert fs.approach(pts, s.approach_cap, 0.0) == (math.inf, math.inf)
    # A curved command toward a box beside the straight path is capped; straight past it is not.
    side = blob(0.5, 0.45, n=7, spread=0.02)
    straight = fs.evaluate(side, STOP, V(0.5, 0.0))
    assert straight.approach_cap == math.inf and straight.ttc == math.inf
    turning = fs.evaluate(side, STOP, V(0.5, 1.2))
    assert turning.ttc < tbc and turning.approach_cap < 0.5
    assert fs.approach(side, turning.approach_cap, 1.2)[0] == math.inf
    # Backing away from a point already at the disk is not capped (the protective field decides).
    touching = blob(R + 0.01)
    assert fs.approach(touching, -0.2, 0.0) == (math.inf, math.inf)
    # 0 turns it off.
    assert approach_only(time_before_collision=0.0).evaluate(pts, STOP, V(0.5, 0.0)).approach_cap == math.inf


@settings(max_examples=60, deadline=None)
@given(st.floats(0.05, 1.5), st.floats(-0.8, 0.8), st.booleans(), st.floats(-1.0, 1.0))
def test_approach_cap_property(gap, y, reverse, omega):
    """Whatever the geometry: the capped command's arc holds no point within the horizon."""
    fs = approach_only()
    v = -0.5 if reverse else 0.5
    pts = blob(math.copysign(fs.footprint_radius + gap, v), y, n=5, spread=0.02)
    ttc, cap = fs.approach(pts, v, omega)
    if cap == math.inf:
        assert ttc == math.inf
        return
    assert ttc <= fs.time_before_collision and 0.0 <= cap < abs(v)
    if cap > 0.0:
        assert fs.approach(pts, math.copysign(cap, v), omega)[0] == math.inf


# ----------------------------------------------------------------------------- planner API
def test_max_field_speed_is_the_bound_below_the_first_violated_range():
    fs = fieldset()
    b = fs.bounds
    assert fs.max_field_speed(None, FWD) == b[-1]
    assert fs.max_field_speed(blob(R + 0.04), FWD) == 0.0  # inside the creep field
    assert fs.max_field_speed(blob(R + 0.04), REV) == b[-1]  # not behind
    # Just beyond range k's field: range k allowed, range k + 1 not (if that one reaches it).
    for k in range(len(b) - 1):
        tip = R + fs.lateral[k] + fs.stopping[k]
        pts = blob(tip + 0.005, n=3, spread=0.001)
        m = fs.max_field_speed(pts, FWD)
        assert m >= b[k]
        if fs.protective[FWD][k + 1].count(pts) >= fs.min_points:
            assert m == b[k]
    # Latched: the hysteresis-lengthened fields.
    tip0 = R + fs.lateral[0] + fs.stopping[0]
    assert fs.max_field_speed(blob(tip0 + 0.03), FWD) > 0.0
    assert fs.max_field_speed(blob(tip0 + 0.03), FWD, latched=True) == 0.0


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.floats(-2.5, 2.5), st.floats(-1.0, 1.0)), min_size=0, max_size=40),
       st.sampled_from([FWD, REV]))
def test_max_field_speed_is_monotone_and_agrees_with_the_fields(points, direction):
    fs = fieldset(min_points=1)
    pts = np.array(points, dtype=float).reshape(-1, 2)
    m = fs.max_field_speed(pts, direction)
    clear = [fs.protective[direction][k].count(pts) < fs.min_points for k in range(fs.ranges)]
    if m == 0.0:
        assert not clear[0]
    else:
        # Every speed up to the answer has a clear field, so the planner may use any of them...
        for s in np.linspace(0.0, m, 25):
            assert clear[fs.range_index(s)]
        # ...and the next range up (if any) is the violated one.
        if m < fs.bounds[-1]:
            assert not clear[fs.range_index(m) + 1]
    # Monotone in the points: more points never allow more speed.
    extra = np.array([[0.5, 0.0], [-0.5, 0.0]])
    assert fs.max_field_speed(np.vstack([pts, extra]), direction) <= m


# ----------------------------------------------------------------------------- supervisor compatibility
def test_fields_off_keeps_the_fixed_stop_zone():
    sup = SafetySupervisor(SafetyConfig())  # no FieldSet: the stop zone of nearest_obstacle
    t = 0.0
    while not sup.step(inputs(t, None, STOP)).allowed:
        t += T
    d = sup.step(dataclasses.replace(inputs(t + T, blob(R + 0.03), V(0.3, 0.1)), nearest_obstacle=0.1))
    assert d.reasons == {StopReason.OBSTACLE} and d.fields is None
    assert d.limit(V(-0.1, 0.1)) == V(0.0, 0.1)  # the old zone: no backing off, turning only
    d = sup.step(dataclasses.replace(inputs(t + 2 * T, blob(R + 0.03), V(0.3, 0.1)), nearest_obstacle=2.0))
    assert d.fields is None and d.cap_forward == math.inf  # points are ignored without fields


def test_other_rules_still_hold_with_fields():
    fs = fieldset()
    sup = driving(fs)
    d = sup.step(inputs(1.0, None, V(0.3, 0.0), drive_fault=True))
    assert d.reasons == {StopReason.DRIVE_FAULT} and d.limit(V(-0.1, 0.2)) == STOP
    d = sup.step(inputs(1.0 + T, blob(R + 0.03), V(0.3, 0.0), estop=True))
    assert d.health is Health.ESTOP and d.limit(V(-0.1, 0.2)) == STOP and not d.reverse_allowed


# ----------------------------------------------------------------------------- odometry speed
def test_measured_speed_from_consecutive_wheel_odometry():
    a = WheelOdometry(1.0, 2.0, 3.0)
    b = WheelOdometry(1.05, 2.0 + 0.020, 3.0 + 0.030)
    m = odometry_velocity(a, b, 0.40)
    assert m.v == pytest.approx(0.025 / 0.05) and m.omega == pytest.approx(0.010 / 0.40 / 0.05)
    assert odometry_velocity(None, b, 0.40) == STOP
    assert odometry_velocity(b, b, 0.40, last=m) == m  # no time passed: keep the last value


# ----------------------------------------------------------------------------- inside RuntimeCore
def closed_loop(extra=(), ticks=60):
    """The hall, a goal 12 m straight ahead in free space; yields (core, cfg, tick function)."""
    from agv_runtime.devtools.sim.raycast import LidarModel, simulate_scan
    from agv_runtime.devtools.sim.robot import DriveGeometry, RobotState, step_robot
    from agv_runtime.devtools.sim.world import World
    from agv_runtime.planning.map_io import load_map
    from agv_runtime.runtime.core import GoalRequest, RuntimeCore, TickInputs
    from agv_runtime.types import Pose2D

    cfg = load_config(REPO / "config" / "sim.yaml", ["mission.initial_pose=[2.0, 8.0, 0.0]", *extra])
    grid = load_map(REPO / "config" / "scenarios" / "maps" / "hall.yaml")
    core = RuntimeCore(cfg, grid)
    world = World(grid)
    geom = DriveGeometry(cfg.drives.wheel_radius, cfg.drives.track_width, cfg.drives.max_wheel_rad_s, 40.0)
    model = LidarModel.lms111(0.5, 50.0, 0.0)
    rng = np.random.default_rng(0)
    state = [RobotState(Pose2D(2.0, 8.0, 0.0))]
    period = cfg.control.period

    def tick(k, edit_scan=None):
        st_ = state[0]
        scan = simulate_scan(world, st_.pose, k * period, model, rng).scan
        if edit_scan is not None:
            scan = edit_scan(scan)
        odom = WheelOdometry(k * period, st_.left_pos_rad * geom.wheel_radius, st_.right_pos_rad * geom.wheel_radius)
        cmds = (GoalRequest(14.0, 8.0),) if k == 0 else ()
        out = core.tick(TickInputs(now=k * period, scan=scan, scan_seq=k, odometry=odom, odometry_seq=k, commands=cmds))
        if out.plan_job is not None:
            core.deliver_plan(core.compute_plan(out.plan_job))
        state[0], _ = step_robot(st_, out.wheels[0], out.wheels[1], period, geom, substeps=4)
        return out, odom

    return core, cfg, tick


def test_a_point_appearing_in_the_field_stops_the_wheels_in_the_same_tick():
    from agv_runtime.types import Scan

    # The planner's own clearance checks off, so it would drive on: the stop is the supervisor's.
    core, cfg, tick = closed_loop(["planner.local.clearance_limit=false", "planner.local.near_field=false"])
    assert core.fields is not None
    k = 0
    out, _ = tick(k)
    while not (out.safety.allowed and out.command.v > 0.25 and out.safety.fields.measured_v > 0.25):
        k += 1
        out, _ = tick(k)
        assert k < 200
    rng = out.safety.fields.range_index
    assert rng >= 2 and out.safety.fields.measured_v > 0.2  # the field of the speed driven

    def person_ahead(scan: Scan) -> Scan:
        r = scan.ranges.copy()
        ahead = np.abs(scan.angles) < 0.06
        r[ahead] = cfg.robot.radius + 0.10
        return Scan(scan.stamp, scan.angle_min, scan.angle_increment, r, scan.valid | ahead, scan.range_max,
                    scan.range_min)

    out, _ = tick(k + 1, person_ahead)
    assert out.planner_command.v > 0.0  # the planner alone would have driven into it
    assert out.safety.reasons == {StopReason.OBSTACLE} and out.command.v == 0.0
    assert out.wheels[0] == pytest.approx(-out.wheels[1])  # at most a turn in place
    assert out.safety.fields.protective_violated and out.safety.fields.protective_points >= 3


def test_core_measures_speed_from_wheel_odometry_and_picks_the_range_with_it():
    core, cfg, tick = closed_loop()
    prev = None
    for k in range(80):
        out, odom = tick(k)
        if prev is not None:
            dt = odom.stamp - prev.stamp
            v = 0.5 * ((odom.left_m - prev.left_m) + (odom.right_m - prev.right_m)) / dt
            w = ((odom.right_m - odom.left_m) - (prev.right_m - prev.left_m)) / cfg.drives.track_width / dt
            assert core.measured.v == pytest.approx(v, abs=1e-12) and core.measured.omega == pytest.approx(w, abs=1e-12)
            f = out.safety.fields
            assert f.measured_v == core.measured.v
            # The range of max(measured, the planner's command after the warning and approach caps).
            commanded = min(out.planner_command.v, f.warning_cap_forward, f.approach_cap)
            assert f.range_index == core.fields.range_index(max(f.measured_v, commanded, 0.0))
        prev = odom
    assert core.measured.v > 0.3  # it got going


def test_fields_disabled_runs_the_old_stop_zone_in_the_core():
    core, cfg, tick = closed_loop(["safety.fields.enabled=false"])
    assert core.fields is None
    for k in range(30):
        out, _ = tick(k)
        assert out.safety.fields is None and out.safety.cap_forward == math.inf
