"""The obstacle memory as the tracker's second explainer: what it has held a while is static."""

from __future__ import annotations

import numpy as np

from agv_runtime.config.sections.perception import TrackingConfig
from agv_runtime.config.sections.planner_robust import MemoryConfig
from agv_runtime.devtools.sim.raycast import LidarModel, simulate_scan
from agv_runtime.devtools.sim.world import BoxObstacle, CircleObstacle, DynamicObstacle, World
from agv_runtime.perception import MapExplainer, Tracker
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.planning.obstacle_memory import ObstacleMemory
from agv_runtime.types import Pose2D

MODEL = LidarModel.lms111(noise_std=0.012)
T = 0.08
CFG = TrackingConfig()


def hall() -> GridMap:
    """20 x 12 m, walls 0.2 m thick."""
    occ = np.zeros((240, 400), dtype=np.int8)
    occ[:4, :] = occ[-4:, :] = occ[:, :4] = occ[:, -4:] = 100
    return GridMap(occ, 0.05, 0.0, 0.0)


def run(world: World, seconds: float, v: float, memory: bool, seed: int = 0):
    """Drive along y = 6 from x = 1.5 at ``v`` m/s; track, and update the memory as the core
    does (moving people's beams clear but do not mark, their disks are forgotten)."""
    grid = world.grid
    mem = ObstacleMemory(grid, MemoryConfig())
    explainers = [MapExplainer(grid, CFG.explain_tolerance)] + ([mem] if memory else [])
    tracker = Tracker(CFG, explainers)
    rng = np.random.default_rng(seed)
    outs = []
    for k in range(int(round(seconds / T))):
        t = k * T
        pose = Pose2D(1.5 + v * t, 6.0, 0.0)
        scan = simulate_scan(world, pose, t, MODEL, rng).scan
        out = tracker.update(scan, pose, t)
        for tr in out.tracks:
            if tr.moving:
                mem.clear_disk(tr.x, tr.y, tr.radius + 0.15)
        mem.update(scan, pose, out.beam_mask())
        outs.append(out)
    return outs


def test_the_memory_explains_cells_it_has_held_for_explain_age():
    grid = hall()
    world = World(grid, boxes=(BoxObstacle((8.0, 6.0), (0.6, 0.6)),))
    mem = ObstacleMemory(grid, MemoryConfig(explain_age=0.5, explain_radius=0.1))
    pose = Pose2D(5.0, 6.0, 0.0)
    rng = np.random.default_rng(0)

    def look(t: float) -> None:
        mem.update(simulate_scan(world, pose, t, MODEL, rng).scan, pose)

    look(0.0)
    face = mem.occupied_xy()
    assert face.shape[0] > 5
    near = np.array([[7.64, 6.0]])  # 6 cm in front of the face the LiDAR sees (x = 7.7)
    far = np.array([[7.2, 6.0], [8.6, 6.0]])  # 0.5 m in front, and behind the box
    assert not mem.explains(face).any()  # just seen: a walker could be there
    look(0.4)
    assert not mem.explains(face).any()
    look(0.6)
    assert mem.explains(face).all() and mem.explains(near).all()
    assert not mem.explains(far).any()
    # Cleared cells explain nothing, nor does a memory configured not to explain.
    mem.clear_disk(8.0, 6.0, 1.0)
    assert not mem.explains(face).any()
    off = ObstacleMemory(grid, MemoryConfig(explain_age=0.0))
    for t in (0.0, 1.0, 2.0):
        off.update(simulate_scan(world, pose, t, MODEL, rng).scan, pose)
    assert off.occupied_count > 5 and not off.explains(off.occupied_xy()).any()


def test_posts_the_memory_holds_make_no_tracks_while_the_robot_drives_past():
    posts = tuple(CircleObstacle((x, y), r) for x, y, r in
                  ((6.0, 7.0, 0.12), (7.5, 5.0, 0.15), (9.0, 7.3, 0.1), (10.5, 4.8, 0.2), (12.0, 6.9, 0.12)))
    world = World(hall(), circles=posts)
    for seed in range(2):
        without = run(world, 10.0, 0.5, memory=False, seed=seed)
        with_mem = run(world, 10.0, 0.5, memory=True, seed=seed)
        late = slice(len(without) // 4, None)  # from 2.5 s on: every post in view was seen a while
        n_without = sum(len(o.confirmed()) for o in without[late])
        n_with = sum(len(o.confirmed()) for o in with_mem[late])
        assert n_without > 100, "without the memory the posts are tracked"
        assert n_with <= n_without // 5


def test_a_crossing_walker_is_still_tracked_and_moving():
    person = DynamicObstacle(0.25, ((9.0, 1.5), (9.0, 10.5)), 0.8, loop=True)
    posts = (CircleObstacle((6.0, 7.5), 0.12), CircleObstacle((12.0, 4.5), 0.15))
    world = World(hall(), circles=posts, dynamic=(person,))
    outs = run(world, 8.0, 0.3, memory=True)
    moving = [tr for o in outs for tr in o.tracks if tr.moving]
    assert len({tr.id for tr in moving}) == 1
    first = next(k for k, o in enumerate(outs) if any(tr.moving for tr in o.tracks))
    assert first * T < 1.0
    # Moving in every scan from then on, on the person.
    for o in outs[first + 5:]:
        (tr,) = [x for x in o.tracks if x.moving]
        p = person.position(o.stamp)
        assert np.hypot(tr.x - p[0], tr.y - p[1]) < 0.1


def test_a_person_who_stood_still_is_tracked_soon_after_walking_off():
    # Stands 4 s in view (long enough for the memory to hold them), then walks across.
    person = DynamicObstacle(0.25, ((9.0, 3.0), (9.0, 10.0)), 0.6, loop=False, start_time=4.0)
    world = World(hall(), dynamic=(person,))
    outs = run(world, 8.0, 0.1, memory=True)
    standing = [o for o in outs if 2.0 <= o.stamp < 4.0]
    assert not any(o.confirmed() for o in standing), "a person standing a while is static structure"
    first = next(o.stamp for o in outs if any(tr.moving for tr in o.tracks))
    assert 4.0 < first < 5.0
    for o in outs:
        if o.stamp > first + 0.5:
            (tr,) = [x for x in o.tracks if x.moving]
            p = person.position(o.stamp)
            assert np.hypot(tr.x - p[0], tr.y - p[1]) < 0.12
