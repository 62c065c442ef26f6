"""`agv bench-nav [--json] [--scenarios ...] [--planners ...]`: the navigation benchmark.

Runs every scenario of config/scenarios/ (or the ones named) in fast mode
(agv_runtime.devtools.sim.fast.run_core: the runtime's RuntimeCore tick against the simulated world) once per
planner: the hybrid planner and the two baselines (raw safe-A* path + pure pursuit, and a
classic DWA on the same path), all three inside the same RuntimeCore, so the pose estimator,
safety supervisor and kinematics are identical. Prints a table of success, time, path length,
minimum clearance, pose error (RMS, max), replans and safety stop events per scenario and
planner, or one JSON object; below it, per planner, the stop events and the minimum clearance
over the static scenarios (no moving obstacle), where a well-tuned planner never triggers its
own protective stop. Deterministic apart from the wall-clock column.
"""

from __future__ import annotations

import argparse
import json
import time

from agv_runtime.cli import CliError, add_config_arguments
from agv_runtime.devtools.sim.baselines import PLANNERS

COLUMNS = ("scenario", "planner", "ok", "time_s", "path_m", "clear_m", "pose_rms_m", "pose_max_m",
           "replans", "stops", "end")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--scenarios", nargs="+", metavar="S", help="scenario names or files (default: the suite)")
    parser.add_argument("--planners", nargs="+", choices=PLANNERS, default=list(PLANNERS),
                        help="planners to run (default: all three)")
    add_config_arguments(parser)


def suite() -> list[str]:
    """Every scenario in config/scenarios/ except the demo, sorted."""
    from agv_runtime.devtools.sim.cli import DEMO, SCENARIO_DIR

    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml") if p.stem != DEMO)


def bench(scenarios, planners, config=None, overrides=(), progress=None) -> dict:
    """Run the benchmark; returns {"rows": [...], "totals": {...}}."""
    from agv_runtime.devtools.sim.cli import DEFAULT_CONFIG, resolve_scenario
    from agv_runtime.devtools.sim.fast import run_scenario_core
    from agv_runtime.devtools.sim.scenario import ScenarioError, load_scenario, load_scenario_map, scenario_config

    rows = []
    for name in scenarios:
        try:
            scn = load_scenario(resolve_scenario(name))
            cfg = scenario_config(scn, config or DEFAULT_CONFIG, overrides)
            grid = load_scenario_map(scn)
        except ScenarioError as exc:
            raise CliError(str(exc)) from None
        for planner in planners:
            w = time.perf_counter()
            res = run_scenario_core(scn, cfg, grid, planner)
            s = res.summary
            ex = s.extra
            row = {"scenario": scn.name, "planner": planner, "ok": bool(s.reached and not s.collision),
                   "time_s": round(s.time_s, 2), "path_m": round(s.path_length_m, 2),
                   "clear_m": round(s.min_clearance_m, 3), "pose_rms_m": round(ex["pose_rms_m"], 3),
                   "pose_max_m": round(ex["pose_max_m"], 3), "replans": s.replans, "stops": s.stop_events,
                   "end": ex["end"], "collision": s.collision, "localization": ex["localization"],
                   "slowed_ticks": ex["field_slowdown_ticks"],
                   "static": not scn.dynamic,
                   "wall_s": round(time.perf_counter() - w, 2)}
            rows.append(row)
            if progress is not None:
                progress(row)
    totals = {p: f"{sum(r['ok'] for r in rows if r['planner'] == p)}/{sum(r['planner'] == p for r in rows)}"
              for p in planners}
    static = {}
    for p in planners:
        mine = [r for r in rows if r["planner"] == p and r["static"]]
        static[p] = {"scenarios": len(mine), "stop_events": sum(r["stops"] for r in mine),
                     "min_clearance_m": min((r["clear_m"] for r in mine), default=None)}
    return {"rows": rows, "success": totals, "static": static}


def format_table(result: dict) -> str:
    rows = result["rows"]
    cells = [list(COLUMNS)] + [[_fmt(r[c]) for c in COLUMNS] for r in rows]
    widths = [max(len(row[k]) for row in cells) for k in range(len(COLUMNS))]
    lines = [" | ".join(v.ljust(widths[k]) for k, v in enumerate(row)) for row in cells]
    lines.insert(1, "-+-".join("-" * w for w in widths))
    lines.append("success: " + ", ".join(f"{p} {v}" for p, v in result["success"].items()))
    parts = [f"{p} {v['stop_events']} stops, min clearance {_fmt(v['min_clearance_m'])} m"
             for p, v in result.get("static", {}).items() if v["scenarios"]]
    if parts:
        lines.append("static scenarios: " + "; ".join(parts))
    return "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"
    return str(v)


def run(args: argparse.Namespace) -> int:
    import sys

    names = args.scenarios or suite()
    progress = None
    if not args.json and sys.stderr.isatty():
        def progress(row):
            print(f"  {row['scenario']} / {row['planner']}: {'ok' if row['ok'] else row['end']}", file=sys.stderr)
    result = bench(names, args.planners, args.config, args.overrides, progress)
    if args.json:
        print(json.dumps(result))
    else:
        print(format_table(result))
    return 0
