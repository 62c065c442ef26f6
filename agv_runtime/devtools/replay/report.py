"""The replay summary: a JSON-ready dict and its text form (pure).

"Path" figures are dead reckoning of the commands (exact arcs over each tick interval from the
first pose estimate): the logged commands approximate what the robot drove, the replayed ones
what it would have driven from the same observations (open loop). Metres, radians, seconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Optional

import numpy as np

from agv_runtime.devtools.replay.engine import ReplayResult


def dead_reckon(times: np.ndarray, commands: np.ndarray, start: Sequence[float]) -> np.ndarray:
    """(n, 3) poses [x, y, theta] after holding command k from times[k] to times[k+1]; row 0 is
    ``start``. NaN commands (ticks not replayed) end the track."""
    n = len(times)
    out = np.full((n, 3), np.nan)
    if n == 0:
        return out
    x, y, th = (float(v) for v in start)
    out[0] = (x, y, th)
    for k in range(n - 1):
        v, w = commands[k]
        dt = times[k + 1] - times[k]
        if not (np.isfinite(v) and np.isfinite(w) and np.isfinite(dt)):
            break
        dth = w * dt
        if abs(dth) < 1e-9:
            x += v * dt * math.cos(th + 0.5 * dth)
            y += v * dt * math.sin(th + 0.5 * dth)
        else:
            r = v / w
            x += r * (math.sin(th + dth) - math.sin(th))
            y -= r * (math.cos(th + dth) - math.cos(th))
        th = math.atan2(math.sin(th + dth), math.cos(th + dth))
        out[k + 1] = (x, y, th)
    return out


def _length(track: np.ndarray) -> float:
    ok = track[np.all(np.isfinite(track[:, :2]), axis=1), :2]
    return float(np.hypot(*np.diff(ok, axis=0).T).sum()) if len(ok) > 1 else 0.0


def _last(track: np.ndarray) -> Optional[list[float]]:
    ok = track[np.all(np.isfinite(track[:, :2]), axis=1)]
    return None if not len(ok) else [round(float(ok[-1, 0]), 4), round(float(ok[-1, 1]), 4)]


def tracks(res: ReplayResult) -> tuple[np.ndarray, np.ndarray]:
    """Dead-reckoned (logged, replayed) tracks from the first pose estimate."""
    first = np.flatnonzero(np.all(np.isfinite(res.poses), axis=1))
    n = res.replayed
    if not len(first) or n == 0:
        empty = np.full((0, 3), np.nan)
        return empty, empty
    i0 = int(first[0])
    t = res.times[i0:n]
    start = res.poses[i0]
    return dead_reckon(t, res.logged_commands[i0:n], start), dead_reckon(t, res.replayed_commands[i0:n], start)


def summary(res: ReplayResult, files: Sequence[str], overrides: Sequence[str], duration_s: float,
            notes: Sequence[str]) -> dict:
    n = res.replayed
    logged, replayed = tracks(res)
    diff = np.abs(res.logged_commands[:n] - res.replayed_commands[:n]) if n else np.zeros((0, 2))
    first = None
    if res.first is not None:
        f = res.first
        first = {"index": f.index, "tick": f.tick, "time_s": f.now, "difference": f.difference,
                 "logged_command": {"v": f.logged_command[0], "omega": f.logged_command[1]},
                 "replayed_command": {"v": f.replayed_command[0], "omega": f.replayed_command[1]},
                 "inputs_differing": list(f.inputs)}
    return {
        "log": [str(p) for p in files],
        "overrides": list(overrides),
        "match": res.match,
        "ticks": res.ticks,
        "replayed": n,
        "duration_s": round(duration_s, 6),
        "wall_s": round(res.wall_s, 4),
        "speedup": None if res.wall_s <= 0 else round(duration_s / res.wall_s, 1),
        "ticks_differing": len(res.differing_ticks),
        "commands_differing": res.command_differing,
        "first_divergence": first,
        "max_abs_difference": {"v": float(diff[:, 0].max()) if n else 0.0,
                               "omega": float(diff[:, 1].max()) if n else 0.0},
        "input_differences": res.input_difference_count,
        "input_difference_examples": list(res.input_differences),
        "plans_computed": len(res.plans),
        "replans": res.replans,
        "path": {"logged_m": round(_length(logged), 4), "replayed_m": round(_length(replayed), 4),
                 "logged_end": _last(logged), "replayed_end": _last(replayed)},
        "stopped": res.stopped,
        "notes": list(notes),
    }


def text(s: dict) -> str:
    """Human-readable summary lines."""
    lines = []
    head = f"{', '.join(s['log'])}: {s['ticks']} ticks, {s['duration_s']:.2f} s of log"
    if s["overrides"]:
        head += f", replayed with {' '.join('--set ' + o for o in s['overrides'])}"
    lines.append(head)
    for note in s["notes"]:
        lines.append(f"note: {note}")
    speed = f" ({s['speedup']:g}x real time)" if s["speedup"] else ""
    lines.append(f"replayed {s['replayed']} ticks in {s['wall_s']:.2f} s{speed}")
    if s["match"]:
        lines.append(f"MATCH: all {s['replayed']} commands are bit for bit the logged ones")
    else:
        if s["stopped"]:
            lines.append(f"STOPPED: {s['stopped']}")
        f = s["first_divergence"]
        if f is not None:
            lc, rc = f["logged_command"], f["replayed_command"]
            lines.append(f"DIVERGED: {s['ticks_differing']} of {s['replayed']} ticks differ, "
                         f"{s['commands_differing']} wheel commands")
            lines.append(f"first divergence at tick {f['tick']} (t = {f['time_s']:.3f} s): {f['difference']}")
            lines.append(f"  command logged v={lc['v']!r} omega={lc['omega']!r}, replayed v={rc['v']!r} omega={rc['omega']!r}")
            if f["inputs_differing"]:
                lines.append("  inputs that differed up to then:")
                lines.extend(f"    {x}" for x in f["inputs_differing"])
            elif s["overrides"]:
                lines.append("  inputs identical to the log: the difference comes from the overrides")
            else:
                lines.append("  inputs identical to the log: the core is not deterministic, or the log was "
                             "recorded by different code")
        elif not s["stopped"]:
            lines.append("DIVERGED")
        m = s["max_abs_difference"]
        lines.append(f"largest command difference: |dv| = {m['v']:.4f} m/s, |domega| = {m['omega']:.4f} rad/s")
    if s["input_differences"] and (s["first_divergence"] is None or s["match"]):
        lines.append(f"{s['input_differences']} input difference(s), e.g. {s['input_difference_examples'][0]}")
    p = s["path"]
    if s["overrides"] or not s["match"]:
        lines.append(f"path (dead reckoning of the commands): logged {p['logged_m']:.2f} m to {p['logged_end']}, "
                     f"replayed {p['replayed_m']:.2f} m to {p['replayed_end']}")
    lines.append(f"plans computed: {s['plans_computed']} ({s['replans']} replans)")
    return "\n".join(lines)
