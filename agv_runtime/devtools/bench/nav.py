"""`agv bench-nav`: the navigation benchmark, on the scenario suite or on generated worlds.

``--family F`` (warehouse, people, clutter, detour, doors or all): generated worlds, world k of
a family from seed ``--seed`` + k, run in worker processes (see nav_worlds and nav_report);
``--export DIR`` writes each world as a scenario file that `agv sim --fast` reproduces. Without
``--family``, the fixed suite as before:

Runs every scenario of config/scenarios/ (or the ones named) in fast mode
(agv_runtime.devtools.sim.fast.run_core: the runtime's RuntimeCore tick against the simulated world) once per
planner: the hybrid planner and the two baselines (raw safe-A* path + pure pursuit, and
move_base + a textbook DWA, see agv_runtime.devtools.sim.baselines.DwaFollower), all three inside
the same RuntimeCore, so the pose estimator,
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
from agv_runtime.devtools.worlds import FAMILIES

COLUMNS = ("scenario", "planner", "ok", "time_s", "path_m", "clear_m", "pose_rms_m", "pose_max_m",
           "replans", "stops", "end")


FAMILY_CHOICES = (*FAMILIES, "all")
DEFAULT_COUNT = 40  # worlds per family: --family all runs 5 x 40 = 200
# Per family, the baselines run on the first this many worlds: the default run (5 x 40 worlds)
# fits 15 min on 2 cores only so (README "agv bench-nav --family": the DWA baseline costs
# ~3x the hybrid per run).
DEFAULT_BASELINE_WORLDS = 16


def add_arguments(parser: argparse.ArgumentParser) -> None:
    _one_line_errors(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--scenarios", nargs="+", metavar="S", help="scenario names or files (default: the suite)")
    parser.add_argument("--planners", nargs="+", choices=PLANNERS, default=list(PLANNERS),
                        help="planners to run (default: all three)")
    parser.add_argument("--family", choices=FAMILY_CHOICES, metavar="F",
                        help=f"generated worlds of one family or all: {', '.join(FAMILY_CHOICES)}")
    parser.add_argument("--count", type=int, metavar="N",
                        help=f"worlds per family (default {DEFAULT_COUNT})")
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="world k of a family is seed S + k (default 0; >= 10000: held-out seeds)")
    parser.add_argument("--jobs", type=int, default=None, metavar="J",
                        help="worker processes (default: os.cpu_count())")
    parser.add_argument("--baseline-worlds", type=int, default=None, metavar="M",
                        help=f"run the baselines only on the first M worlds of each family (-1: all; default "
                             f"{DEFAULT_BASELINE_WORLDS} when the hybrid planner runs too, else all)")
    parser.add_argument("--export", metavar="DIR", help="write each world as DIR/<name>.yaml + DIR/maps/")
    parser.add_argument("--rows", action="store_true", help="text output: also one line per run")
    add_config_arguments(parser, default="the shipped sim.yaml, `agv config path sim.yaml`")


def _one_line_errors(parser: argparse.ArgumentParser) -> None:
    """A bad argument is one line on stderr and exit code 2 (argparse also prints the usage)."""

    def error(message: str):
        parser.exit(2, f"{parser.prog}: error: {message} (see --help)\n")

    parser.error = error  # type: ignore[method-assign]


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

    if args.family is not None:
        return run_families(args)
    for flag, value in (("--count", args.count), ("--export", args.export), ("--jobs", args.jobs)):
        if value is not None:
            raise CliError(f"{flag} needs --family (the suite mode runs the fixed scenarios)")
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


def family_bench(families, count: int, seed: int, planners, jobs: int, baseline_worlds: int | None = None,
                 config=None, overrides=(), export_dir=None, progress=None) -> dict:
    """Generate and run ``count`` worlds of each of ``families`` from ``seed``; the result object
    of `agv bench-nav --family ... --json` (see the README)."""
    from agv_runtime.devtools.bench import nav_report, nav_worlds

    tasks = nav_worlds.tasks_for(families, count, seed, planners, baseline_worlds, config, overrides, export_dir)
    t0 = time.perf_counter()
    rows = nav_worlds.run_all(tasks, jobs, progress)
    wall = time.perf_counter() - t0
    return {"mode": "families", "families": list(families), "count": count, "seed": seed,
            "seeds": [seed, seed + count - 1], "planners": list(planners),
            "baseline_worlds": baseline_worlds, "config": None if config is None else str(config),
            "overrides": list(overrides), "jobs": jobs, "wall_s": round(wall, 1),
            "cpu_s": round(sum(r.get("cpu_s", 0.0) for r in rows), 1),
            "summary": nav_report.report(rows, planners), "rows": rows}


def run_families(args: argparse.Namespace) -> int:
    import sys

    from agv_runtime.config import ConfigError
    from agv_runtime.devtools.bench import nav_report, nav_worlds

    if args.scenarios:
        raise CliError("give either --family or --scenarios, not both")
    count = DEFAULT_COUNT if args.count is None else args.count
    jobs = nav_worlds.default_jobs() if args.jobs is None else args.jobs
    if count < 1:
        raise CliError(f"--count must be at least 1, got {count}")
    if jobs < 1:
        raise CliError(f"--jobs must be at least 1, got {jobs}")
    if args.seed < 0:
        raise CliError(f"--seed must be >= 0, got {args.seed}")
    if args.baseline_worlds is not None and args.baseline_worlds < -1:
        raise CliError(f"--baseline-worlds must be -1 (all) or >= 0, got {args.baseline_worlds}")
    families = list(FAMILIES) if args.family == "all" else [args.family]
    export_dir = None
    if args.export:
        from pathlib import Path

        export_dir = Path(args.export)
        try:
            export_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CliError(f"cannot create --export folder {export_dir}: {exc.strerror}") from None
    # The config is checked once here, so a bad --config or --set is one line before any worker starts.
    from agv_runtime.config import load_config
    from agv_runtime.devtools.sim.cli import DEFAULT_CONFIG

    try:
        load_config(args.config or DEFAULT_CONFIG, args.overrides)
    except ConfigError:
        raise
    if args.baseline_worlds is None:
        baseline = DEFAULT_BASELINE_WORLDS if "hybrid" in args.planners and len(args.planners) > 1 else None
    else:
        baseline = None if args.baseline_worlds == -1 else args.baseline_worlds
    progress = nav_worlds.stderr_progress if (not args.json and sys.stderr.isatty()) else None
    try:
        result = family_bench(families, count, args.seed, args.planners, jobs, baseline, args.config,
                              args.overrides, None if export_dir is None else str(export_dir), progress)
    except RuntimeError as exc:
        raise CliError(f"bench-nav failed: {exc}", code=1) from None
    if args.json:
        print(json.dumps(result))
    else:
        print(nav_report.format_report(result, with_rows=args.rows))
    return 0
