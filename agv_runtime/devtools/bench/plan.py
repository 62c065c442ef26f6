"""`agv bench plan`: risk map and safe A* timing, peak memory and GIL stalls.

Cases (each in its own subprocess, so peak memory is per case):
- warehouse maps of 1000², 2000² and 4000² cells at 0.05 m (``agv_runtime.devtools.maps.generate.warehouse``),
  start (2, 2) m -> goal (W - 5, H - 5) m: risk-map build and plan (A* + key points);
- a 2000² random-risk grid (R ~ U[0, 1), no obstacles; the hard case for a Manhattan H),
  (0, 0) -> (1999, 1999), the compiled A* alone;
- the plain heapq A* on the same 1000² warehouse risk map, in the same subprocess as the
  compiled one, with the costs cross-checked;
- GIL stalls, two probes, each run alone (baseline), beside a pure compiled ``nogil`` busy loop
  (CPU-contention control: no GIL held, one core busy) and beside the planner jobs, in a worker
  thread:
  * a tight Python ticker thread (``time.sleep(0.5 ms)`` per tick): its longest gap beyond the
    sleep is the longest time it could not get the GIL (or a CPU). ``excess_over_cpu_ms`` = the
    job's worst gap minus the busy-loop control's worst gap, i.e. what the planner's own GIL holds
    add beyond machine contention;
  * an asyncio loop ticking every 10 ms with the plans in ``run_in_executor`` (the runtime's
    pattern): worst lateness, and its excess over the loop alone.
  A GIL-holding control (the same search compiled without ``nogil``) must show a stall of about
  its run time, which proves the probes see a GIL holder.

Peak memory is the growth of the process's peak RSS over the phase (``/proc/self/clear_refs``
resets the peak before each phase; VmHWM is read after it). Times are medians of ``--repeats``
runs, wall clock, milliseconds. Figures are noisy on a shared 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import TypeVar


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per case (median), default 5")
    parser.add_argument("--sizes", default="1000,2000,4000", help="warehouse sizes in cells (comma list)")
    parser.add_argument("--case", help=argparse.SUPPRESS)  # internal: run one case in this process


def run(args: argparse.Namespace) -> dict:
    if args.case:
        return _run_case(args.case, args.repeats)
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    cases = [f"warehouse:{n}" for n in sizes] + ["random:2000", "heapq:1000", "gil:2000"]
    results = {}
    for case in cases:
        results[case] = _subprocess(case, args.repeats if not case.startswith("heapq") else max(1, min(3, args.repeats)))
    table = []
    for n in sizes:
        r = results[f"warehouse:{n}"]
        table.append({"case": f"warehouse {n}x{n}", "risk_ms": r["risk_ms"], "plan_ms": r["plan_ms"],
                      "astar_ms": r["astar_ms"], "expanded": r["expanded"], "risk_peak_mb": r["risk_peak_mb"],
                      "plan_peak_mb": r["plan_peak_mb"]})
    rr = results["random:2000"]
    table.append({"case": "random-risk 2000x2000", "risk_ms": None, "plan_ms": rr["astar_ms"], "astar_ms": rr["astar_ms"],
                  "expanded": rr["expanded"], "risk_peak_mb": None, "plan_peak_mb": rr["plan_peak_mb"]})
    hq = results["heapq:1000"]
    table.append({"case": "heapq A* warehouse 1000x1000", "risk_ms": None, "plan_ms": hq["heapq_ms"],
                  "astar_ms": hq["heapq_ms"], "expanded": hq["heapq_expanded"], "risk_peak_mb": None,
                  "plan_peak_mb": hq["heapq_peak_mb"]})
    return {
        "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]},
        "table": table,
        "heapq_speedup_1000": hq["speedup"],
        "heapq_cost_equal": hq["cost_equal"],
        "gil": results["gil:2000"],
        "cases": results,
    }


def _subprocess(case: str, repeats: int) -> dict:
    cmd = [sys.executable, "-m", "agv_runtime.devtools.bench.plan", "--case", case, "--repeats", str(repeats)]
    # A fixed mmap threshold makes glibc return big freed blocks to the OS, so a phase's peak RSS
    # is not hidden by memory an earlier phase freed but kept resident.
    env = dict(os.environ, MALLOC_MMAP_THRESHOLD_="131072", MALLOC_TRIM_THRESHOLD_="131072")
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"bench case {case} failed: {last}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------- in the subprocess


def _reset_peak() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _rss_mb(field: str) -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


class _Peak:
    """Peak RSS growth (MB) over a ``with`` block."""

    def __enter__(self):
        _reset_peak()
        self.base = _rss_mb("VmRSS")
        return self

    def __exit__(self, *exc):
        self.mb = max(0.0, _rss_mb("VmHWM") - self.base)
        return False


_T = TypeVar("_T")


def _median_ms(fn: Callable[[], _T], repeats: int) -> tuple[float, _T]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), out


def _warehouse_planner(n: int):
    import numpy as np  # noqa: F401

    from agv_runtime.config.sections.planner_global import GlobalPlannerConfig
    from agv_runtime.devtools.maps.generate import warehouse
    from agv_runtime.planning.global_planner import GlobalPlanner

    grid = warehouse(n * 0.05, n * 0.05, 0.05, name=f"warehouse{n}")
    cfg = GlobalPlannerConfig()
    return grid, cfg, GlobalPlanner, (2.0, 2.0), (n * 0.05 - 5.0, n * 0.05 - 5.0)


def _run_case(case: str, repeats: int) -> dict:
    import numpy as np

    from agv_runtime.planning import astar as astar_mod
    from agv_runtime.planning.global_planner import warm_up
    from agv_runtime.planning.risk import build_risk_map

    warm_up()
    kind, _, size = case.partition(":")
    n = int(size)
    if kind == "warehouse":
        grid, cfg, GlobalPlanner, start, goal = _warehouse_planner(n)
        with _Peak() as p_risk:
            risk_ms, rm = _median_ms(lambda: build_risk_map(grid, 0.25, cfg, use_cache=False), repeats)
        planner = GlobalPlanner(grid, 0.25, cfg)
        with _Peak() as p_plan:
            plan_ms, plan = _median_ms(lambda: planner.plan(start, goal), repeats)
        s = (int(plan.path_cells[0, 0]), int(plan.path_cells[0, 1]))
        g = (int(plan.path_cells[-1, 0]), int(plan.path_cells[-1, 1]))
        astar_ms, _ = _median_ms(lambda: astar_mod.astar(planner.risk_map.risk, s, g), repeats)
        return {"cells": n * n, "risk_ms": risk_ms, "plan_ms": plan_ms, "astar_ms": astar_ms,
                "expanded": plan.expanded, "path_cells": int(plan.path_cells.shape[0]),
                "key_points": int(len(plan.key_point_indices)), "cost": plan.cost,
                "blocked_fraction": float(rm.cspace.mean()),
                "risk_peak_mb": p_risk.mb, "plan_peak_mb": p_plan.mb}
    if kind == "random":
        risk = np.random.default_rng(1).random((n, n))
        with _Peak() as p_plan:
            ms, res = _median_ms(lambda: astar_mod.astar(risk, (0, 0), (n - 1, n - 1)), repeats)
        return {"cells": n * n, "astar_ms": ms, "expanded": res.expanded, "cost": res.cost,
                "plan_peak_mb": p_plan.mb}
    if kind == "heapq":
        grid, cfg, GlobalPlanner, start, goal = _warehouse_planner(n)
        planner = GlobalPlanner(grid, 0.25, cfg)
        plan = planner.plan(start, goal)
        s = (int(plan.path_cells[0, 0]), int(plan.path_cells[0, 1]))
        g = (int(plan.path_cells[-1, 0]), int(plan.path_cells[-1, 1]))
        risk = planner.risk_map.risk
        fast_ms, fast = _median_ms(lambda: astar_mod.astar(risk, s, g), max(repeats, 3))
        with _Peak() as p:
            ref_ms, ref = _median_ms(lambda: astar_mod.astar_reference(risk, s, g), repeats)
        return {"cells": n * n, "compiled_ms": fast_ms, "heapq_ms": ref_ms, "speedup": ref_ms / fast_ms,
                "heapq_expanded": ref.expanded, "compiled_expanded": fast.expanded,
                "cost_equal": bool(abs(ref.cost - fast.cost) <= 1e-9 * max(1.0, abs(ref.cost))),
                "heapq_peak_mb": p.mb}
    if kind == "gil":
        return _gil_case(n, repeats)
    raise SystemExit(f"unknown bench case {case!r}")


def _gil_case(n: int, repeats: int) -> dict:
    """Worst GIL/CPU stalls of a Python ticker thread and an asyncio loop while plans run."""
    import asyncio
    import threading

    import numpy as np
    from numba import njit

    from agv_runtime.planning import astar as astar_mod

    grid, cfg, GlobalPlanner, start, goal = _warehouse_planner(n)
    planner = GlobalPlanner(grid, 0.25, cfg)
    obstacles = np.array([[x, 20.0] for x in np.arange(40.0, 60.0, 0.05)])  # a fresh wall for the replan
    risk = np.random.default_rng(1).random((n, n))
    plan = planner.plan(start, goal)
    s = tuple(int(v) for v in plan.path_cells[0])
    g = tuple(int(v) for v in plan.path_cells[-1])
    wh_risk = planner.risk_map.risk

    # GIL-holding control: the same search compiled without nogil.
    holding_search = njit(astar_mod._search.py_func)
    astar_mod.astar_core(wh_risk, s[0], s[1], g[0], g[1], 0, search=holding_search)  # compile now

    @njit(nogil=True)
    def spin(iters):  # CPU-contention control: pure compiled work, never holds the GIL
        x = 0.0
        for i in range(iters):
            x += np.sqrt(i + x * 1e-9)
        return x

    spin(10)
    t0 = time.perf_counter()
    spin(20_000_000)
    iters = int(20_000_000 * 1.0 / max(1e-3, time.perf_counter() - t0))  # about 1 s a run, as long as the slowest job

    jobs = {
        "cpu_control_nogil_busy_loop": lambda: spin(iters),
        "control_astar_holding_gil": lambda: astar_mod.astar_core(wh_risk, s[0], s[1], g[0], g[1], 0,
                                                                  search=holding_search),
        "plan_warehouse": lambda: planner.plan(start, goal),
        "replan_extra_obstacles": lambda: planner.plan(start, goal, extra_obstacles_xy=obstacles),
        "astar_random_risk": lambda: astar_mod.astar(risk, (0, 0), (n - 1, n - 1)),
    }

    def thread_probe(job) -> dict:
        sleep_s = 0.0005
        gaps: list[float] = []
        stop = threading.Event()

        def tick():
            last = time.perf_counter()
            while not stop.is_set():
                time.sleep(sleep_s)
                now = time.perf_counter()
                gaps.append((now - last - sleep_s) * 1e3)
                last = now

        ticker = threading.Thread(target=tick, daemon=True)
        ticker.start()
        time.sleep(0.05)
        del gaps[:]
        t0 = time.perf_counter()
        if job is None:
            time.sleep(0.3 * repeats)
        else:
            worker = threading.Thread(target=lambda: [job() for _ in range(repeats)])
            worker.start()
            worker.join()
        busy = (time.perf_counter() - t0) * 1e3
        stop.set()
        ticker.join()
        return {"max_gap_ms": max(gaps), "p99_gap_ms": float(np.percentile(gaps, 99)), "ticks": len(gaps),
                "busy_ms": busy}

    async def ticker(stop: asyncio.Event, late: list[float]) -> None:
        period = 0.010
        loop = asyncio.get_running_loop()
        next_t = loop.time() + period
        while not stop.is_set():
            await asyncio.sleep(max(0.0, next_t - loop.time()))
            late.append((loop.time() - next_t) * 1e3)
            next_t += period

    async def measure(job) -> dict:
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        late: list[float] = []
        task = asyncio.create_task(ticker(stop, late))
        await asyncio.sleep(0.05)
        late.clear()
        t0 = time.perf_counter()
        for _ in range(repeats):
            if job is None:
                await asyncio.sleep(0.3)
            else:
                await loop.run_in_executor(None, job)
        busy = (time.perf_counter() - t0) * 1e3
        stop.set()
        await task
        return {"max_late_ms": max(late), "p99_late_ms": float(np.percentile(late, 99)), "ticks": len(late),
                "busy_ms": busy}

    async def asyncio_main() -> dict:
        out = {"idle": await measure(None)}
        for name, job in jobs.items():
            out[name] = await measure(job)
        return out

    thread = {"idle": thread_probe(None)}
    for name, job in jobs.items():
        thread[name] = thread_probe(job)
    cpu = thread["cpu_control_nogil_busy_loop"]["max_gap_ms"]
    for r in thread.values():
        r["excess_over_cpu_ms"] = r["max_gap_ms"] - cpu
    loop_out = asyncio.run(asyncio_main())
    idle = loop_out["idle"]["max_late_ms"]
    for r in loop_out.values():
        r["excess_over_idle_ms"] = r["max_late_ms"] - idle
    return {"thread_ticker": thread, "asyncio_loop": loop_out}


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    ns = parser.parse_args()
    if not ns.case:
        raise SystemExit("use `agv bench plan`")
    print(json.dumps(_run_case(ns.case, ns.repeats)))
