"""`agv logs list|prune [--dir D] [--config F] [--set k=v] [--dry-run] [--json]`: the log folder.

``list``: every file of the recorder's prefix, oldest first, with its state (``finished``,
``recovered`` = rebuilt by ``agv log-recover``, ``writing`` = a recorder holds it now,
``truncated`` = no footer: a crash or a full disk, rebuild it with ``agv log-recover``), first
and last message time (UTC), span, size, and the gap before it if recording was paused; then
what retention would delete now. ``prune``: applies ``recorder.retention_bytes`` /
``recorder.retention_age`` by hand (``--dry-run``: only say what would go). Both never touch a
file being written or a file not named like the recorder's.

The folder is ``--dir``, else ``recorder.dir`` of the config (relative to the config file).
A missing or unreadable folder: one line, exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Optional

from agv_runtime.cli import CliError, add_config_arguments, config_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", choices=("list", "prune"), help="list: show the folder; prune: apply retention now")
    parser.add_argument("--dir", metavar="D", help="the log folder (default: recorder.dir of the config)")
    add_config_arguments(parser)
    parser.add_argument("--dry-run", action="store_true", help="prune: print what would be deleted, delete nothing")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _utc(ns: Optional[int]) -> Optional[str]:
    if ns is None:
        return None
    return datetime.fromtimestamp(ns / 1e9, UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")[:-4] + "Z"


def _size(n: int) -> str:
    for unit, scale in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"


def _duration(s: float) -> str:
    if s >= 86400:
        return f"{s / 86400:g} d"
    if s >= 3600:
        return f"{s / 3600:g} h"
    return f"{s:g} s"


def file_entry(f, being_written: bool) -> dict:
    """One row of `agv logs list --json`."""
    from agv_runtime.recorder.logdir import inspect

    try:
        info = inspect(f.path)
    except OSError as exc:
        return {"name": f.name, "state": "unreadable", "size": f.size, "start": None, "end": None, "span_s": None,
                "messages": None, "gap": None, "recovered": None, "damage_offset": None,
                "error": exc.strerror or str(exc)}
    if being_written:
        state = "writing"
    elif info.finished:
        state = "recovered" if info.recovered is not None else "finished"
    else:
        state = "truncated"
    span = None
    if info.start_ns is not None and info.end_ns is not None:
        span = round((info.end_ns - info.start_ns) / 1e9, 3)
    gap = None
    if info.gap is not None:
        g = info.gap
        gap = {"seconds": _float(g.get("seconds")), "reason": g.get("reason") or None,
               "messages_lost": _int(g.get("messages_lost")), "previous_file": g.get("previous_file") or None,
               "start_unix": _float(g.get("start_unix")), "end_unix": _float(g.get("end_unix"))}
    return {"name": f.name, "state": state, "size": f.size, "start": _utc(info.start_ns), "end": _utc(info.end_ns),
            "span_s": span, "messages": info.messages, "gap": gap,
            "recovered": None if info.recovered is None else dict(info.recovered),
            "damage_offset": None if being_written or info.finished else info.damage_offset,
            "error": None if being_written else info.error}


def _float(v) -> Optional[float]:
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def _int(v) -> Optional[int]:
    try:
        return int(v)
    except (TypeError, ValueError):
        return None


def run(args: argparse.Namespace) -> int:
    from agv_runtime.config import resolve_path
    from agv_runtime.recorder import retention
    from agv_runtime.recorder.logdir import LogDirError, check_dir, is_being_written, scan

    cfg = config_from_args(args)
    directory = Path(args.dir) if args.dir else resolve_path(cfg, cfg.recorder.dir)
    prefix = cfg.recorder.prefix
    policy = retention.RetentionPolicy.from_config(cfg.recorder)
    if args.dry_run and args.action != "prune":
        raise CliError("--dry-run goes with prune")
    try:
        check_dir(directory)
        files, others = scan(directory, prefix)
    except LogDirError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"{directory}: cannot read the folder: {exc.strerror or exc}") from None
    now = time.time()
    limits = {"max_bytes": policy.max_bytes, "max_age_s": policy.max_age}
    try:
        if args.action == "list":
            writing = {f.name for f in files if is_being_written(f.path)}
            rows = [file_entry(f, f.name in writing) for f in files]
            would = retention.apply(directory, prefix, policy, now, dry_run=True)
            out = {"dir": str(directory), "prefix": prefix, "files": rows, "total_bytes": sum(f.size for f in files),
                   "retention": limits, "would_delete": [d.as_dict() for d in would],
                   "other_files": [p.name for p in others]}
            print(json.dumps(out) if args.json else _list_text(out))
            return 0
        deleted = retention.apply(directory, prefix, policy, now, dry_run=args.dry_run)
    except OSError as exc:
        raise CliError(f"{directory}: {exc.strerror or exc}") from None
    gone = {d.name for d in deleted if d.error is None}
    kept = [f for f in files if f.name not in gone]
    out = {"dir": str(directory), "prefix": prefix, "dry_run": bool(args.dry_run), "retention": limits,
           "deleted": [d.as_dict() for d in deleted], "freed_bytes": sum(d.size for d in deleted if d.error is None),
           "kept_files": len(kept), "kept_bytes": sum(f.size for f in kept)}
    print(json.dumps(out) if args.json else _prune_text(out))
    failed = [d for d in deleted if d.error is not None]
    if failed:
        print(f"agv logs: could not delete {len(failed)} file(s): {failed[0].name}: {failed[0].error}", file=sys.stderr)
        return 1
    return 0


def _limits_text(limits: dict) -> str:
    b = "no size limit" if limits["max_bytes"] <= 0 else f"at most {_size(limits['max_bytes'])}"
    a = "no age limit" if limits["max_age_s"] <= 0 else f"files newer than {_duration(limits['max_age_s'])}"
    return f"retention: {b}, {a}"


def _list_text(out: dict) -> str:
    rows = out["files"]
    lines = [f"{out['dir']} (prefix {out['prefix']}): {len(rows)} files, {_size(out['total_bytes'])}; "
             f"{_limits_text(out['retention'])}"]
    if rows:
        width = max(len(r["name"]) for r in rows)
        lines.append(f"  {'file':{width}s}  {'state':9s}  {'first message (UTC)':24s}  {'last message (UTC)':24s}"
                     f"  {'span':>9s}  {'size':>10s}")
    for r in rows:
        span = "" if r["span_s"] is None else f"{r['span_s']:.1f} s"
        lines.append(f"  {r['name']:{width}s}  {r['state']:9s}  {r['start'] or '-':24s}  {r['end'] or '-':24s}"
                     f"  {span:>9s}  {_size(r['size']):>10s}")
        if r["gap"] is not None:
            g = r["gap"]
            secs = "?" if g["seconds"] is None else f"{g['seconds']:.1f} s"
            lines.append(f"    gap before it: {secs} not recorded ({g['reason']}; about {g['messages_lost']} "
                         f"messages lost; previous file {g['previous_file']})")
        if r["state"] == "truncated":
            lines.append(f"    {r['error']}: `agv log-recover {r['name']} OUT.mcap` rebuilds it")
    would = out["would_delete"]
    if would:
        lines.append(f"prune would delete {len(would)} file(s), {_size(sum(d['size'] for d in would))}: "
                     + ", ".join(f"{d['name']} ({d['reason']})" for d in would))
    else:
        lines.append("prune would delete nothing")
    if out["other_files"]:
        lines.append(f"{len(out['other_files'])} other entr{'y' if len(out['other_files']) == 1 else 'ies'} "
                     f"in the folder (never touched): " + ", ".join(out["other_files"][:5])
                     + (" ..." if len(out["other_files"]) > 5 else ""))
    return "\n".join(lines)


def _prune_text(out: dict) -> str:
    verb = "would delete" if out["dry_run"] else "deleted"
    lines = []
    for d in out["deleted"]:
        if d["error"] is None:
            lines.append(f"{verb} {d['name']} ({_size(d['size'])}, {d['reason']})")
        else:
            lines.append(f"cannot delete {d['name']}: {d['error']}")
    lines.append(f"{out['dir']}: {verb} {sum(1 for d in out['deleted'] if d['error'] is None)} file(s), "
                 f"{_size(out['freed_bytes'])}; {'would keep' if out['dry_run'] else 'kept'} {out['kept_files']} "
                 f"file(s), {_size(out['kept_bytes'])}; {_limits_text(out['retention'])}")
    return "\n".join(lines)
