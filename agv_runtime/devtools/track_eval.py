"""Tracking quality on generated worlds: `python -m agv_runtime.devtools.track_eval`.

Each seed generates one case: a 28 x 14 m hall (walls, rack blocks along the long walls, all in
the map), people the map does not know (DynamicObstacle disks of radius 0.2-0.3 m walking at
0.2-1.2 m/s, back and forth, some standing before they walk), static unknown boxes and poles,
and the robot driving at 0-0.5 m/s (straight, on a gentle curve or turning on the spot). The
simulator's ray caster gives LMS111 scans (541 beams, 12 mm range noise) at the true pose; the
tracker gets the pose with a few cm / mrad of noise (white plus a slow drift), one scan per
control period (0.08 s, the robot's). Kinds:

- ``crossing``: 1-3 people crossing the robot's line ahead of it;
- ``headon``: a person walking along the aisle toward the robot (0.6-2 m beside its line) and back;
- ``occlude``: two people on crossing lines at different distances, so the near one hides the far
  one, or passing each other side by side (0.65-1 m apart, centre to centre) on one crossing;
- ``mixed``: any of the above plus a person walking along with the robot;
- ``static``: no people at all, only unknown boxes, poles and a cart (for false moving tracks).

Figures (per kind): position and velocity RMS of the confirmed track matched to each person
(Hungarian, 0.6 m gate; velocity also "steady": the person's velocity unchanged over the last
1 s); time from a person's first visibility (>= min_points beams on it, its centre within
max_range) to a confirmed track; time from its being visible and walking to the first moving
flag; id switches (the matched id changes within 1 s of the last match; later it counts as
``reacquired``); recall (visible person-scans with a matched track, after 1 s of visibility);
moving recall (matched walking person-scans flagged moving, after 1 s); false moving tracks
(distinct ids flagged moving while > 1 m from every person) per minute; seconds of confirmed
tracks near no person and no unknown object per minute; update time p50/p99 (wall clock, so
inflated on a busy host: `agv bench tracking` is the timing benchmark). Tune on seeds < 10000;
the held-out set starts at 10000.

Usage: ``python -m agv_runtime.devtools.track_eval [--seeds 0:100] [--kinds ...] [--jobs 2]
[--set perception.tracking.KEY=VALUE ...] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Optional

import numpy as np
from scipy.optimize import linear_sum_assignment

from agv_runtime.devtools.sim.raycast import LidarModel, cast_circles, simulate_scan
from agv_runtime.devtools.sim.world import BoxObstacle, CircleObstacle, DynamicObstacle, World
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.types import Pose2D

if TYPE_CHECKING:
    from agv_runtime.perception import Track

KINDS = ("crossing", "headon", "occlude", "mixed", "static")
HALL = (28.0, 14.0)
RES = 0.05
PERIOD = 0.08
DURATION = 16.0
MATCH_GATE = 0.6
FALSE_MOVING_DISTANCE = 1.0
SETTLE = 1.0  # s of visibility before recall counts, of steady velocity for "steady"
REACQUIRE_GAP = 1.0  # s: a new id after a person went unmatched this long is not a switch


@dataclass(frozen=True)
class Case:
    """One generated run: the world, the robot's start pose, body speed v (m/s) and turn rate
    omega (rad/s), pose-noise levels (m, rad), kind and seed."""

    seed: int
    kind: str
    world: World
    start: Pose2D
    v: float
    omega: float
    pose_xy_std: float
    pose_theta_std: float
    duration: float = DURATION
    period: float = PERIOD


def hall_map(rng: np.random.Generator) -> GridMap:
    """Walls 0.2 m thick and rack blocks (0.8-1.2 m deep, 2-5 m long) along the long walls."""
    w, h = HALL
    nx, ny = int(round(w / RES)), int(round(h / RES))
    occ = np.zeros((ny, nx), dtype=np.int8)
    wall = int(round(0.2 / RES))
    occ[:wall, :] = occ[-wall:, :] = occ[:, :wall] = occ[:, -wall:] = 100
    for side in (0, 1):
        x = float(rng.uniform(1.0, 3.0))
        while x < w - 3.0:
            length = float(rng.uniform(2.0, 5.0))
            depth = float(rng.uniform(0.8, 1.2))
            i0, i1 = int(x / RES), int(min(x + length, w - 1.0) / RES)
            if side == 0:
                j0, j1 = int(0.6 / RES), int((0.6 + depth) / RES)
            else:
                j0, j1 = int((h - 0.6 - depth) / RES), int((h - 0.6) / RES)
            occ[j0:j1, i0:i1] = 100
            x += length + float(rng.uniform(1.5, 3.5))
    return GridMap(occ, RES, 0.0, 0.0, name="hall")


def _person(rng, a, b, start_time: float = 0.0, speed: Optional[float] = None) -> DynamicObstacle:
    return DynamicObstacle(float(rng.uniform(0.2, 0.3)), ((float(a[0]), float(a[1])), (float(b[0]), float(b[1]))),
                           float(rng.uniform(0.2, 1.2)) if speed is None else float(speed), loop=True,
                           start_time=start_time)


def make_case(seed: int, kind: Optional[str] = None) -> Case:
    """The case of ``seed``; ``kind`` None picks one of the people kinds from the seed."""
    rng = np.random.default_rng([seed, 12])
    if kind is None:
        kind = KINDS[int(rng.integers(0, 4))]
    grid = hall_map(rng)
    w, h = HALL
    y_line = h / 2.0
    motion = int(rng.integers(0, 4))  # 0 standing, 1-2 straight, 3 curve; spinning on the spot below
    v = 0.0 if motion == 0 else float(rng.uniform(0.1, 0.5))
    omega = float(rng.uniform(-0.04, 0.04)) if motion == 3 else 0.0
    if motion == 0 and rng.random() < 0.5:
        omega = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.4))
    start = Pose2D(1.5, y_line + float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.05, 0.05)))
    ahead = start.x + v * DURATION + 1.5  # people cross beyond where the robot gets to
    y_lo, y_hi = 2.3, h - 2.3
    people: list[DynamicObstacle] = []

    def crosser(x: Optional[float] = None, t0: Optional[float] = None) -> DynamicObstacle:
        x = float(rng.uniform(ahead, w - 1.5)) if x is None else x
        a, b = (x, y_lo), (x + float(rng.uniform(-1.5, 1.5)), y_hi)
        if rng.random() < 0.5:
            a, b = b, a
        return _person(rng, a, b, float(rng.uniform(0.0, 4.0)) if t0 is None else t0)

    if kind == "crossing":
        for _ in range(int(rng.integers(1, 4))):
            people.append(crosser())
    elif kind == "headon":
        off = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.6, 2.0))
        people.append(_person(rng, (w - 1.5, y_line + off), (start.x + 2.0, y_line + off), float(rng.uniform(0, 2))))
        if rng.random() < 0.5:
            people.append(crosser())
    elif kind == "occlude":
        near = float(rng.uniform(ahead, min(ahead + 4.0, w - 6.0)))
        far = float(min(near + rng.uniform(1.5, 5.0), w - 1.5))
        if rng.random() < 0.5:  # crossing lines at two depths, the far one hidden at times
            t0 = float(rng.uniform(0.0, 2.0))
            people.append(_person(rng, (near, y_lo), (near, y_hi), t0))
            people.append(_person(rng, (far, y_hi), (far, y_lo), t0 + float(rng.uniform(0.0, 1.5))))
        else:  # passing each other on the same crossing, side by side when they meet
            gap = float(rng.uniform(0.65, 1.0))  # centre to centre: they never overlap
            people.append(_person(rng, (near, y_lo), (near, y_hi)))
            people.append(_person(rng, (near + gap, y_hi), (near + gap, y_lo)))
    elif kind == "mixed":
        people.append(crosser())
        off = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.8, 2.5))
        people.append(_person(rng, (start.x + 1.5, y_line + off), (w - 1.5, y_line + off), float(rng.uniform(0, 3)),
                              speed=max(0.2, v + float(rng.uniform(-0.1, 0.4)))))
        if rng.random() < 0.5:
            people.append(crosser())

    boxes: list[BoxObstacle] = []
    circles: list[CircleObstacle] = []
    n_boxes = int(rng.integers(2, 4)) if kind == "static" else int(rng.integers(0, 2))
    for _ in range(n_boxes):
        side = float(rng.choice([-1.0, 1.0]))
        size = (float(rng.uniform(0.4, 0.7)), float(rng.uniform(0.4, 0.7)))
        boxes.append(BoxObstacle((float(rng.uniform(3.0, w - 2.0)), y_line + side * float(rng.uniform(1.0, 4.0))),
                                 size, float(rng.uniform(0, math.pi))))
    if kind == "static":
        for _ in range(int(rng.integers(1, 4))):
            circles.append(CircleObstacle((float(rng.uniform(3.0, w - 2.0)), float(rng.uniform(y_lo, y_hi))),
                                          float(rng.uniform(0.05, 0.15))))
        boxes.append(BoxObstacle((float(rng.uniform(4.0, w - 2.0)), y_line + float(rng.choice([-2.0, 2.0]))),
                                 (0.8, 0.5), float(rng.uniform(0, math.pi))))
    world = World(grid, tuple(boxes), tuple(circles), tuple(people))
    return Case(seed, kind, world, start, v, omega, pose_xy_std=float(rng.uniform(0.01, 0.03)),
                pose_theta_std=float(rng.uniform(0.001, 0.004)))


def robot_pose(case: Case, t: float) -> Pose2D:
    """The robot's true pose at ``t`` (s): a constant (v, omega) arc from the start."""
    s = case.start
    if abs(case.omega) < 1e-12:
        return Pose2D(s.x + case.v * t * math.cos(s.theta), s.y + case.v * t * math.sin(s.theta), s.theta)
    th = s.theta + case.omega * t
    r = case.v / case.omega
    return Pose2D(s.x + r * (math.sin(th) - math.sin(s.theta)), s.y - r * (math.cos(th) - math.cos(s.theta)), th)


def _velocity(d: DynamicObstacle, t: float, eps: float = 1e-3) -> np.ndarray:
    return (d.position(t + eps) - d.position(max(0.0, t - eps))) / (t + eps - max(0.0, t - eps))


def run_case(case: Case, tracking_cfg) -> dict:
    """Run the tracker through ``case``; per-case sums for :func:`aggregate`."""
    from agv_runtime.perception import MapExplainer, Tracker

    world = case.world
    tracker = Tracker(tracking_cfg, [MapExplainer(world.grid, tracking_cfg.explain_tolerance)])
    model = LidarModel.lms111(noise_std=0.012)
    rng = np.random.default_rng([case.seed, 99])
    people = world.dynamic
    n_p = len(people)
    min_pts = tracking_cfg.min_points
    drift = np.zeros(3)
    alpha = math.exp(-case.period / 2.0)  # slow drift, 2 s correlation time
    sums: dict[str, Any] = {"pos_se": 0.0, "pos_n": 0, "vel_se": 0.0, "vel_n": 0, "vel_steady_se": 0.0, "vel_steady_n": 0,
            "vis_n": 0, "vis_matched": 0, "walk_n": 0, "walk_moving": 0, "id_switches": 0, "reacquired": 0, "confirm_times": [],
            "never_confirmed": 0, "moving_times": [], "false_moving_ids": 0, "false_confirmed_scans": 0, "scans": 0, "update_ms": [],
            "minutes": case.duration / 60.0, "people": n_p}
    first_vis: list[Optional[float]] = [None] * n_p
    confirmed_at: list[Optional[float]] = [None] * n_p
    moving_at: list[Optional[float]] = [None] * n_p
    last_id: list[Optional[int]] = [None] * n_p
    last_seen = [0.0] * n_p
    false_moving: set[int] = set()
    steps = int(round(case.duration / case.period))
    for k in range(steps):
        t = k * case.period
        truth = robot_pose(case, t)
        sim = simulate_scan(world, truth, t, model, rng)
        drift = alpha * drift + math.sqrt(1.0 - alpha * alpha) * rng.normal(0.0, 1.0, 3)
        white = rng.normal(0.0, 1.0, 3)
        sx, st = case.pose_xy_std, case.pose_theta_std
        noisy = Pose2D(truth.x + sx * (drift[0] + white[0]) / math.sqrt(2.0),
                       truth.y + sx * (drift[1] + white[1]) / math.sqrt(2.0),
                       truth.theta + st * (drift[2] + white[2]) / math.sqrt(2.0))
        a = time.perf_counter()
        out = tracker.update(sim.scan, noisy, t)
        sums["update_ms"].append((time.perf_counter() - a) * 1e3)
        sums["scans"] += 1
        tracks = [tr for tr in out.tracks if tr.confirmed]
        pos = np.array([d.position(t) for d in people]).reshape(-1, 2)
        # Visibility: beams whose first hit is this person.
        ang = truth.theta + sim.scan.angles
        vis = np.zeros(n_p, dtype=bool)
        for i, d in enumerate(people):
            di = cast_circles(np.array([[pos[i, 0], pos[i, 1], d.radius]]), truth.x, truth.y, ang)
            with np.errstate(invalid="ignore"):  # inf - inf where neither hits anything
                hits = np.isfinite(di) & (np.abs(di - sim.true_ranges) < 1e-9)
            # The tracker's own range limit applies to the centre.
            in_range = math.hypot(pos[i, 0] - truth.x, pos[i, 1] - truth.y) <= tracking_cfg.max_range
            vis[i] = in_range and int(hits.sum()) >= min_pts
            if vis[i] and first_vis[i] is None:
                first_vis[i] = t
        # Matching confirmed tracks to people.
        match: list[Optional[Track]] = [None] * n_p
        if n_p and tracks:
            txy = np.array([(tr.x, tr.y) for tr in tracks])
            dist = np.hypot(pos[:, None, 0] - txy[None, :, 0], pos[:, None, 1] - txy[None, :, 1])
            rows, cols = linear_sum_assignment(np.where(dist <= MATCH_GATE, dist, 1e6))
            for r, c in zip(rows, cols):
                if dist[r, c] <= MATCH_GATE:
                    match[int(r)] = tracks[c]
        for i, d in enumerate(people):
            tr = match[i]
            if tr is not None and first_vis[i] is not None and confirmed_at[i] is None:
                confirmed_at[i] = t
            if tr is not None and tr.moving and first_vis[i] is not None and moving_at[i] is None:
                moving_at[i] = t
            if tr is not None:
                if last_id[i] is not None and tr.id != last_id[i]:
                    # A new id after a long gap (out of sight or range) is a new sighting.
                    key = "id_switches" if t - last_seen[i] <= REACQUIRE_GAP else "reacquired"
                    sums[key] += 1
                last_id[i] = tr.id
                last_seen[i] = t
            if not vis[i]:
                continue
            seen_from = first_vis[i]
            settled = seen_from is not None and t - seen_from >= SETTLE
            if settled:
                sums["vis_n"] += 1
                sums["vis_matched"] += tr is not None
            if tr is None:
                continue
            e = math.hypot(tr.x - pos[i, 0], tr.y - pos[i, 1])
            sums["pos_se"] += e * e
            sums["pos_n"] += 1
            vt = _velocity(d, t)
            ev = math.hypot(tr.vx - vt[0], tr.vy - vt[1])
            sums["vel_se"] += ev * ev
            sums["vel_n"] += 1
            walking = float(np.hypot(*vt)) > 0.15
            steady = _steady(d, t)
            if steady:
                sums["vel_steady_se"] += ev * ev
                sums["vel_steady_n"] += 1
            if walking and settled and steady:
                sums["walk_n"] += 1
                sums["walk_moving"] += tr.moving
        matched_ids = {m.id for m in match if m is not None}
        for tr in tracks:
            if tr.id in matched_ids:
                continue
            near = n_p and float(np.min(np.hypot(pos[:, 0] - tr.x, pos[:, 1] - tr.y))) <= FALSE_MOVING_DISTANCE
            if tr.moving and not near:
                false_moving.add(tr.id)
            if n_p and not near and not _near_static(world, tr):
                sums["false_confirmed_scans"] += 1
    for i in range(n_p):
        seen_at, confirmed, moved = first_vis[i], confirmed_at[i], moving_at[i]
        if seen_at is None:
            continue
        if confirmed is None:
            sums["never_confirmed"] += 1
        else:
            sums["confirm_times"].append(confirmed - seen_at)
        # From when the person was both visible and walking to the track's first moving flag.
        walk_from = max(seen_at, people[i].start_time)
        if moved is not None and walk_from <= moved:
            sums["moving_times"].append(moved - walk_from)
    sums["false_moving_ids"] = len(false_moving)
    return sums


def _steady(d: DynamicObstacle, t: float) -> bool:
    """The person has kept one velocity over [t - SETTLE, t] (no turn-around, not waiting)."""
    ts = np.linspace(max(0.0, t - SETTLE), t, 6)
    v = np.array([_velocity(d, s) for s in ts])
    return bool(np.allclose(v, v[-1], atol=1e-6)) and t - SETTLE >= d.start_time


def _near_static(world: World, tr, margin: float = 0.6) -> bool:
    for b in world.boxes:
        if math.hypot(tr.x - b.center[0], tr.y - b.center[1]) <= margin + 0.5 * math.hypot(*b.size):
            return True
    for c in world.circles:
        if math.hypot(tr.x - c.center[0], tr.y - c.center[1]) <= margin + c.radius:
            return True
    return False


def aggregate(results: Sequence[dict]) -> dict:
    """Figures over many cases (see the module doc)."""
    tot = {k: sum(r[k] for r in results) for k in ("pos_se", "pos_n", "vel_se", "vel_n", "vel_steady_se",
                                                  "vel_steady_n", "vis_n", "vis_matched", "walk_n", "walk_moving",
                                                  "id_switches", "reacquired", "never_confirmed", "false_moving_ids",
                                                  "false_confirmed_scans", "scans", "minutes", "people")}
    ct = np.array([x for r in results for x in r["confirm_times"]])
    mt = np.array([x for r in results for x in r["moving_times"]])
    ms = np.array([x for r in results for x in r["update_ms"]])

    def rms(se, n):
        return round(math.sqrt(se / n), 4) if n else None

    people_cases = [r for r in results if r["people"]]
    return {
        "cases": len(results),
        "people": tot["people"],
        "position_rms_m": rms(tot["pos_se"], tot["pos_n"]),
        "velocity_rms_mps": rms(tot["vel_se"], tot["vel_n"]),
        "velocity_rms_steady_mps": rms(tot["vel_steady_se"], tot["vel_steady_n"]),
        "time_to_confirm_s": None if ct.size == 0 else {"mean": round(float(ct.mean()), 3),
                                                        "p90": round(float(np.percentile(ct, 90)), 3),
                                                        "max": round(float(ct.max()), 3)},
        "never_confirmed": tot["never_confirmed"],
        "time_to_moving_s": None if mt.size == 0 else {"mean": round(float(mt.mean()), 3),
                                                       "p90": round(float(np.percentile(mt, 90)), 3)},
        "id_switches": tot["id_switches"],
        "reacquired": tot["reacquired"],
        "id_switches_per_person_minute": (
            round(tot["id_switches"] / max(1e-9, sum(r["people"] * r["minutes"] for r in people_cases)), 4)
            if people_cases else None),
        "recall": round(tot["vis_matched"] / tot["vis_n"], 4) if tot["vis_n"] else None,
        "moving_recall": round(tot["walk_moving"] / tot["walk_n"], 4) if tot["walk_n"] else None,
        "false_moving_tracks_per_min": round(tot["false_moving_ids"] / max(1e-9, tot["minutes"]), 4),
        "false_confirmed_track_seconds_per_min": round(tot["false_confirmed_scans"] * PERIOD / max(1e-9, tot["minutes"]), 4),
        "update_ms": {"p50": round(float(np.percentile(ms, 50)), 4), "p99": round(float(np.percentile(ms, 99)), 4)},
    }


def _run_one(args) -> dict:
    seed, kind, overrides = args
    from agv_runtime.config import load_config

    cfg = load_config(None, overrides).perception.tracking
    return run_case(make_case(seed, kind), cfg)


def evaluate(seeds: Sequence[int], kinds: Sequence[str], overrides: Sequence[str] = (), jobs: int = 1) -> dict:
    """Figures per kind over ``seeds`` (each seed gives one case per kind) and for all people
    kinds together."""
    work = [(s, k, tuple(overrides)) for k in kinds for s in seeds]
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as ex:
            res = list(ex.map(_run_one, work, chunksize=4))
    else:
        res = [_run_one(w) for w in work]
    by_kind = {k: [r for (s, kk, _), r in zip(work, res) if kk == k] for k in kinds}
    out = {k: aggregate(v) for k, v in by_kind.items()}
    people = [r for (s, kk, _), r in zip(work, res) if kk != "static"]
    if people and len(kinds) > 1:
        out["people_all"] = aggregate(people)
    return out


def _seed_range(text: str) -> range:
    a, _, b = text.partition(":")
    return range(int(a), int(b)) if b else range(int(a), int(a) + 1)


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m agv_runtime.devtools.track_eval", description=__doc__.split("\n")[0])
    p.add_argument("--seeds", default="0:40", help="A:B (tune below 10000, held out from 10000)")
    p.add_argument("--kinds", nargs="+", default=list(KINDS), choices=KINDS)
    p.add_argument("--set", dest="overrides", action="append", default=[], help="config override, e.g. "
                   "perception.tracking.moving_speed=0.2")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    from agv_runtime.config import ConfigError, load_config

    try:
        load_config(None, a.overrides)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    res = evaluate(list(_seed_range(a.seeds)), a.kinds, a.overrides, a.jobs)
    res["seeds"] = a.seeds
    res["overrides"] = a.overrides
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    if a.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
