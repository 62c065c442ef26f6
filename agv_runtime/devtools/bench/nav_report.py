"""Aggregate bench-nav family rows per family and planner, and print them as a table.

Per (family, planner): ``worlds`` run; ``success`` (reached without contact) and
``success_pct``; ``collisions_moving`` / ``collisions_stationary`` (the collision split at
the first contact, agv_runtime.devtools.sim.contact) and ``collisions_from_behind`` (a
moving obstacle walked into the robot from the scanner's blind sector); ``timeouts`` (the time limit ran out);
``failures`` (count per end reason of every run that did not succeed: collision,
time_limit, goal_rejected, wrong_arrival, failed, ...); ``time_ratio_mean`` / ``_p90``
(time / optimal time over the successful runs; in the overall figures only the static
families count); ``min_clearance_m`` (smallest disk clearance over the runs without a
collision); ``replans_mean``; ``stops`` (safety stop events, summed); ``failure_reasons``:
the most common reasons the runtime gave (failed / goal_rejected runs).
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from agv_runtime.devtools.worlds import FAMILIES


def aggregate(rows: list[dict], static_only_ratio: bool = False) -> dict:
    """The figures of the module docstring over ``rows`` (one planner)."""
    n = len(rows)
    ok = [r for r in rows if r["ok"]]
    coll = [r for r in rows if r["collision"]]
    failures = Counter(r["end"] for r in rows if not r["ok"])
    ratios = [r["time_ratio"] for r in ok if r["time_ratio"] is not None and (r["static"] or not static_only_ratio)]
    clear = [r["clear_m"] for r in rows if not r["collision"] and r["clear_m"] is not None]
    reasons = Counter(r["failure_reason"] for r in rows if not r["ok"] and r.get("failure_reason"))
    return {
        "worlds": n,
        "success": len(ok),
        "success_pct": round(100.0 * len(ok) / n, 1) if n else None,
        "collisions_moving": sum(1 for r in coll if r["collision_moving"]),
        "collisions_stationary": sum(1 for r in coll if r["collision_moving"] is False),
        "collisions_from_behind": sum(1 for r in coll if (r.get("contact") or {}).get("from_behind")),
        "timeouts": failures.get("time_limit", 0),
        "failures": dict(sorted(failures.items())),
        "failure_reasons": dict(reasons.most_common(5)),
        "time_ratio_mean": round(float(np.mean(ratios)), 3) if ratios else None,
        "time_ratio_p90": round(float(np.percentile(ratios, 90)), 3) if ratios else None,
        "min_clearance_m": round(float(min(clear)), 3) if clear else None,
        "replans_mean": round(float(np.mean([r["replans"] for r in rows])), 2) if rows else None,
        "stops": sum(r["stops"] for r in rows),
    }


def summarize(rows: list[dict], planners) -> dict:
    """{"families": {family: {planner: figures}}, "overall": {planner: figures}} over ``rows``."""
    fams = [f for f in FAMILIES if any(r["family"] == f for r in rows)]
    out: dict = {"families": {}, "overall": {}}
    for f in fams:
        out["families"][f] = {}
        for p in planners:
            mine = [r for r in rows if r["family"] == f and r["planner"] == p]
            if mine:
                out["families"][f][p] = aggregate(mine)
    for p in planners:
        mine = [r for r in rows if r["planner"] == p]
        if mine:
            out["overall"][p] = aggregate(mine, static_only_ratio=True)
    return out


def report(rows: list[dict], planners) -> dict:
    """The summary of all rows; ``same_worlds``: the same figures over only the worlds every
    planner ran (when the baselines ran on a subset), for a like-for-like comparison;
    ``splits``: per tune / held-out seeds when the rows span both."""
    out = summarize(rows, planners)
    per_world: dict = {}
    for r in rows:
        per_world.setdefault(r["world"], set()).add(r["planner"])
    common = {w for w, ps in per_world.items() if ps >= set(planners)}
    if len(planners) > 1 and 0 < len(common) < len(per_world):
        out["same_worlds"] = summarize([r for r in rows if r["world"] in common], planners)
    splits = sorted({r["split"] for r in rows})
    if len(splits) > 1:
        out["splits"] = {s: summarize([r for r in rows if r["split"] == s], planners) for s in splits}
    return out


COLUMNS = ("family", "planner", "worlds", "success", "coll mov/stat", "timeouts", "failures", "t/opt mean",
           "t/opt p90", "min clear m", "replans")


def _line(name: str, planner: str, a: dict) -> list[str]:
    fails = ", ".join(f"{k} {v}" for k, v in a["failures"].items()) or "-"
    return [name, planner, str(a["worlds"]), f"{a['success']} ({a['success_pct']:.1f} %)",
            f"{a['collisions_moving']}/{a['collisions_stationary']}", str(a["timeouts"]), fails,
            _f(a["time_ratio_mean"]), _f(a["time_ratio_p90"]), _f(a["min_clearance_m"]), _f(a["replans_mean"])]


def _f(v) -> str:
    return "-" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))


def table(summary: dict, title: str = "") -> str:
    cells = [list(COLUMNS)]
    for f, per in summary["families"].items():
        for p, a in per.items():
            cells.append(_line(f, p, a))
    for p, a in summary["overall"].items():
        cells.append(_line("all", p, a))
    widths = [max(len(c[k]) for c in cells) for k in range(len(COLUMNS))]
    lines = [title] if title else []
    lines += [" | ".join(v.ljust(widths[k]) for k, v in enumerate(c)) for c in cells]
    lines.insert(2 if title else 1, "-+-".join("-" * w for w in widths))
    return "\n".join(lines)


def format_report(result: dict, with_rows: bool = False) -> str:
    """The text output of a family run: per-run rows (optional), the summary table, the splits."""
    parts = []
    if with_rows:
        cols = ("world", "planner", "ok", "end", "time_s", "optimal_s", "clear_m", "replans", "collision_moving")
        cells = [list(cols)] + [[_f(r[c]) if not isinstance(r[c], bool) else ("yes" if r[c] else "no")
                                 for c in cols] for r in result["rows"]]
        widths = [max(len(c[k]) for c in cells) for k in range(len(cols))]
        parts.append("\n".join(" | ".join(v.ljust(widths[k]) for k, v in enumerate(c)) for c in cells))
    parts.append(table(result["summary"]))
    if "same_worlds" in result["summary"]:
        parts.append(table(result["summary"]["same_worlds"], "on the worlds every planner ran:"))
    for name, sub in result["summary"].get("splits", {}).items():
        parts.append(table(sub, f"{name} seeds ({'>=' if name == 'held_out' else '<'} 10000):"))
    parts.append(f"{len(result['rows'])} runs, {result['wall_s']:.0f} s wall with {result['jobs']} jobs, "
                 f"{result.get('cpu_s', 0.0):.0f} s CPU in the runs")
    return "\n\n".join(parts)
