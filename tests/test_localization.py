"""Localization: likelihood field, correlative matcher, odometry estimator and the fused localizer.

Scans are ray cast on a generated floor map (agv_runtime/devtools/bench/loc_world.py) by the simulator's ray
caster (agv_runtime/devtools/sim/raycast.py); odometry is corrupted by the simulator's odometry noise model
(agv_runtime/devtools/sim/odometry_noise.py).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from agv_runtime.config import ConfigError, load_config
from agv_runtime.config.sections.localization import LocalizationConfig
from agv_runtime.devtools.bench.loc_world import SimLidar, generated_floor_map, waypoint_drive
from agv_runtime.devtools.sim.odometry_noise import OdometryCorruptor, OdometryNoiseParams
from agv_runtime.localization.likelihood_field import likelihood_field_for
from agv_runtime.localization.localizer import ScanMatchLocalizer, make_pose_estimator
from agv_runtime.localization.odometry_estimator import OdometryEstimator
from agv_runtime.localization.scan_matcher import CorrelativeScanMatcher, SearchWindow
from agv_runtime.planning.grid_map import OCCUPIED, GridMap
from agv_runtime.types import Pose2D, Scan, WheelOdometry

TRACK = 0.4
CFG = LocalizationConfig(method="scan_match")


@pytest.fixture(scope="module")
def world():
    grid = generated_floor_map()
    return grid, SimLidar(grid)


def pose_error(a: Pose2D, b: Pose2D) -> tuple[float, float]:
    return math.hypot(a.x - b.x, a.y - b.y), abs(math.remainder(a.theta - b.theta, 2 * math.pi))


# -- likelihood field --------------------------------------------------------------------------


def test_likelihood_field_is_signed_distance_to_wall_surface_and_cached():
    occ = np.zeros((40, 60), dtype=np.int8)
    occ[:, 30:] = OCCUPIED  # wall face at x = 30 cells = 1.5 m
    grid = GridMap(occ, 0.05, 0.0, 0.0)
    f = likelihood_field_for(grid, 0.1, 0.5, 3, 0.3)
    assert likelihood_field_for(grid, 0.1, 0.5, 3, 0.3) is f
    d, gx, gy = f.distance_at(np.array([0.5, 1.4, 1.5, 1.6, 0.2]), np.array([1.0, 1.0, 1.0, 1.0, 1.0]))
    assert d[0] == pytest.approx(0.5)  # clamped at max_distance
    assert d[1] == pytest.approx(0.1, abs=1e-6)
    assert d[2] == pytest.approx(0.0, abs=1e-6)
    assert d[3] == pytest.approx(-0.1, abs=1e-6)
    assert gx[1] == pytest.approx(-1.0, abs=1e-6) and gy[1] == pytest.approx(0.0, abs=1e-6)
    # Likelihood peaks at the surface and is 0 far from it and outside the map.
    L = f.likelihood[f.pad : -f.pad, f.pad : -f.pad]
    assert L[20, 29] == pytest.approx(math.exp(-(0.025**2) / 0.02), rel=1e-5)
    assert L[20, 0] == 0.0 and f.likelihood[0, 0] == 0.0
    # Coarser levels are max-pooled: never below the finer one.
    assert np.all(f.levels[2] >= f.levels[1]) and np.all(f.levels[1] >= f.levels[0])


# -- scan matcher ------------------------------------------------------------------------------


def test_matcher_finds_true_pose_from_offset_prior(world):
    grid, caster = world
    truth = Pose2D(10.3, 7.2, 0.4)
    scan = caster.scan(truth, rng=np.random.default_rng(1), noise_std=0.015)
    field = likelihood_field_for(grid, CFG.sigma, CFG.max_distance, 4, 1.0)
    matcher = CorrelativeScanMatcher(field, CFG.angular_resolution)
    prior = Pose2D(10.42, 7.1, 0.45)
    res = matcher.match(scan.points(), prior, SearchWindow(0.2, 0.1))
    dpos, dth = pose_error(res.pose, truth)
    assert dpos < 0.01 and dth < 0.005
    assert res.score > 0.9 and res.inlier_fraction > 0.95
    assert res.covariance is not None and np.all(np.linalg.eigvalsh(res.covariance) > 0)
    # The prior itself scores much worse than the found pose.
    assert matcher.evaluate(scan.points(), prior)[0] < res.score - 0.3


def test_matcher_window_too_wide_for_field_padding_is_refused(world):
    grid, caster = world
    field = likelihood_field_for(grid, CFG.sigma, CFG.max_distance, 4, 0.3)
    matcher = CorrelativeScanMatcher(field)
    with pytest.raises(ValueError, match="padding"):
        matcher.match(np.zeros((5, 2)), Pose2D(5, 5, 0), SearchWindow(2.0, 0.1))


# -- odometry-only estimator ---------------------------------------------------------------------


def test_odometry_estimator_integrates_increments_and_ignores_scans():
    est = OdometryEstimator(TRACK)
    assert est.estimate() is None
    est.update_odometry(WheelOdometry(0.0, 100.0, 100.0))  # before reset: reference only
    est.reset(Pose2D(1.0, 2.0, 0.0), 0.0)
    est.update_odometry(WheelOdometry(1.0, 101.0, 101.0))
    e = est.estimate()
    assert (e.pose.x, e.pose.y) == pytest.approx((2.0, 2.0)) and e.v == pytest.approx(1.0)
    # A quarter turn in place: wheels travel -/+ pi/2 * track/2.
    q = math.pi / 2 * TRACK / 2
    est.update_odometry(WheelOdometry(2.0, 101.0 - q, 101.0 + q))
    est.update_scan(Scan.from_ranges(2.0, -1.0, 0.1, np.ones(21)))
    e = est.estimate()
    assert e.pose.theta == pytest.approx(math.pi / 2) and e.pose.x == pytest.approx(2.0)
    assert e.omega == pytest.approx(math.pi / 2) and e.confidence == 1.0 and not est.lost


# -- odometry noise model (simulator) ----------------------------------------------------------


def test_odometry_noise_is_seeded_and_zero_params_are_identity():
    truth = [(0.01 * k, 0.012 * k) for k in range(500)]

    def run(params):
        c = OdometryCorruptor(params)
        return np.array([c.update(left, right) for left, right in truth]), c

    same, _ = run(OdometryNoiseParams())
    assert np.allclose(same, truth)
    noisy = OdometryNoiseParams(scale_std=0.01, noise_std=0.01, slip_rate=1.0, slip_gain=0.5, seed=4)
    a, ca = run(noisy)
    b, _ = run(noisy)
    c, _ = run(dataclasses.replace(noisy, seed=5))
    assert np.array_equal(a, b) and not np.allclose(a, c)
    assert ca.slip_events >= 1
    # Slip only ever adds measured travel: the mean wheel overshoots the truth by more than noise.
    slip_only, _ = run(OdometryNoiseParams(slip_rate=2.0, slip_gain=0.5, seed=1))
    assert np.all(slip_only[-1] >= np.array(truth[-1]) - 1e-12) and slip_only[-1].sum() > sum(truth[-1]) + 0.1
    with pytest.raises(ValueError, match="noise_std"):
        OdometryNoiseParams(noise_std=-1.0)


# -- fused localizer -----------------------------------------------------------------------------


def drive(world, localizer, truth_run, corruptor, scan_every=5, rng_seed=0, scan_pose=None, until=None):
    """Feed odometry every sample and a scan every ``scan_every`` samples; yields per scan."""
    _, caster = world
    rng = np.random.default_rng(rng_seed)
    for n, (t, pose, left, right) in enumerate(truth_run):
        if until is not None and t > until:
            return
        ml, mr = corruptor.update(left, right)
        localizer.update_odometry(WheelOdometry(t, ml, mr))
        if n % scan_every == 0:
            where = pose if scan_pose is None else scan_pose(t, pose)
            scan = caster.scan(where, stamp=t, rng=rng, noise_std=0.015) if where is not None else None
            if scan is not None:
                localizer.update_scan(scan)
            yield t, pose


def test_converges_from_rough_initial_guess(world):
    grid, caster = world
    truth = Pose2D(6.5, 12.0, 0.3)
    rough = Pose2D(truth.x + 0.4, truth.y - 0.3, truth.theta + math.radians(10))  # 0.5 m, 10 deg
    loc = ScanMatchLocalizer(grid, CFG, TRACK)
    loc.reset(rough, 0.0)
    assert loc.status().mode == "searching" and loc.confidence == 0.0
    loc.update_odometry(WheelOdometry(0.0, 0.0, 0.0))
    loc.update_scan(caster.scan(truth, stamp=0.0, rng=np.random.default_rng(2), noise_std=0.015))
    dpos, dth = pose_error(loc.estimate().pose, truth)
    assert dpos < 0.02 and dth < math.radians(0.5)
    assert loc.status().mode == "tracking" and loc.confidence > 0.9

    # Control: the same guess taken as exact only gets the tracking window (0.2 m) and cannot
    # reach the truth 0.5 m away; the global search is what converges.
    exact = ScanMatchLocalizer(grid, CFG, TRACK)
    exact.reset(rough, 0.0, rough=False)
    exact.update_odometry(WheelOdometry(0.0, 0.0, 0.0))
    exact.update_scan(caster.scan(truth, stamp=0.0))
    assert pose_error(exact.estimate().pose, truth)[0] > 0.1


def test_tracks_through_noisy_run_while_odometry_drifts(world):
    grid, _ = world
    run = waypoint_drive(Pose2D(1.5, 18.7, 0.0), [(16.0, 18.7), (20.0, 18.7), (24.5, 17.0), (24.5, 12.0)], 0.8, 0.8, 0.02, TRACK)
    noise = OdometryNoiseParams(scale_std=0.01, track_bias=0.01, noise_std=0.005, slip_rate=0.2, slip_gain=0.2, seed=3)
    loc = ScanMatchLocalizer(grid, CFG, TRACK)
    odo = OdometryEstimator(TRACK)
    loc.reset(run[0][1], 0.0, rough=False)
    odo.reset(run[0][1], 0.0)

    class Both:
        def update_odometry(self, o):
            loc.update_odometry(o)
            odo.update_odometry(o)

        def update_scan(self, s):
            loc.update_scan(s)

    corruptor = OdometryCorruptor(noise)
    errors, odo_errors = [], []
    for _, pose in drive(world, Both(), run, corruptor):
        errors.append(pose_error(loc.estimate().pose, pose))
        odo_errors.append(pose_error(odo.estimate().pose, pose)[0])
        assert not loc.lost
    pos = np.array([e[0] for e in errors])
    head = np.array([e[1] for e in errors])
    assert corruptor.slip_events >= 2
    assert max(odo_errors) > 1.0  # odometry alone ends up far off ...
    assert pos.max() < 0.05 and head.max() < math.radians(1.0)  # ... the localizer does not
    assert loc.status().rejected == 0 and loc.status().corrected == len(errors)


def test_scan_is_placed_at_its_own_stamp(world):
    """A scan 0.1 s older than the newest odometry corrects the pose it was taken from."""
    grid, caster = world
    run = waypoint_drive(Pose2D(1.5, 18.7, 0.0), [(8.0, 18.7)], 1.0, 0.8, 0.02, TRACK)
    loc = ScanMatchLocalizer(grid, dataclasses.replace(CFG, update_period=0.0), TRACK)
    loc.reset(run[0][1], 0.0, rough=False)
    odo_offset = 0.05  # odometry overshoots: pose estimate runs ahead unless scans correct it
    for n, (t, _pose, left, right) in enumerate(run):
        loc.update_odometry(WheelOdometry(t, left * (1 + odo_offset), right * (1 + odo_offset)))
        if n >= 5 and n % 5 == 0:
            t_old, pose_old = run[n - 5][0], run[n - 5][1]
            loc.update_scan(caster.scan(pose_old, stamp=t_old))
    final = run[-1][1]
    # Odometry alone would be 0.3 m ahead; a scan applied as if current would lag ~0.1 m.
    assert pose_error(loc.estimate().pose, final)[0] < 0.03


def test_lost_when_scans_do_not_match_and_recovers(world):
    grid, _ = world
    cfg = CFG
    run = waypoint_drive(Pose2D(1.5, 18.7, 0.0), [(14.0, 18.7)], 0.5, 0.8, 0.02, TRACK)
    loc = ScanMatchLocalizer(grid, cfg, TRACK)
    loc.reset(run[0][1], 0.0, rough=False)
    elsewhere = Pose2D(15.5, 6.0, 2.0)  # scans from a different place of the same map
    bad_from, bad_to = 4.0, 10.0
    lost_at = None
    conf_low_at = None
    history = []
    for t, _pose in drive(
        world, loc, run, OdometryCorruptor(OdometryNoiseParams()),
        scan_pose=lambda t, p: elsewhere if bad_from <= t < bad_to else p,
    ):
        history.append((t, loc.confidence, loc.lost, loc.status().mode))
        if bad_from <= t < bad_to:
            if conf_low_at is None and loc.confidence < cfg.min_confidence:
                conf_low_at = t
            if lost_at is None and loc.lost:
                lost_at = t
    assert conf_low_at is not None and conf_low_at < bad_from + 1.5
    # Lost only once confidence has been low for lost_time, not before.
    assert lost_at is not None
    assert lost_at >= conf_low_at + cfg.lost_time - 1e-6
    assert lost_at <= conf_low_at + cfg.lost_time + 0.2
    assert all(not lost for t, _, lost, _ in history if t < conf_low_at + cfg.lost_time - 1e-6)
    # Matching scans again: recovery, tracking, correct pose.
    t_ok = next(t for t, c, lost, mode in history if t >= bad_to and not lost and mode == "tracking")
    assert t_ok < bad_to + 1.5
    assert not loc.lost and loc.confidence > 0.9
    assert pose_error(loc.estimate().pose, run[-1][1])[0] < 0.05


def test_lost_when_lidar_is_occluded(world):
    grid, caster = world
    loc = ScanMatchLocalizer(grid, CFG, TRACK)
    pose = Pose2D(6.5, 12.0, 0.3)
    loc.reset(pose, 0.0, rough=False)
    loc.update_odometry(WheelOdometry(0.0, 0.0, 0.0))
    good = caster.scan(pose)
    blind = Scan.from_ranges(0.0, good.angle_min, good.angle_increment, np.full(good.count, np.nan))
    t = 0.0
    while t < 4.0:
        t = round(t + 0.1, 6)
        loc.update_odometry(WheelOdometry(t, 0.0, 0.0))
        loc.update_scan(dataclasses.replace(blind, stamp=t))
    assert loc.lost and loc.status().sparse > 0
    t = round(t + 0.1, 6)
    loc.update_scan(dataclasses.replace(good, stamp=t))
    loc.update_odometry(WheelOdometry(t, 0.0, 0.0))
    assert not loc.lost and loc.status().mode == "tracking"


def test_lost_timer_runs_on_odometry_time_without_scans(world):
    grid, _ = world
    loc = ScanMatchLocalizer(grid, CFG, TRACK)
    loc.reset(Pose2D(6.5, 12.0, 0.3), 0.0, rough=True)  # confidence 0 until a good match
    for k in range(30):
        loc.update_odometry(WheelOdometry(0.1 * k, 0.0, 0.0))
    assert loc.lost == (0.1 * 29 >= CFG.lost_time)
    assert loc.lost


def test_make_pose_estimator_and_config_checks(world):
    grid, _ = world
    cfg = load_config(None, ["localization.method=scan_match", "drives.track_width=0.5"])
    est = make_pose_estimator(cfg, grid)
    assert isinstance(est, ScanMatchLocalizer) and est.track_width == 0.5
    assert isinstance(make_pose_estimator(load_config(None, []), None), OdometryEstimator)
    with pytest.raises(ValueError, match="map"):
        make_pose_estimator(cfg, None)
    with pytest.raises(ConfigError, match="localization.score_good"):
        load_config(None, ["localization.score_good=0.1"])
    with pytest.raises(ConfigError, match="localization.recover_confidence"):
        load_config(None, ["localization.recover_confidence=0.1"])
    with pytest.raises(ConfigError, match="localization.global_search_linear"):
        load_config(None, ["localization.global_search_linear=5"])


def test_initial_pose_command_parsing(world):
    from agv_runtime.localization.initial_pose import InitialPoseError, parse_initial_pose

    grid, _ = world
    cmd = parse_initial_pose(b'{"x": 6.5, "y": 12.0, "theta": 7.0}', grid)
    assert cmd.pose.x == 6.5 and cmd.pose.theta == pytest.approx(7.0 - 2 * math.pi) and cmd.rough is None
    assert parse_initial_pose('{"x": 6.5, "y": 12.0, "rough": true}').pose.theta == 0.0
    for bad, reason in [
        (b"{x", "not valid JSON"),
        (b"[1, 2]", "JSON object"),
        (b'{"x": 1, "y": 2}', "theta is required"),
        (b'{"x": "1", "y": 2, "theta": 0}', "x must be a finite number"),
        (b'{"x": 1, "y": 2, "theta": 0, "z": 1}', "unknown key 'z'"),
        (b'{"x": 1, "y": 2, "theta": 0, "rough": 1}', "rough must be"),
        (b'{"x": -1, "y": 2, "theta": 0}', "outside the map"),
        (b'{"x": 0.1, "y": 5, "theta": 0}', "inside an obstacle"),
    ]:
        with pytest.raises(InitialPoseError, match=reason):
            parse_initial_pose(bad, grid)


def test_single_outlier_is_gated_but_a_consistent_shift_is_followed(world):
    grid, caster = world
    pose = Pose2D(6.5, 12.0, 0.3)
    pushed = Pose2D(6.62, 11.95, 0.32)  # the robot was pushed while standing
    loc = ScanMatchLocalizer(grid, dataclasses.replace(CFG, update_period=0.0), TRACK)
    loc.reset(pose, 0.0, rough=False)
    loc.update_odometry(WheelOdometry(0.0, 0.0, 0.0))
    rng = np.random.default_rng(3)
    for k in range(5):
        loc.update_scan(caster.scan(pose, stamp=0.1 * k, rng=rng, noise_std=0.015))
    loc.update_scan(caster.scan(pushed, stamp=0.5, rng=rng, noise_std=0.015))  # one outlier
    assert loc.status().rejected == 1
    assert pose_error(loc.estimate().pose, pose)[0] < 0.01
    for k in range(6, 9):
        loc.update_scan(caster.scan(pose, stamp=0.1 * k, rng=rng, noise_std=0.015))
    assert pose_error(loc.estimate().pose, pose)[0] < 0.01
    for k in range(9, 12):  # now it persists
        loc.update_scan(caster.scan(pushed, stamp=0.1 * k, rng=rng, noise_std=0.015))
    assert pose_error(loc.estimate().pose, pushed)[0] < 0.01 and not loc.lost


def test_tracks_with_unmapped_obstacles_in_view(world):
    """Boxes and people that are not on the map hide part of every scan; the pose holds."""
    grid, _ = world
    occ = grid.occupancy.copy()
    rng = np.random.default_rng(11)
    for _ in range(16):  # unknown obstacles along the aisle the robot drives
        cx, cy = rng.uniform(2.0, 15.0), rng.choice([17.8, 19.4])
        i, j = int(cx / grid.resolution), int(cy / grid.resolution)
        occ[j - 3 : j + 3, i - 3 : i + 3] = OCCUPIED
    world_grid = GridMap(occ, grid.resolution, grid.origin_x, grid.origin_y)
    caster = SimLidar(world_grid)
    run = waypoint_drive(Pose2D(1.5, 18.6, 0.0), [(15.0, 18.6)], 0.8, 0.8, 0.02, TRACK)
    loc = ScanMatchLocalizer(grid, CFG, TRACK)
    loc.reset(run[0][1], 0.0, rough=False)
    corruptor = OdometryCorruptor(OdometryNoiseParams(scale_std=0.02, track_bias=0.01, noise_std=0.005, seed=2))
    errors, scores = [], []
    for _, pose in drive((world_grid, caster), loc, run, corruptor):
        errors.append(pose_error(loc.estimate().pose, pose)[0])
        scores.append(loc.status().match_score)
    assert min(scores) < 0.9  # the clutter is really in the scans
    assert max(errors) < 0.05 and not loc.lost and loc.confidence > 0.5


def test_match_covariance_is_large_along_a_featureless_corridor():
    occ = np.zeros((60, 800), dtype=np.int8)
    occ[:4, :] = OCCUPIED
    occ[-4:, :] = OCCUPIED  # two long parallel walls, nothing else: x is unobservable
    grid = GridMap(occ, 0.05, 0.0, 0.0)
    caster = SimLidar(grid)
    truth = Pose2D(20.0, 1.5, 0.0)
    scan = caster.scan(truth, range_max=8.0)  # walls end beyond range: no end caps in view
    field = likelihood_field_for(grid, CFG.sigma, CFG.max_distance, 4, 1.0)
    res = CorrelativeScanMatcher(field).match(scan.points(), Pose2D(20.05, 1.55, 0.02), SearchWindow(0.2, 0.1))
    sx, sy = math.sqrt(res.covariance[0, 0]), math.sqrt(res.covariance[1, 1])
    assert abs(res.pose.y - truth.y) < 0.01 and abs(res.pose.theta) < 0.005
    assert sx > 50 * sy


def test_bench_localize_reports_its_figures():
    """Only that the bench runs and localizes (its timings are figures, not assertions)."""
    import argparse

    from agv_runtime.devtools.bench import localize

    parser = argparse.ArgumentParser()
    localize.add_arguments(parser)
    out = localize.run(parser.parse_args(["--scans", "15", "--global-searches", "2"]))
    assert out["beams"] == 541 and out["scans"] >= 10
    assert {"p50", "p99", "max"} <= set(out["update_ms"]) and out["target_p99_ms"] == 5.0
    assert out["pose_error_max_m"] < 0.05 and out["global_search_converged"] == 2
