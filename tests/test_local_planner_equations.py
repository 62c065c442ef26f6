"""The adaptive-window local planner, one test per equation group (paper §3), hand-computed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agv_runtime.config import load_config
from agv_runtime.planning.adaptive_window import AdaptiveWindowPlanner, subgoal_polar
from agv_runtime.planning.direction import (
    DIRECT,
    NO_REGION,
    OUTSIDE_FOV,
    REGIONS,
    TURN_HYSTERESIS,
    choose_direction,
    widest_opening,
)
from agv_runtime.planning.velocity import goal_braking_speed, limit_acceleration, paper_velocity
from agv_runtime.planning.window import (
    build_window,
    clip_to_window,
    effective_ranges,
    next_window,
    psi_measure,
    travelable_runs,
    widen_obstacles,
    window_bounds,
    window_change,
)
from agv_runtime.types import Scan, VelocityCommand

DEG = math.pi / 180.0


def test_window_clipping_and_invalid_beams():
    assert clip_to_window(np.array([1.0, 5.0, 3.0, 0.5, 2.0]), 2.0).tolist() == [1.0, 2.0, 2.0, 0.5, 2.0]
    ranges = np.array([1.0, 0.02, 4.0, 3.0])
    valid = np.array([True, True, False, True])
    # [decision] invalid or below range_min -> d_max (free) by default, range_min if configured.
    assert effective_ranges(ranges, valid, 0.05, 20.0).tolist() == [1.0, 20.0, 20.0, 3.0]
    assert effective_ranges(ranges, valid, 0.05, 20.0, "obstacle").tolist() == [1.0, 0.05, 0.05, 3.0]


def test_edge_widening_by_atan_r_rob_over_dw():
    inc = 1.0 * DEG
    dw = np.full(101, 3.0)
    dw[50] = 1.0  # a lone obstacle beam, free on both sides
    out = widen_obstacles(dw, 3.0, 0.25, inc)
    # atan(0.25 / 1.0) = 14.036 deg -> 14 beams each side.
    assert math.isclose(math.degrees(math.atan(0.25)), 14.036, abs_tol=1e-3)
    assert np.all(out[36:65] == 1.0)
    assert out[35] == 3.0 and out[65] == 3.0
    assert np.all(out[:36] == 3.0) and np.all(out[65:] == 3.0)
    # At 0.5 deg per beam the same obstacle covers floor(14.036 / 0.5) = 28 beams a side.
    out_half = widen_obstacles(np.where(np.arange(201) == 100, 1.0, 3.0), 3.0, 0.25, 0.5 * DEG)
    assert np.flatnonzero(out_half < 3.0).tolist() == list(range(72, 129))
    # Interior obstacle beams (no free neighbour) do not widen: a wall 40..60 at 2.0 m widens
    # only from its two ends, by atan(0.25 / 2) = 7.125 deg -> 7 beams.
    wall = np.full(101, 3.0)
    wall[40:61] = 2.0
    out_wall = widen_obstacles(wall, 3.0, 0.25, inc)
    assert np.flatnonzero(out_wall < 3.0).tolist() == list(range(33, 68))


def test_edge_widening_never_increases_a_distance():
    inc = 1.0 * DEG
    dw = np.full(101, 3.0)
    dw[40:46] = 2.0  # a far run whose up-edge (45) widens over beams 45..52
    dw[48] = 0.4  # a near obstacle inside that interval
    out = widen_obstacles(dw, 3.0, 0.25, inc)
    # atan(0.25 / 0.4) = 32.005 deg -> 32 beams: 16..80 hold 0.4; the far edge must not raise 48.
    assert out[48] == 0.4
    assert np.all(out[16:81] == 0.4)
    assert np.all(out[:16] == 3.0) and np.all(out[81:] == 3.0)
    rng = np.random.default_rng(7)
    for _ in range(50):
        d = np.minimum(rng.uniform(0.1, 6.0, 541), 3.0)
        w = widen_obstacles(d, 3.0, 0.3, 0.5 * DEG)
        assert np.all(w <= d)


def test_region_splitting():
    free = np.array([True, True, False, True, False, False, True, True, True])
    starts, ends = travelable_runs(free)
    assert starts.tolist() == [0, 3, 6] and ends.tolist() == [1, 3, 8]
    starts, ends = travelable_runs(np.zeros(5, bool))
    assert starts.size == 0 and ends.size == 0
    view = build_window(np.array([5.0, 5.0, 1.0, 5.0, 5.0, 5.0]), 3.0, 0.0, 1.0 * DEG)
    assert view.free.tolist() == [True, True, False, True, True, True]
    assert view.starts.tolist() == [0, 3] and view.ends.tolist() == [1, 5]


def _two_region_view():
    """181 beams -90..90 deg, free runs 20..60 (-70..-30 deg) and 120..170 (30..80 deg)."""
    angles = (-90.0 + np.arange(181)) * DEG
    ranges = np.full(181, 1.0)
    ranges[20:61] = 10.0
    ranges[120:171] = 10.0
    view = build_window(ranges, 3.0, 0.0, 1.0 * DEG)
    return view, angles


def test_eq12_to_15_choices():
    view, angles = _two_region_view()
    amin = angles[0]
    # Subgoal at +10 deg (beam 100), 5 m away (outside the window).
    c = choose_direction(view, angles, amin, DEG, 5.0, 10 * DEG, 0.6, 0.1, 0.3, 0.25)
    assert c.kind == REGIONS and c.beam_t == 100 and c.region == 1
    assert c.phi_gt == pytest.approx(30 * DEG)  # eq. 12: run 2's edge (20 beams) beats run 1's (40)
    assert c.phi_saf == pytest.approx(55 * DEG)  # eq. 13: middle of 120..170 = 145
    assert c.phi_smo == pytest.approx(30 * DEG)  # eq. 14: beam of the run nearest the heading
    assert c.phi_star == pytest.approx((0.6 * 30 + 0.1 * 55 + 0.3 * 30) * DEG)  # 32.5 deg
    assert not c.subgoal_in_region
    c2 = choose_direction(view, angles, amin, DEG, 5.0, 10 * DEG, 0.5, 0.3, 0.2, 0.25)
    assert c2.phi_star == pytest.approx((0.5 * 30 + 0.3 * 55 + 0.2 * 30) * DEG)  # 37.5 deg
    # Subgoal inside a run (60 deg, beam 150): Phi*_Gt is its own beam.
    c3 = choose_direction(view, angles, amin, DEG, 5.0, 60 * DEG, 0.6, 0.1, 0.3, 0.25)
    assert c3.phi_gt == pytest.approx(60 * DEG)
    assert c3.phi_star == pytest.approx((0.6 * 60 + 0.1 * 55 + 0.3 * 30) * DEG)  # 50.5 deg
    # Same bearing, 3.5 m away (beyond r_win = 3): not direct and G_t is not inside Psi(Phi*).
    c4 = choose_direction(view, angles, amin, DEG, 3.5, 60 * DEG, 0.6, 0.1, 0.3, 0.25)
    assert c4.kind == REGIONS and not c4.subgoal_in_region
    # Right-hand run chosen when it is the nearer one: subgoal at -20 deg (beam 70).
    c5 = choose_direction(view, angles, amin, DEG, 5.0, -20 * DEG, 0.6, 0.1, 0.3, 0.25)
    assert c5.region == 0 and c5.phi_gt == pytest.approx(-30 * DEG)
    assert c5.phi_saf == pytest.approx(-50 * DEG) and c5.phi_smo == pytest.approx(-30 * DEG)
    # A tie (the heading, beam 90, is 30 beams from both runs) goes to the lower-angle run.
    c6 = choose_direction(view, angles, amin, DEG, 5.0, 0.0, 1.0, 0.0, 0.0, 0.25)
    assert c6.phi_star == pytest.approx(-30 * DEG)


def test_direct_to_subgoal_case():
    angles = (-90.0 + np.arange(181)) * DEG
    ranges = np.full(181, 10.0)
    ranges[100] = 2.5  # obstacle on the subgoal's beam (10 deg), beyond the subgoal
    view = build_window(ranges, 3.0, 0.0, DEG)
    c = choose_direction(view, angles, angles[0], DEG, 2.0, 10.2 * DEG, 0.6, 0.1, 0.3, 0.25)
    assert c.kind == DIRECT and c.phi_star == pytest.approx(10 * DEG) and c.subgoal_in_region
    # The obstacle is in front of the subgoal: not in plain sight -> eq. 12-15.
    ranges[100] = 1.5
    view = build_window(ranges, 3.0, 0.0, DEG)
    c = choose_direction(view, angles, angles[0], DEG, 2.0, 10 * DEG, 0.6, 0.1, 0.3, 0.25)
    assert c.kind == REGIONS
    # Free beam but the subgoal is outside the window: not direct.
    view = build_window(np.full(181, 10.0), 3.0, 0.0, DEG)
    c = choose_direction(view, angles, angles[0], DEG, 3.2, 10 * DEG, 0.6, 0.1, 0.3, 0.25)
    assert c.kind == REGIONS and c.phi_gt == pytest.approx(10 * DEG)


def test_open_cases_no_region_and_outside_fov():
    angles = (-90.0 + np.arange(181)) * DEG
    ranges = np.full(181, 1.0)
    ranges[100:111] = 2.0  # the deepest opening (10..20 deg), still inside the 3 m window
    view = build_window(ranges, 3.0, 0.25, DEG)
    assert view.region_count == 0
    c = choose_direction(view, angles, angles[0], DEG, 5.0, -40 * DEG, 0.6, 0.1, 0.3, 0.25)
    assert c.kind == NO_REGION and c.turn_in_place and c.phi_star == pytest.approx(15 * DEG)
    assert widest_opening(view.dw, 0.25) == 105
    # Nothing open (everything nearer than r_rob): turn toward the subgoal.
    view = build_window(np.full(181, 0.2), 3.0, 0.25, DEG)
    c = choose_direction(view, angles, angles[0], DEG, 5.0, -40 * DEG, 0.6, 0.1, 0.3, 0.25)
    assert c.kind == NO_REGION and c.phi_star == pytest.approx(-40 * DEG)
    # Subgoal behind a 180 deg scanner: turn in place toward it.
    view = build_window(np.full(181, 10.0), 3.0, 0.25, DEG)
    c = choose_direction(view, angles, angles[0], DEG, 5.0, 135 * DEG, 0.6, 0.1, 0.3, 0.25)
    assert c.kind == OUTSIDE_FOV and c.turn_in_place and c.phi_star == pytest.approx(135 * DEG)
    cmd = paper_velocity(c.phi_star, 3.0, 5.0, False, 1.0, 1.0, 0.05, 0.5, 0.8, c.turn_in_place)
    assert cmd == VelocityCommand(0.0, 0.8)
    # Half a beam past the last beam is still in view.
    c = choose_direction(view, angles, angles[0], DEG, 5.0, 90.4 * DEG, 0.6, 0.1, 0.3, 0.25)
    assert c.kind == REGIONS


def test_a_turn_toward_a_subgoal_out_of_view_goes_on_until_it_is_well_inside():
    # At the edge of the view eq. 12-15 may steer back out; a turn that has begun holds on.
    angles = (-90.0 + np.arange(181)) * DEG
    view = build_window(np.full(181, 10.0), 3.0, 0.25, DEG)
    edge = 90.0 - TURN_HYSTERESIS / DEG  # ~70 deg

    def kind(bearing_deg: float, turning: bool) -> str:
        return choose_direction(view, angles, angles[0], DEG, 5.0, bearing_deg * DEG, 0.6, 0.1, 0.3, 0.25,
                                turning).kind

    for sign in (1.0, -1.0):
        assert kind(sign * 85.0, turning=False) == REGIONS  # in view: eq. 12-15 as before
        assert kind(sign * 85.0, turning=True) == OUTSIDE_FOV  # in view, but not yet by the margin
        assert kind(sign * (edge + 1.0), turning=True) == OUTSIDE_FOV
        assert kind(sign * (edge - 1.0), turning=True) == REGIONS
        assert kind(sign * 120.0, turning=False) == OUTSIDE_FOV


def test_eq16_17_with_every_limit():
    T, vmax, wmax = 0.05, 0.5, 0.8
    base = paper_velocity(0.3, 0.4, 5.0, False, 1.0, 1.0, T, vmax, wmax)
    assert base.v == pytest.approx(0.4 * math.cos(0.3))  # 0.38213
    assert base.omega == pytest.approx(0.3)
    assert paper_velocity(2.0, 0.4, 5.0, False, 1.0, 1.0, T, vmax, wmax).v == 0.0  # cos < 0 -> 0
    assert paper_velocity(0.3, 0.4, 5.0, False, 2.0, 1.0, T, vmax, wmax).v == pytest.approx(0.5)  # k_v, v_max
    # v <= |RG_t| / T only when G_t lies in Psi(Phi*).
    assert paper_velocity(0.3, 0.4, 0.01, True, 1.0, 1.0, T, vmax, wmax).v == pytest.approx(0.2)
    assert paper_velocity(0.3, 0.4, 0.01, False, 1.0, 1.0, T, vmax, wmax).v == pytest.approx(0.38213, abs=1e-5)
    assert paper_velocity(0.3, 3.0, 5.0, False, 1.0, 1.0, T, vmax, wmax).v == vmax  # v_max
    assert paper_velocity(1.2, 3.0, 5.0, False, 1.0, 1.0, T, vmax, wmax).omega == wmax  # omega_max
    assert paper_velocity(-1.2, 3.0, 5.0, False, 1.0, 1.0, T, vmax, wmax).omega == -wmax
    # |omega| <= |Phi*| / T: k_omega = 100 would give 1.0 rad/s for 0.01 rad; the cap is 0.2.
    assert paper_velocity(0.01, 3.0, 5.0, False, 1.0, 100.0, T, vmax, wmax).omega == pytest.approx(0.2)
    assert paper_velocity(-0.01, 3.0, 5.0, False, 1.0, 100.0, T, vmax, wmax).omega == pytest.approx(-0.2)
    # Acceleration limits (beyond the paper): 1 m/s^2 and 2 rad/s^2 over 50 ms.
    up = limit_acceleration(VelocityCommand(0.5, 0.8), VelocityCommand(0.0, 0.0), 1.0, 2.0, T)
    assert up.v == pytest.approx(0.05) and up.omega == pytest.approx(0.1)
    down = limit_acceleration(VelocityCommand(0.0, -0.8), VelocityCommand(0.5, 0.0), 1.0, 2.0, T)
    assert down.v == pytest.approx(0.45) and down.omega == pytest.approx(-0.1)
    same = limit_acceleration(VelocityCommand(0.31, 0.02), VelocityCommand(0.3, 0.0), 1.0, 2.0, T)
    assert same == VelocityCommand(0.31, 0.02)
    # Goal braking: sqrt(a (d - tol)), i.e. braking at a / 2.
    assert goal_braking_speed(0.7, 0.2, 1.0) == pytest.approx(math.sqrt(0.5))
    assert goal_braking_speed(0.45, 0.2, 2.0) == pytest.approx(math.sqrt(0.5))
    assert goal_braking_speed(0.1, 0.2, 1.0) == 0.0


def test_eq18_psi_measure():
    angles = np.array([-math.pi, -math.pi / 3, 0.0, math.pi / 4, math.pi / 2, 2.0])
    free = np.ones(6, bool)
    # cos(min(|Phi|, 90 deg)): 0 + 0.5 + 1 + 0.70711 + 0 + 0, times k_Psi = 2.
    assert psi_measure(angles, free, 2.0) == pytest.approx(2 * (0.5 + 1 + math.sqrt(0.5)))
    free[2] = False
    assert psi_measure(angles, free, 2.0) == pytest.approx(2 * (0.5 + math.sqrt(0.5)))
    # With k_Psi = the beam step, a fully open front half-plane measures ~2 (the integral of cos).
    a = (-90 + 0.5 * np.arange(361)) * DEG
    assert psi_measure(a, np.ones(361, bool), 0.5 * DEG) == pytest.approx(2.0, abs=1e-3)


def test_eq21_23_line_through_psi1_drmin_and_psi2_drmax():
    p1, p2, dmin, dmax = 0.5, 1.2, -0.1, 0.05
    assert window_change(p1, p1, p2, dmin, dmax) == pytest.approx(dmin)
    assert window_change(p2, p1, p2, dmin, dmax) == pytest.approx(dmax)
    assert window_change(0.85, p1, p2, dmin, dmax) == pytest.approx(-0.025)  # the midpoint
    assert window_change(0.1, p1, p2, dmin, dmax) == dmin  # eq. 21
    assert window_change(5.0, p1, p2, dmin, dmax) == dmax  # eq. 23
    # Linear in between: equal steps in |Psi| give equal steps in dr; zero at 1.2 - 0.05*0.7/0.15.
    xs = np.linspace(p1, p2, 8)
    ys = np.array([window_change(x, p1, p2, dmin, dmax) for x in xs])
    assert np.allclose(np.diff(ys), np.diff(ys)[0])
    assert window_change(1.2 - 0.05 * 0.7 / 0.15, p1, p2, dmin, dmax) == pytest.approx(0.0, abs=1e-12)


def test_eq19_20_window_bounds():
    assert window_bounds(1.0, 7.0, 0.25, 20.0) == (1.0, 7.0)
    lo, hi = window_bounds(0.1, 30.0, 0.25, 8.0)
    assert 0.25 < lo < 0.2500001 and 7.9999999 < hi < 8.0  # strictly inside (r_rob, d_max)
    assert next_window(6.98, 0.05, 1.0, 7.0) == 7.0
    assert next_window(1.05, -0.1, 1.0, 7.0) == 1.0
    assert next_window(3.0, 0.05, 1.0, 7.0) == pytest.approx(3.05)
    # Through the planner: open space grows the window to r_win_max, a tight box shrinks it to
    # r_win_min, never beyond, and a short-range scanner caps it below its d_max.
    cfg = load_config(None)
    lp = AdaptiveWindowPlanner(cfg.planner.local, cfg.robot, cfg.control.period)
    inc = 0.5 * DEG
    open_scan = Scan.from_ranges(0.0, -135 * DEG, inc, np.full(541, 30.0), range_max=20.0)
    box_scan = Scan.from_ranges(0.0, -135 * DEG, inc, np.full(541, 0.6), range_max=20.0)
    short = Scan.from_ranges(0.0, -135 * DEG, inc, np.full(541, 30.0), range_max=4.0)
    for scan, expect in ((open_scan, 7.0), (box_scan, 1.0), (short, 4.0)):
        r = cfg.planner.local.r_win_init
        seen = []
        for _ in range(200):
            view = lp.window(scan, r)
            r = lp.decide(view, scan, 10.0, 0.0, False).r_win_next
            seen.append(r)
        assert max(seen) <= max(expect, 3.0) and min(seen) >= min(expect, 3.0)
        if scan is short:
            assert 3.99 < r < 4.0
        else:
            assert r == expect


def test_subgoal_polar_eq9_11():
    d, a = subgoal_polar(1.0, 1.0, 0.0, 0.0, 1.0)  # straight behind
    assert d == pytest.approx(1.0) and a == pytest.approx(math.pi)
    d, a = subgoal_polar(0.0, 0.0, math.pi / 2, 1.0, 1.0)
    assert d == pytest.approx(math.sqrt(2)) and a == pytest.approx(-math.pi / 4)
    _, a = subgoal_polar(0.0, 0.0, 3.0, -1.0, -0.1)
    assert -math.pi < a <= math.pi and a == pytest.approx(math.atan2(-0.1, -1.0) - 3.0 + 2 * math.pi)


def test_disk_exact_clearance_checks_beyond_the_paper():
    from agv_runtime.planning.clearance import clearance_speed, corridor_free_distance, near_field_blocked

    # A return 0.3 m away at beam 100 (1 deg beams): a 0.25 m disk cannot drive within
    # asin(0.25 / 0.3) = 56.44 deg of it -> beams 44..156; the paper's atan gives only 39.8 deg.
    ranges = np.full(201, 30.0)
    ranges[100] = 0.3
    blocked = near_field_blocked(ranges, ranges < 20.0, DEG, 0.25, 1.0)
    assert np.flatnonzero(blocked).tolist() == list(range(44, 157))
    # Beyond near_range nothing is blocked; nearer than the radius blocks +-90 deg.
    assert not near_field_blocked(ranges, ranges < 20.0, DEG, 0.25, 0.29).any()
    ranges[100] = 0.2
    assert np.flatnonzero(near_field_blocked(ranges, ranges < 20.0, DEG, 0.25, 1.0)).tolist() == list(range(10, 191))
    # Straight-ahead free distance of a 0.25 m disk: point (1.0, 0.1) -> 1 - sqrt(0.0625 - 0.01).
    f = corridor_free_distance(np.array([1.0, 0.5, -1.0]), np.array([0.1, 0.3, 0.0]), 0.25)
    assert f == pytest.approx(1.0 - math.sqrt(0.0525))
    assert corridor_free_distance(np.array([0.5]), np.array([0.3]), 0.25) == math.inf
    assert corridor_free_distance(np.array([0.1]), np.array([0.0]), 0.25) == 0.0
    assert clearance_speed(0.2, 1.0, 1.0) == pytest.approx(0.2)  # k_v f
    assert clearance_speed(0.02, 10.0, 1.0) == pytest.approx(math.sqrt(0.04))  # sqrt(2 a f)
    assert clearance_speed(math.inf, 1.0, 1.0) == math.inf


def test_clearance_margins_derive_from_the_safety_stop_zone():
    from agv_runtime.control.safety import stop_zone_gap
    from agv_runtime.planning.clearance import clearance_margins, clearance_speed

    m = clearance_margins(0.25, 0.05, 0.05, 0.15)
    assert m.radius == pytest.approx(0.35) and m.standoff == pytest.approx(0.20)
    old = clearance_margins(0.25, 0.05, 0.05, 0.15, respect_stop_zone=False)
    assert old.radius == pytest.approx(0.30) and old.standoff == 0.0
    # The stand-off comes off the free distance: at rest there, then eq. 16's law beyond it.
    assert clearance_speed(0.2, 1.0, 1.0, standoff=0.2) == 0.0
    assert clearance_speed(0.5, 1.0, 1.0, standoff=0.2) == pytest.approx(0.3)

    # Through the planner: a wall straight ahead, the subgoal just before it (eq. 16 on the
    # heading; near_field off so that only the clearance limit acts). v > 0 exactly while the
    # planner's wider disk has more than the stand-off of free travel, which leaves the safety
    # supervisor's zone gap above stop_distance + safety_margin; the zone follows safety.*.
    inc = 0.5 * DEG
    angles = -135 * DEG + inc * np.arange(541)

    def wall_scan(x_wall):
        c = np.cos(angles)
        r = np.full(angles.shape, 30.0)
        r[c > 1e-6] = np.minimum(x_wall / c[c > 1e-6], 30.0)
        return Scan.from_ranges(0.0, -135 * DEG, inc, r, range_max=20.0)

    for overrides in ([], ["safety.lateral_margin=0.1", "safety.stop_distance=0.3"]):
        cfg = load_config(None, ["planner.local.near_field=false", *overrides])
        lp = AdaptiveWindowPlanner(cfg.planner.local, cfg.robot, cfg.control.period, cfg.safety)
        zone, margin = cfg.safety, cfg.planner.local.safety_margin
        assert lp.clearance_radius == pytest.approx(cfg.robot.radius + zone.lateral_margin + margin)
        assert lp.margins.standoff == pytest.approx(zone.stop_distance + margin)
        moving = 0
        for x_wall in np.arange(0.305, 1.5, 0.01):  # (off the exact boundary)
            scan = wall_scan(float(x_wall))
            dec = lp.decide(lp.window(scan, 3.0), scan, 0.95 * float(x_wall), 0.0, False)
            assert dec.choice.kind == DIRECT
            v = dec.command.v
            assert (v > 0.0) == (x_wall - lp.clearance_radius > lp.margins.standoff), (overrides, x_wall, v)
            if v > 0.0:
                moving += 1
                assert stop_zone_gap(scan, cfg.robot.radius, zone.lateral_margin) > zone.stop_distance + margin
        assert moving > 40
    # Without respect_stop_zone the old behaviour: the planner drives on into the zone.
    cfg = load_config(None, ["planner.local.near_field=false", "planner.local.respect_stop_zone=false"])
    lp = AdaptiveWindowPlanner(cfg.planner.local, cfg.robot, cfg.control.period, cfg.safety)
    scan = wall_scan(0.40)
    assert stop_zone_gap(scan, cfg.robot.radius, cfg.safety.lateral_margin) < cfg.safety.stop_distance
    assert lp.decide(lp.window(scan, 3.0), scan, 0.38, 0.0, False).command.v > 0.0
