"""`agv bench-nav --family F`: generate worlds and run them in fast mode, in worker processes.

World k of a family is seed ``S + k`` (agv_runtime.devtools.worlds.generate_world, deterministic).
Each world is one task for a pool of ``jobs`` worker processes: the worker generates the world
once, builds its scenario and config exactly as `agv sim --fast --scenario <exported file>`
does (the world's scenario ``set:`` on top of ``--config`` and ``--set``) and runs
agv_runtime.devtools.sim.fast.run_scenario_core for each of the world's planners. Rows come
back in any order and are sorted by (family, seed, planner), so the result does not depend on
``jobs`` (apart from wall and CPU times).
"""

from __future__ import annotations

import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from agv_runtime.devtools.worlds import FAMILIES

HELD_OUT = 10000  # seeds from here on are the held-out split; below it, the tune split


def split_of(seed: int) -> str:
    return "held_out" if seed >= HELD_OUT else "tune"


def world_config(world, config, overrides):
    """The runtime Config a world runs with (see agv_runtime.devtools.sim.scenario.scenario_config)."""
    from agv_runtime.devtools.sim.cli import DEFAULT_CONFIG
    from agv_runtime.devtools.sim.scenario import scenario_config

    return scenario_config(world.scenario(), config or DEFAULT_CONFIG, list(overrides))


def run_task(task: tuple) -> list[dict]:
    """One world, every planner of the task -> their report rows (see :func:`row`)."""
    family, seed, planners, config, overrides, export_dir = task
    from agv_runtime.devtools.sim.fast import run_scenario_core
    from agv_runtime.devtools.worlds import generate_world

    c0 = time.process_time()
    world = generate_world(family, seed)
    gen_cpu = time.process_time() - c0
    if export_dir is not None:
        from agv_runtime.devtools.worlds.export import export_world

        export_world(world, Path(export_dir))
    cfg = world_config(world, config, overrides)
    rows = []
    for planner in planners:
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_scenario_core(world.scenario(), cfg, world.grid, planner)
        out = row(world, cfg, planner, res, time.perf_counter() - t0)
        out["cpu_s"] = round(time.process_time() - c0, 2)
        out["generate_cpu_s"] = round(gen_cpu, 2)
        rows.append(out)
    return rows


def row(world, cfg, planner: str, res, wall_s: float) -> dict:
    """The report of one run. ``ok``: reached without contact; ``end``: how the run ended
    (reached, collision, time_limit, goal_rejected, wrong_arrival, failed, ...);
    ``failure_reason``: the runtime's reason where it gave one; ``collision_moving``: the
    collision split (None without a collision); ``optimal_s``: optimal path / robot.v_max;
    ``time_ratio``: time_s / optimal_s for a run that got there (None otherwise); ``wall_s`` /
    ``cpu_s``: the run's wall-clock and CPU seconds (the only figures that vary)."""
    s = res.summary
    ex = s.extra
    optimal = world.optimal_length_m / float(cfg.robot.v_max)
    contact = ex.get("contact")
    ok = bool(s.reached and not s.collision)
    keep = ("variant", "layout", "level", "people")
    return {
        "family": world.family, "seed": world.seed, "world": world.name, "split": split_of(world.seed),
        "planner": planner, "ok": ok, "end": ex["end"], "failure_reason": ex.get("failure_reason", ""),
        "collision": bool(s.collision), "collision_moving": ex.get("collision_moving"),
        "contact": None if contact is None else _contact(contact, world.params),
        "time_s": round(s.time_s, 2), "optimal_s": round(optimal, 2),
        "time_ratio": round(s.time_s / optimal, 3) if ok and optimal > 0 else None,
        "time_limit_s": world.time_limit, "path_m": round(s.path_length_m, 2),
        "clear_m": round(s.min_clearance_m, 3) if math.isfinite(s.min_clearance_m) else None,
        "replans": s.replans, "stops": s.stop_events, "static": world.static, "radius": world.robot_radius,
        "attempt": world.attempt, "params": {k: world.params[k] for k in keep if k in world.params},
        "wall_s": round(wall_s, 2),
    }


def _contact(contact: dict, params: dict) -> dict:
    """The contact's figures for a row; with a moving obstacle, its index in the world's moving
    obstacles (``dynamic``) and, where the family names them (people), its behaviour (``person``)."""
    out = {k: contact.get(k) for k in ("t", "true_v", "cmd_v", "hit", "moving", "bearing", "from_behind", "dynamic")}
    kinds = params.get("people")
    k = contact.get("dynamic", -1)
    out["person"] = None
    if contact.get("hit") == "dynamic" and isinstance(kinds, (list, tuple)) and 0 <= k < len(kinds):
        out["person"] = kinds[k]
    return out


def tasks_for(families, count: int, seed: int, planners, baseline_worlds: int | None, config, overrides,
              export_dir) -> list[tuple]:
    """One task per world, world-major (the worlds with the most planners come first): world k
    of each family is seed + k; the baselines (every planner but hybrid) run only on the first
    ``baseline_worlds`` worlds of each family (None = all)."""
    out = []
    for k in range(count):
        for family in families:
            mine = tuple(p for p in planners if p == "hybrid" or baseline_worlds is None or k < baseline_worlds)
            if mine:
                out.append((family, seed + k, mine, config, tuple(overrides), export_dir))
    return out


def _warm() -> None:
    """Import and load the compiled code once in the parent, so forked workers start warm."""
    from agv_runtime.devtools.sim import fast  # noqa: F401
    from agv_runtime.devtools.worlds import generate_world

    generate_world("doors", 0)


def run_all(tasks: list[tuple], jobs: int, progress=None) -> list[dict]:
    """Run ``tasks`` on ``jobs`` worker processes (1: in this process); rows sorted by
    (family order, seed, planner order as given)."""
    rows: list[dict] = []
    total = sum(len(t[2]) for t in tasks)
    if jobs <= 1:
        for t in tasks:
            for r in run_task(t):
                rows.append(r)
                if progress is not None:
                    progress(r, len(rows), total)
    else:
        import multiprocessing as mp

        _warm()
        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            futures = {pool.submit(run_task, t): t for t in tasks}
            for fut in as_completed(futures):
                try:
                    done = fut.result()
                except Exception as exc:  # a generator or runner bug: name the world, stop
                    family, seed = futures[fut][:2]
                    for f in futures:
                        f.cancel()
                    raise RuntimeError(f"{family} seed {seed}: {type(exc).__name__}: {exc}") from exc
                for r in done:
                    rows.append(r)
                    if progress is not None:
                        progress(r, len(rows), total)
    order = {p: k for k, p in enumerate(dict.fromkeys(p for t in tasks for p in t[2]))}
    fam = {f: k for k, f in enumerate(FAMILIES)}
    rows.sort(key=lambda r: (fam[r["family"]], r["seed"], order[r["planner"]]))
    return rows


def default_jobs() -> int:
    return os.cpu_count() or 1


def stderr_progress(row: dict, done: int, total: int) -> None:
    verdict = "ok" if row["ok"] else row["end"]
    print(f"  [{done}/{total}] {row['world']} / {row['planner']}: {verdict} ({row['wall_s']:.1f} s)",
          file=sys.stderr, flush=True)
