"""Safety supervisor: every trigger stops within one period; resume only when healthy again."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agv_runtime.config.sections.safety import SafetyConfig
from agv_runtime.control.safety import (
    Health,
    SafetyInputs,
    SafetyState,
    SafetySupervisor,
    StopReason,
    evaluate,
    nearest_obstacle_distance,
)
from agv_runtime.types import STOP, Scan, VelocityCommand

T = 0.08  # control period (s)
SCAN_PERIOD = 0.02  # 50 Hz LMS111
CFG = SafetyConfig(stop_distance=0.15, clear_hysteresis=0.05, stale_scan_periods=2.0,
                   odometry_timeout=0.2, overrun_streak_limit=3, resume_delay=0.5)
GO = VelocityCommand(0.4, 0.1)


def healthy(now: float, **changes) -> SafetyInputs:
    base = SafetyInputs(now=now, scan_stamp=now - 0.005, scan_period=SCAN_PERIOD, odometry_stamp=now - 0.01,
                        drive_fault=False, lidar_connected=True, overrun_streak=0, nearest_obstacle=2.0)
    return dataclasses.replace(base, **changes)


def driving_supervisor(t0: float = 0.0, cfg: SafetyConfig = CFG) -> tuple[SafetySupervisor, float]:
    """A supervisor that has passed its start-up resume delay and is driving at time t."""
    sup = SafetySupervisor(cfg)
    t = t0
    while not sup.step(healthy(t)).allowed:
        t += T
        assert t < 5.0
    return sup, t


def test_start_up_waits_resume_delay_then_drives():
    sup = SafetySupervisor(CFG)
    first = sup.step(healthy(0.0))
    assert first.health is Health.RECOVERING and not first.allowed
    assert first.limit(GO) == STOP
    assert first.resume_in == pytest.approx(0.5)
    t = 0.0
    while True:
        t += T
        d = sup.step(healthy(t))
        if d.allowed:
            break
    assert t >= CFG.resume_delay and t < CFG.resume_delay + T + 1e-9
    assert d.health is Health.OK and d.reasons == frozenset() and d.limit(GO) == GO


def test_no_scan_and_no_odometry_before_first_data():
    sup = SafetySupervisor(CFG)
    d = sup.step(healthy(0.0, scan_stamp=None, odometry_stamp=None))
    assert not d.allowed and d.health is Health.STOPPED
    assert d.reasons == {StopReason.NO_SCAN, StopReason.NO_ODOMETRY}


@pytest.mark.parametrize(
    "change, reason",
    [
        (dict(drive_fault=True), StopReason.DRIVE_FAULT),
        (dict(lidar_connected=False), StopReason.LIDAR_LINK_LOST),
        (dict(overrun_streak=3), StopReason.OVERRUN_STREAK),
        (dict(nearest_obstacle=0.10), StopReason.OBSTACLE),
        (dict(nearest_obstacle=-0.05), StopReason.OBSTACLE),
        (dict(nearest_obstacle=math.nan), StopReason.OBSTACLE),
        (dict(scan_stamp=math.nan), StopReason.STALE_SCAN),
    ],
)
def test_each_trigger_stops_in_the_tick_that_sees_it(change, reason):
    sup, t = driving_supervisor()
    t += T
    d = sup.step(healthy(t, **change))
    assert not d.allowed and d.health is Health.STOPPED
    assert d.reasons == {reason}
    if reason is StopReason.OBSTACLE:
        # Translation is held; turning in place sweeps no new floor for a round robot.
        assert d.turn_allowed and d.limit(GO) == VelocityCommand(0.0, GO.omega)
    else:
        assert not d.turn_allowed and d.limit(GO) == STOP


def test_obstacle_stop_holds_turning_too_when_configured_or_combined():
    cfg = dataclasses.replace(CFG, turn_when_blocked=False)
    sup, t = driving_supervisor(cfg=cfg)
    d = sup.step(healthy(t + T, nearest_obstacle=0.05))
    assert not d.turn_allowed and d.limit(GO) == STOP
    sup, t = driving_supervisor()
    d = sup.step(healthy(t + T, nearest_obstacle=0.05, drive_fault=True))
    assert not d.turn_allowed and d.limit(GO) == STOP


def test_stop_zone_ignores_returns_beside_and_behind():
    from agv_runtime.control.safety import stop_zone_gap

    # 0.32 m to the right, 1.0 m ahead, 0.31 m to the left, 0.3 m behind; disk 0.25, margin 0.05.
    scan = Scan(0.0, -math.pi / 2, math.pi / 2, np.array([0.32, 1.0, 0.31, 0.3]), np.ones(4, bool))
    assert stop_zone_gap(scan, 0.25, 0.05) == pytest.approx(1.0 - 0.30)
    close = Scan(0.0, -math.pi / 2, math.pi / 2, np.array([0.32, 0.4, 0.31, 0.1]), np.array([1, 1, 1, 0], bool))
    assert stop_zone_gap(close, 0.25, 0.05) == pytest.approx(0.10)


def test_overrun_streak_below_limit_keeps_driving():
    sup, t = driving_supervisor()
    assert sup.step(healthy(t + T, overrun_streak=2)).allowed


def test_stale_scan_stops_within_one_period_of_the_limit():
    """Scans stop at t_last; the limit is 2 scan periods; the first tick past it must stop."""
    sup, t = driving_supervisor()
    last_scan = t
    limit = last_scan + CFG.stale_scan_periods * SCAN_PERIOD
    stopped_at = None
    while stopped_at is None:
        t += T
        d = sup.step(healthy(t, scan_stamp=last_scan))
        if not d.allowed:
            stopped_at = t
            assert d.reasons == {StopReason.STALE_SCAN}
    assert limit < stopped_at <= limit + T


def test_stale_odometry_stops_within_one_period_of_the_timeout():
    sup, t = driving_supervisor()
    last_odom = t
    while True:
        t += T
        d = sup.step(healthy(t, odometry_stamp=last_odom))
        if not d.allowed:
            break
        assert t - last_odom <= CFG.odometry_timeout
    assert d.reasons == {StopReason.STALE_ODOMETRY}
    assert t - last_odom <= CFG.odometry_timeout + T


def test_scan_exactly_at_the_limit_is_still_fresh():
    # Binary-exact numbers, so the comparison is at the limit and not off by rounding.
    d, _ = evaluate(SafetyState(driving=True), healthy(1.0, scan_period=0.03125, scan_stamp=1.0 - 0.0625), CFG)
    assert d.allowed
    d, _ = evaluate(SafetyState(driving=True), healthy(1.0, scan_period=0.03125, scan_stamp=1.0 - 0.0626), CFG)
    assert d.reasons == {StopReason.STALE_SCAN}


def test_resume_needs_the_full_delay_of_continuous_health():
    sup, t = driving_supervisor()
    t += T
    assert not sup.step(healthy(t, drive_fault=True)).allowed
    cleared = t + T
    t = cleared
    d = sup.step(healthy(t))
    assert d.health is Health.RECOVERING and not d.allowed
    # A relapse during the wait restarts it.
    t += T
    assert not sup.step(healthy(t, lidar_connected=False)).allowed
    cleared = t + T
    t = cleared
    while not sup.step(healthy(t)).allowed:
        t += T
    assert t - cleared >= CFG.resume_delay - 1e-9
    assert t - cleared < CFG.resume_delay + T


def test_obstacle_hysteresis():
    sup, t = driving_supervisor()
    t += T
    assert not sup.step(healthy(t, nearest_obstacle=0.12)).allowed
    # Just beyond stop_distance but inside the hysteresis band: still an obstacle stop.
    t += T
    d = sup.step(healthy(t, nearest_obstacle=0.17))
    assert d.reasons == {StopReason.OBSTACLE}
    t += T
    d = sup.step(healthy(t, nearest_obstacle=0.21))
    assert d.health is Health.RECOVERING
    # Once released, a gap at 0.17 m is fine again (no latch).
    while not d.allowed:
        t += T
        d = sup.step(healthy(t, nearest_obstacle=0.17))
    assert d.allowed


def test_estop_latches_until_explicit_release():
    sup, t = driving_supervisor()
    t += T
    d = sup.step(healthy(t, estop=True))
    assert not d.allowed and d.health is Health.ESTOP and d.reasons == {StopReason.ESTOP} and d.estop_latched
    # Everything healthy for a long time: still stopped.
    for _ in range(30):
        t += T
        d = sup.step(healthy(t))
        assert not d.allowed and d.health is Health.ESTOP
    t += T
    d = sup.step(healthy(t, release=True))
    assert d.health is Health.RECOVERING and not d.estop_latched
    released = t
    while not d.allowed:
        t += T
        d = sup.step(healthy(t))
    assert t - released >= CFG.resume_delay - 1e-9


def test_estop_and_release_in_one_tick_stays_stopped():
    sup, t = driving_supervisor()
    d = sup.step(healthy(t + T, estop=True, release=True))
    assert d.health is Health.ESTOP


def test_release_with_a_fault_present_keeps_stopped_for_the_fault():
    sup, t = driving_supervisor()
    t += T
    sup.step(healthy(t, estop=True))
    t += T
    d = sup.step(healthy(t, release=True, drive_fault=True))
    assert d.health is Health.STOPPED and d.reasons == {StopReason.DRIVE_FAULT} and not d.estop_latched


def test_estop_reported_with_other_reasons():
    sup, t = driving_supervisor()
    d = sup.step(healthy(t + T, estop=True, drive_fault=True))
    assert d.health is Health.ESTOP and d.reasons == {StopReason.ESTOP, StopReason.DRIVE_FAULT}
    assert d.reason_names() == ["drive_fault", "estop"]


def test_evaluate_is_pure():
    state = SafetyState(driving=True, healthy_since=0.0)
    inputs = healthy(3.0, drive_fault=True)
    a = evaluate(state, inputs, CFG)
    b = evaluate(state, inputs, CFG)
    assert a == b
    assert state == SafetyState(driving=True, healthy_since=0.0)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.booleans(), st.booleans(), st.integers(0, 5), st.floats(-0.5, 3.0), st.booleans(), st.booleans(),
            st.floats(0.0, 0.3),
        ),
        min_size=1, max_size=40,
    )
)
def test_never_allowed_while_any_check_fails(seq):
    """Property: a tick with any failing input is never allowed, and allowed implies OK."""
    sup = SafetySupervisor(CFG)
    t = 0.0
    for fault, link, overruns, gap, estop, release, scan_age in seq:
        t += T
        inputs = healthy(t, drive_fault=fault, lidar_connected=link, overrun_streak=overruns,
                         nearest_obstacle=gap, estop=estop, release=release, scan_stamp=t - scan_age)
        d = sup.step(inputs)
        failing = (fault or not link or overruns >= 3 or gap < CFG.stop_distance
                   or scan_age > 2 * SCAN_PERIOD or estop)
        if failing:
            assert not d.allowed
        if d.allowed:
            assert d.health is Health.OK and not d.reasons and not d.estop_latched
        else:
            held = d.limit(GO)
            assert held.v == 0.0
            assert held.omega == (GO.omega if d.turn_allowed else 0.0)
            assert not d.turn_allowed or d.reasons == {StopReason.OBSTACLE}


def test_nearest_obstacle_distance_from_disk():
    ranges = np.array([3.0, 1.0, 0.60, 25.0, 0.01])
    scan = Scan.from_ranges(0.0, -0.5, 0.25, ranges, range_max=20.0, range_min=0.05)
    # 25 m and 0.01 m are no returns; the nearest valid is 0.60 m.
    assert nearest_obstacle_distance(scan, 0.25) == pytest.approx(0.35)
    inside = Scan.from_ranges(0.0, 0.0, 0.1, np.array([0.2, 5.0]))
    assert nearest_obstacle_distance(inside, 0.25) == pytest.approx(-0.05)


def test_nearest_obstacle_distance_without_returns_is_inf():
    scan = Scan.from_ranges(0.0, 0.0, 0.1, np.array([np.nan, 30.0, 0.0]))
    assert nearest_obstacle_distance(scan, 0.25) == math.inf
    empty = Scan.from_ranges(0.0, 0.0, 0.1, np.array([]))
    assert nearest_obstacle_distance(empty, 0.25) == math.inf
