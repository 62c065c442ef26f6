"""Moving-obstacle tracking (agv_runtime.perception): clustering, Kalman tracks, prediction, and
its place in the deterministic tick, on scans from the simulator's ray caster."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agv_runtime.config import ConfigError, load_config
from agv_runtime.config.sections.perception import TrackingConfig
from agv_runtime.perception import MapExplainer, Tracker, make_tracker, pose_at, predict
from agv_runtime.perception.clustering import candidates, cluster_returns
from agv_runtime.perception.explain import explained
from agv_runtime.perception.kalman import predict_reference, predict_row, update_reference, update_row
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.telemetry.payloads import tracks_field
from agv_runtime.types import Pose2D
from agv_runtime.devtools.sim.raycast import LidarModel, simulate_scan
from agv_runtime.devtools.sim.world import BoxObstacle, CircleObstacle, DynamicObstacle, World

REPO = Path(__file__).resolve().parents[1]
CFG = TrackingConfig()
MODEL = LidarModel.lms111(noise_std=0.012)
T = 0.08  # one scan per control period of the real AGV


def hall(pillar: bool = False) -> GridMap:
    """20 x 12 m, walls 0.2 m thick; optionally a 0.6 m square pillar at (10, 4)."""
    occ = np.zeros((240, 400), dtype=np.int8)
    occ[:4, :] = occ[-4:, :] = occ[:, :4] = occ[:, -4:] = 100
    if pillar:
        occ[74:86, 194:206] = 100
    return GridMap(occ, 0.05, 0.0, 0.0)


def run(world: World, robot, seconds: float, pose_noise: tuple[float, float] = (0.0, 0.0), seed: int = 0,
        cfg: TrackingConfig = CFG, tracker=None):
    """Track through ``seconds`` of ``world``: ``robot(t) -> Pose2D`` the true pose; the tracker
    gets it with white noise (m, rad). Returns the tracker and its outputs."""
    tracker = tracker or Tracker(cfg, [MapExplainer(world.grid, cfg.explain_tolerance)])
    rng = np.random.default_rng(seed)
    outs = []
    for k in range(int(round(seconds / T))):
        t = k * T
        p = robot(t)
        scan = simulate_scan(world, p, t, MODEL, rng).scan
        noisy = Pose2D(p.x + rng.normal(0, pose_noise[0]), p.y + rng.normal(0, pose_noise[0]),
                       p.theta + rng.normal(0, pose_noise[1]))
        outs.append(tracker.update(scan, noisy, t))
    return tracker, outs


def driving(x0=1.5, y0=6.0, v=0.4, omega=0.0):
    def pose(t):
        if omega == 0.0:
            return Pose2D(x0 + v * t, y0, 0.0)
        return Pose2D(x0 + v / omega * math.sin(omega * t), y0 + v / omega * (1 - math.cos(omega * t)), omega * t)
    return pose


# ----------------------------------------------------------------------------- pieces
def test_kalman_rows_match_the_textbook_filter():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 4))
    p = a @ a.T + np.eye(4) * 0.1
    x = rng.normal(size=4)
    row = np.zeros(31)
    row[1:5], row[5:21] = x, p.reshape(-1)
    predict_row(row, 0.08, 0.7)
    x1, p1 = predict_reference(x, p, 0.08, 0.7)
    assert np.allclose(row[1:5], x1) and np.allclose(row[5:21].reshape(4, 4), p1)
    update_row(row, 0.3, -0.2, 0.05)
    x2, p2 = update_reference(x1, p1, np.array([0.3, -0.2]), 0.05)
    assert np.allclose(row[1:5], x2) and np.allclose(row[5:21].reshape(4, 4), p2)


def test_map_explainer_claims_returns_on_walls_only():
    grid = hall()
    ex = MapExplainer(grid, 0.15)
    pts = np.array([[10.0, 0.1], [10.0, 0.32], [10.0, 0.5], [5.0, 6.0], [-3.0, 6.0], [19.9, 11.9]])
    assert ex.explains(pts).tolist() == [True, True, False, False, False, True]

    class Half:  # a second explainer (the obstacle memory's place) claims what the map left
        def explains(self, xy):
            return xy[:, 0] < 6.0

    assert explained([ex, Half()], pts).tolist() == [True, True, False, True, True, True]


def test_a_disk_is_one_cluster_with_its_true_centre_and_radius():
    world = World(hall(), circles=(CircleObstacle((6.0, 7.0), 0.25),))
    pose = Pose2D(2.0, 6.0, 0.3)
    scan = simulate_scan(world, pose, 0.0, MODEL, np.random.default_rng(0)).scan
    cos_a, sin_a = np.cos(scan.angles), np.sin(scan.angles)
    beam, px, py, r, mxy = candidates(scan, cos_a, sin_a, CFG.max_range, pose)
    free = ~MapExplainer(world.grid, CFG.explain_tolerance).explains(mxy)
    cl = cluster_returns(scan, beam[free], px[free], py[free], r[free], pose, CFG)
    assert len(cl) == 1 and not cl.occluded[0]
    assert math.hypot(cl.xy[0, 0] - 6.0, cl.xy[0, 1] - 7.0) < 0.04  # the near arc's centroid is 0.2 m short
    assert cl.radius[0] == pytest.approx(0.25, abs=0.04)


def test_a_disk_half_behind_a_nearer_one_is_flagged_occluded():
    world = World(hall(), circles=(CircleObstacle((4.0, 6.25), 0.2), CircleObstacle((8.0, 6.0), 0.3)))
    pose = Pose2D(2.0, 6.0, 0.0)
    tracker = Tracker(CFG, [MapExplainer(world.grid, CFG.explain_tolerance)])
    scan = simulate_scan(world, pose, 0.0, MODEL, np.random.default_rng(0)).scan
    cos_a, sin_a = np.cos(scan.angles), np.sin(scan.angles)
    beam, px, py, r, _ = candidates(scan, cos_a, sin_a, CFG.max_range, pose)
    cl = cluster_returns(scan, beam, px, py, r, pose, CFG)
    near = int(np.argmin(np.hypot(cl.xy[:, 0] - 4.0, cl.xy[:, 1] - 6.25)))
    far = int(np.argmin(np.hypot(cl.xy[:, 0] - 8.0, cl.xy[:, 1] - 6.0)))
    assert near != far and not cl.occluded[near] and cl.occluded[far]
    out = tracker.update(scan, pose, 0.0)
    assert len(out.tracks) == 2


def test_large_unknown_structure_is_left_to_the_memory():
    world = World(hall(), boxes=(BoxObstacle((8.0, 8.0), (2.0, 0.3), 0.0),))  # a 2 m unknown wall
    _, outs = run(world, lambda t: Pose2D(2.0, 6.0, 0.0), 1.0)
    assert all(len(o.tracks) == 0 for o in outs)


# ----------------------------------------------------------------------------- tracking
def test_a_crossing_person_keeps_one_id_and_its_velocity():
    person = DynamicObstacle(0.25, ((9.0, 1.5), (9.0, 10.5)), 0.8, loop=True)
    world = World(hall(), dynamic=(person,))
    _, outs = run(world, driving(v=0.3), 8.0, pose_noise=(0.02, 0.002))
    ids = {tr.id for o in outs for tr in o.tracks if tr.confirmed}
    assert len(ids) == 1
    # Confirmed within 3 scans of first sight, moving soon after.
    assert outs[2].tracks[0].confirmed
    assert next(k for k, o in enumerate(outs) if o.tracks and o.tracks[0].moving) * T < 1.0
    # From 2 s to the end (the turn-around is at 11.25 s): position within 8 cm, velocity within
    # 0.1 m/s RMS (0.25 m/s at worst: the pose has 2 cm of white noise per scan).
    dv = []
    for o in outs[25:]:
        (tr,) = o.confirmed()
        p = person.position(o.stamp)
        assert math.hypot(tr.x - p[0], tr.y - p[1]) < 0.08
        dv.append(math.hypot(tr.vx - 0.0, tr.vy - 0.8))
        assert tr.moving and 0.18 < tr.radius < 0.32
    assert np.sqrt(np.mean(np.square(dv))) < 0.1 and max(dv) < 0.25
    # The person's beams carry the id; the memory can skip them.
    last = outs[-1]
    on = last.beam_mask()
    assert on.sum() >= 5 and set(last.beam_track[on].tolist()) == ids
    assert last.beam_mask(moving_only=False).sum() == on.sum()


def test_a_static_box_never_becomes_moving_while_the_robot_drives_past():
    world = World(hall(), boxes=(BoxObstacle((7.0, 7.2), (0.6, 0.5), 0.4),),
                  circles=(CircleObstacle((11.0, 4.5), 0.1),))
    for seed in range(3):
        _, outs = run(world, driving(v=0.5, omega=0.02), 12.0, pose_noise=(0.03, 0.004), seed=seed)
        assert any(tr.confirmed for o in outs for tr in o.tracks), "the box is tracked"
        assert not any(tr.moving for o in outs for tr in o.tracks)


def test_map_walls_never_produce_tracks():
    world = World(hall(pillar=True))
    for robot in (driving(v=0.5), driving(v=0.0, omega=0.6), driving(v=0.4, omega=0.15)):
        _, outs = run(world, robot, 6.0, pose_noise=(0.03, 0.004))
        assert all(len(o.tracks) == 0 and o.candidates <= 3 for o in outs)


def test_a_track_coasts_behind_a_pillar_and_keeps_its_id():
    # The pillar at (10, 4) hides the person walking along y = 3 from the robot at (10, 7.5)
    # for about 0.7 s.
    person = DynamicObstacle(0.22, ((6.0, 2.6), (14.0, 2.6)), 0.7)
    world = World(hall(pillar=True), dynamic=(person,))
    _, outs = run(world, lambda t: Pose2D(10.0, 7.5, -math.pi / 2), 10.0)
    hidden = [o for o in outs if o.tracks and o.tracks[0].misses > 0]
    assert len(hidden) >= 5, "the person was hidden for a while"
    ids = {tr.id for o in outs for tr in o.tracks if tr.confirmed}
    assert len(ids) == 1
    assert all(o.tracks[0].moving for o in hidden)  # still predicted walking behind the pillar
    after = outs[-1].confirmed()[0]
    p = person.position(outs[-1].stamp)
    assert math.hypot(after.x - p[0], after.y - p[1]) < 0.1


def test_a_person_walking_into_the_blind_zone_behind_the_robot_is_carried_on():
    # The robot stands at (10, 6) facing +x; the LMS111 sees 270 degrees, not the 90 behind.
    # A person walks past it on y = 5 towards -x and on into the blind zone: the track is
    # carried on there (predicted) for blind_coast, not dropped after max_coast.
    person = DynamicObstacle(0.22, ((14.0, 5.0), (2.0, 5.0)), 0.8)
    world = World(hall(), dynamic=(person,))
    robot = lambda t: Pose2D(10.0, 6.0, 0.0)  # noqa: E731
    for blind, kept in ((CFG.blind_coast, True), (CFG.max_coast, False)):
        cfg = TrackingConfig(blind_coast=blind)
        _, outs = run(world, robot, 10.0, cfg=cfg)
        # 3 s after the person entered the blind zone (bearing beyond -135 deg: x < 9) at 0.8 m/s.
        at = [o for o in outs if abs(person.position(o.stamp)[0] - 6.6) < 0.04]
        assert at, "the walk reaches the blind zone"
        tracks = [tr for tr in at[0].tracks if tr.confirmed]
        assert bool(tracks) == kept
        if kept:
            p = person.position(at[0].stamp)
            # predicted behind the robot, near where they walk (the view at the edge of the field
            # of view is partial, so the velocity is rough)
            assert tracks[0].x < 9.0 and math.hypot(tracks[0].x - p[0], tracks[0].y - p[1]) < 1.0


@pytest.mark.parametrize("mount_yaw", [0.0, math.pi])  # beam angles -2.36..2.36 or 0.79..5.50 rad
def test_a_track_the_lidar_sees_through_is_dropped_at_once(mount_yaw):
    model = LidarModel.lms111(noise_std=0.012, mount=Pose2D(0.0, 0.0, mount_yaw))
    person = DynamicObstacle(0.25, ((9.0, 3.0), (9.0, 9.0)), 0.5, loop=True)
    world = World(hall(), dynamic=(person,))
    robot = Pose2D(2.0, 6.0, -mount_yaw)  # the sensor looks toward +x either way
    tracker = Tracker(CFG, [MapExplainer(world.grid, CFG.explain_tolerance)])
    rng = np.random.default_rng(5)
    for k in range(25):
        tracker.update(simulate_scan(world, robot, k * T, model, rng).scan, robot, k * T)
    assert tracker.last.confirmed()
    # The person is gone (the floor behind is visible): deleted after tentative_misses scans,
    # long before an occluded track's max_misses.
    empty = World(hall())
    for k in range(CFG.tentative_misses):
        assert tracker.last.tracks, f"still coasting after {k} misses"
        t = (25 + k) * T
        tracker.update(simulate_scan(empty, robot, t, model, rng).scan, robot, t)
    assert tracker.last.tracks == ()


def test_same_inputs_same_tracks_and_a_clock_going_back_restarts():
    person = DynamicObstacle(0.25, ((9.0, 1.5), (9.0, 10.5)), 0.8, loop=True)
    world = World(hall(), boxes=(BoxObstacle((6.0, 8.0), (0.5, 0.5), 0.0),), dynamic=(person,))
    a, outs_a = run(world, driving(v=0.3), 3.0, pose_noise=(0.02, 0.002), seed=3)
    b, outs_b = run(world, driving(v=0.3), 3.0, pose_noise=(0.02, 0.002), seed=3)
    assert [o.tracks for o in outs_a] == [o.tracks for o in outs_b]
    assert all(np.array_equal(x.beam_track, y.beam_track) for x, y in zip(outs_a, outs_b))
    first_ids = {tr.id for tr in a.last.tracks}
    scan = simulate_scan(world, Pose2D(1.5, 6.0, 0.0), 0.0, MODEL, np.random.default_rng(0)).scan
    out = a.update(scan, Pose2D(1.5, 6.0, 0.0), 0.0)  # t went back: a new run
    assert all(tr.hits == 1 for tr in out.tracks) and not first_ids & {tr.id for tr in out.tracks}


# ----------------------------------------------------------------------------- prediction
def test_predict_carries_moving_tracks_and_holds_the_others():
    person = DynamicObstacle(0.25, ((9.0, 1.5), (9.0, 10.5)), 0.8, loop=True)
    world = World(hall(), boxes=(BoxObstacle((6.0, 8.0), (0.5, 0.5), 0.0),), dynamic=(person,))
    tracker, outs = run(world, lambda t: Pose2D(2.0, 6.0, 0.0), 3.0)
    tracks = outs[-1].confirmed()
    walker = next(tr for tr in tracks if tr.moving)
    box = next(tr for tr in tracks if not tr.moving)
    pr = predict(tracks, 2.5, 0.25, t0=walker.stamp + 0.1)
    assert pr.centres.shape == (11, 2, 2) and pr.radii.shape == (11, 2) and pr.times[-1] == pytest.approx(2.5)
    w = list(pr.ids).index(walker.id)
    b = list(pr.ids).index(box.id)
    assert np.allclose(pr.centres[:, w], np.array([walker.x, walker.y]) + (pr.times[:, None] + 0.1) * [walker.vx, walker.vy])
    truth = person.position(walker.stamp + 0.1 + 2.5)
    assert math.hypot(*(pr.centres[-1, w] - truth)) < 0.4  # 2.6 s ahead
    assert np.all(np.diff(pr.radii[:, w]) > 0) and pr.radii[0, w] >= walker.radius
    assert np.allclose(pr.centres[:, b], [box.x, box.y]) and np.allclose(pr.radii[:, b], pr.radii[0, b])
    same = tracker.predict(tracks)
    assert same.times.size == int(CFG.predict_horizon / CFG.predict_dt) + 1
    with pytest.raises(ValueError):
        predict(tracks, 2.0, 0.0)
    empty = predict((), 2.0, 0.5)
    assert empty.centres.shape == (5, 0, 2)


def test_pose_at_follows_the_arc_back_to_the_scan():
    p = Pose2D(1.0, 2.0, 0.5)
    back = pose_at(p, 0.5, 0.4, -0.1)
    assert pose_at(back, 0.5, 0.4, 0.1).x == pytest.approx(p.x) and pose_at(back, 0.5, 0.4, 0.1).theta == pytest.approx(0.5)
    assert math.hypot(back.x - p.x, back.y - p.y) == pytest.approx(0.05, abs=1e-4)
    assert pose_at(p, 0.0, 0.0, -0.1) is p


# ----------------------------------------------------------------------------- config, core, payload
@pytest.mark.parametrize("override, key", [
    ("perception.tracking.max_radius=0.05", "perception.tracking.max_radius"),
    ("perception.tracking.still_speed=0.3", "perception.tracking.still_speed"),
    ("perception.tracking.confirm_hits=0", "perception.tracking.confirm_hits"),
    ("perception.tracking.gate_chi2=-1", "perception.tracking.gate_chi2"),
    ("perception.tracking.radius_smoothing=1.5", "perception.tracking.radius_smoothing"),
    ("perception.tracking.predict_dt=5", "perception.tracking.predict_dt"),
    ("perception.tracking.enabled=maybe", "perception.tracking.enabled"),
    ("perception.tracking.speed=1", "perception.tracking.speed"),
])
def test_bad_tracking_config_is_refused_in_one_line(override, key):
    with pytest.raises(ConfigError) as info:
        load_config(None, [override])
    msg = str(info.value)
    assert msg.startswith(f"--set {override}") and key in msg and "\n" not in msg


def test_the_core_tracks_on_new_scans_and_exposes_the_tracks():
    from agv_runtime.localization.interface import WheelOdometry
    from agv_runtime.runtime.core import RuntimeCore, SetPose, TickInputs

    person = DynamicObstacle(0.25, ((9.0, 1.5), (9.0, 10.5)), 0.8, loop=True)
    grid = hall()
    world = World(grid, dynamic=(person,))

    def ticks(extra=()):
        cfg = load_config(None, ["mission.initial_pose=[2.0, 6.0, 0.0]", *extra])
        core = RuntimeCore(cfg, grid)
        rng = np.random.default_rng(0)
        outs = []
        for k in range(40):
            t = k * T
            scan = simulate_scan(world, Pose2D(2.0, 6.0, 0.0), t, MODEL, rng).scan
            # Two ticks per scan: the second sees no new scan and must not track again.
            for j in (0, 1):
                inp = TickInputs(now=t + j * T / 2, scan=scan, scan_seq=k, odometry=WheelOdometry(t + j * T / 2, 0.0, 0.0),
                                 odometry_seq=2 * k + j,
                                 commands=(SetPose(Pose2D(2.0, 6.0, 0.0)),) if k == 30 and j == 0 else ())
                outs.append(core.tick(inp))
        return core, outs

    core, outs = ticks()
    assert outs[2 * 29].tracks and outs[2 * 29].tracks[0].moving
    assert all(outs[2 * k].tracks is outs[2 * k + 1].tracks for k in range(40))  # no second update
    # A pose reset starts tracking afresh: the reset tick's scan starts new tracks, new ids.
    assert outs[2 * 30].tracks and all(tr.hits == 1 for tr in outs[2 * 30].tracks)
    assert outs[2 * 30].tracks[0].id > outs[2 * 29].tracks[0].id
    _, again = ticks()
    assert [o.tracks for o in outs] == [o.tracks for o in again]
    off_core, off = ticks(["perception.tracking.enabled=false"])
    assert off_core.tracker is None and all(o.tracks == () for o in off)
    assert [o.command for o in off] == [o.command for o in outs]  # tracking does not steer (yet)

    body = tracks_field(outs[2 * 29].tracks)
    assert body and set(body[0]) == {"id", "x", "y", "vx", "vy", "radius", "moving"} and body[0]["moving"] is True


def test_make_tracker_follows_the_config():
    grid = hall()
    assert make_tracker(load_config(None, ["perception.tracking.enabled=false"]), grid) is None
    tr = make_tracker(load_config(None, ["perception.tracking.explain_tolerance=0.3"]), grid)
    assert isinstance(tr.explainers[0], MapExplainer) and tr.explainers[0].tolerance == 0.3
