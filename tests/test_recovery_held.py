"""The stall clocks of the recovery manager stand still while the wheels are held for a cause
outside the planner (drives not up, a stale sensor, the e-stop): standing then is no stall."""

from __future__ import annotations

from agv_runtime.config import load_config
from agv_runtime.planning.recovery import Recovery, RecoveryManager


def _manager() -> RecoveryManager:
    cfg = load_config(None, []).planner.recovery
    m = RecoveryManager(cfg)
    m.reset(0.0, 10.0)
    return m


def test_no_progress_while_held_is_no_stall_and_the_clock_runs_again_after():
    m = _manager()
    stall = m.cfg.stall_time
    dt = 0.08
    t = 0.0
    while t < 3.0 * stall:  # held three stall times long, no metre gained: no recovery
        t += dt
        step = m.step(t, 10.0, yielding=False, held=True)
        assert step.active is Recovery.NONE and not step.started and not step.failed
    # Released, still standing: a recovery once stall_time has passed without progress.
    released = t
    started = None
    while started is None and t < released + 2.0 * stall:
        t += dt
        step = m.step(t, 10.0, yielding=False)
        if step.started:
            started = t
    assert started is not None and started - released >= stall - dt - 1e-9


def test_the_same_standstill_unheld_starts_a_recovery_within_the_stall_time():
    m = _manager()
    stall = m.cfg.stall_time
    t, started = 0.0, None
    while started is None and t < 3.0 * stall:
        t += 0.08
        if m.step(t, 10.0, yielding=False).started:
            started = t
    assert started is not None and started <= stall + 0.08 + 1e-9


def test_a_running_behaviour_does_not_time_out_while_the_wheels_are_held():
    # A stall starts the sequence (first: replan around the blocked passage, then rotate).
    m = _manager()
    t = 0.0
    started = []
    while len(started) < 2 and t < 10.0 * m.cfg.stall_time:
        t += 0.08
        step = m.step(t, 10.0, yielding=False)
        if step.started:
            started.append(step.active)
    assert started[-1] is Recovery.ROTATE, started
    # Held for 40 s (the rotation's own time-out is 30 s) without turning: not over.
    begin = t
    while t < begin + 40.0:
        t += 0.08
        m.step(t, 10.0, yielding=False, held=True)
        assert not m.behaviour_done(t)
    # Released and still not turning, it times out 30 s after it began, held time not counted.
    released = t
    while not m.behaviour_done(t) and t < released + 60.0:
        t += 0.08
        m.step(t, 10.0, yielding=False)
    assert 30.0 - 0.2 <= t - released <= 30.0 + 0.2
