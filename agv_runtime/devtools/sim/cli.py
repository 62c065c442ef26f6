"""`agv sim`: run a scenario against the simulated world and print the summary.

``--fast``: lockstep in simulated time (agv_runtime.devtools.sim.fast.run_core, the runtime's RuntimeCore tick,
no sockets, deterministic). Without it: the real-time hardware-in-the-loop harness
(agv_runtime.devtools.sim.hil.run_hil: the `agv run` code path against the mock LMS111 over TCP on 127.0.0.1
and the mock drive over CAN). No ``--scenario``: the built-in demo (config/scenarios/demo.yaml).
Exit 0 when every goal was reached without collision, 1 when not, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from agv_runtime.cli import CliError, add_config_arguments
from agv_runtime.shipped import default_sim_config, scenario_dir

SCENARIO_DIR = scenario_dir()
DEFAULT_CONFIG = default_sim_config()
DEMO = "demo"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", metavar="S", default=DEMO,
                        help="a scenario YAML file, or a name in config/scenarios/ (default: the demo)")
    parser.add_argument("--fast", action="store_true",
                        help="lockstep in simulated time (deterministic, no sockets) instead of real-time HIL")
    parser.add_argument("--json", action="store_true", help="print only the summary as one JSON object")
    parser.add_argument("--plot", metavar="OUT.png",
                        help="write a PNG of map, obstacles, people, planned path, key points and track "
                             "(real time: also without --plot, into --out-dir)")
    parser.add_argument("--planner", choices=("hybrid", "astar_pursuit", "dwa"), default=None,
                        help="--fast only: the per-period planner inside the runtime (baselines for comparison; "
                             "default hybrid)")
    parser.add_argument("--can", choices=("virtual", "remote", "vcan"), default=None,
                        help="real time only: CAN transport to the mock drive (default: python-can virtual bus)")
    parser.add_argument("--out-dir", metavar="DIR",
                        help="real time only: where the MCAP log and PNG go (default: ./sim-out)")
    parser.add_argument("--vda5050", metavar="HOST:PORT",
                        help="HIL only: a VDA 5050 master on this MQTT broker drives the robot (it starts at the "
                             "scenario's start, ignores its goal and waits for orders) until SIGTERM or --duration")
    parser.add_argument("--duration", metavar="S", type=float,
                        help="with --vda5050: end the run after S seconds")
    parser.add_argument("--quiet", action="store_true", help="no live progress line")
    add_config_arguments(parser, default="the shipped sim.yaml, `agv config path sim.yaml`")


# Keys the simulator sets itself (agv_runtime.devtools.sim.hil.hil_config, the fast runner): a
# --set or scenario `set:` of one would be silently ignored, so it is refused, naming what to use.
SIM_OWNED: dict[str, str] = {
    "recorder.dir": "the real-time run writes its log to --out-dir DIR (--fast writes none)",
    "map.file": "the map is the scenario's `map:`",
    "mission.initial_pose": "the start is the scenario's `start:`",
    "mission.goal": "the goal is the scenario's `goal:` / `goals:`",
    "lidar.host": "the simulated LMS111 runs on 127.0.0.1",
    "lidar.port": "the simulated LMS111 listens on a free port",
    "lidar.frequency": "the scan rate is the scenario's `lidar: {frequency}`",
    "lidar.resolution": "the resolution is the scenario's `lidar: {resolution}`",
    "can.interface": "the CAN transport is --can",
    "can.channel": "the CAN channel is chosen per run (--can)",
    "telemetry.enabled": "the real-time run always runs Zenoh (goals are sent over it)",
    "telemetry.accept_commands": "the real-time run accepts commands (goals are sent over it)",
    "telemetry.zenoh": "Zenoh runs on tcp/127.0.0.1 on a free port, no scouting",
}


def sim_owned(key: str) -> str | None:
    """Why ``key`` (dotted) cannot be set in `agv sim`, or None when it can."""
    for owned, why in SIM_OWNED.items():
        if key == owned or key.startswith(owned + ".") or owned.startswith(key + "."):
            return why
    return None


def check_flags(args) -> None:
    """Refuse a flag or --set that this mode would ignore (one line)."""
    if args.vda5050 is not None and args.fast:
        raise CliError("--vda5050 runs in real time (HIL); leave out --fast")
    if args.duration is not None and (args.vda5050 is None or not args.duration > 0):
        raise CliError("--duration S (S > 0) goes with --vda5050")
    if args.fast:
        for flag, value in (("--can", args.can), ("--out-dir", args.out_dir)):
            if value is not None:
                raise CliError(f"{flag} is for the real-time run; --fast uses no CAN bus and writes no log")
    elif args.planner is not None:
        raise CliError("--planner goes with --fast (the real-time run is the unmodified runtime and its planner)")
    for text in args.overrides:
        key = text.partition("=")[0].strip()
        why = sim_owned(key)
        if why is not None:
            raise CliError(f"--set {text}: agv sim sets {key} itself: {why}")


def resolve_scenario(name: str) -> Path:
    """A path as given, else ``config/scenarios/<name>.yaml``; CliError when neither exists."""
    p = Path(name)
    if p.is_file():
        return p
    cand = SCENARIO_DIR / (name if name.endswith(".yaml") else f"{name}.yaml")
    if cand.is_file():
        return cand
    known = ", ".join(sorted(q.stem for q in SCENARIO_DIR.glob("*.yaml")))
    raise CliError(f"scenario not found: {name} (a file, or one of: {known})")


def load(args):
    """(scenario, config, grid) for the arguments; every problem a one-line CliError."""
    from agv_runtime.config import ConfigError
    from agv_runtime.devtools.sim.poses import check_poses
    from agv_runtime.devtools.sim.scenario import ScenarioError, load_scenario, load_scenario_map, scenario_config
    from agv_runtime.planning.map_io import MapError

    path = resolve_scenario(args.scenario)
    try:
        scn = load_scenario(path)
        for key, _ in scn.overrides:
            if sim_owned(key) is not None:
                raise ScenarioError(scn.path, f"set.{key}", f"agv sim sets {key} itself: {sim_owned(key)}")
        cfg = scenario_config(scn, args.config or DEFAULT_CONFIG, args.overrides)
        grid = load_scenario_map(scn)
        # Before running: a bad start or goal would end `goal_rejected` (fast) or idle to the
        # time limit (real time) without saying why.
        check_poses(scn, grid, cfg, goals=getattr(args, "vda5050", None) is None)
    except (ScenarioError, MapError) as exc:
        raise CliError(str(exc)) from None
    except ConfigError:
        raise
    return scn, cfg, grid


class ProgressLine:
    """One status line on stderr, rewritten in place on a terminal."""

    def __init__(self, stream=None, log_every: float = 10.0):
        self.stream = sys.stderr if stream is None else stream
        self.tty = self.stream.isatty()
        self.width = 0
        self.log_every = log_every  # not a terminal: one line per this many simulated seconds
        self._next = 0.0

    def __call__(self, p) -> None:
        where = (f"goal {p.goal_index + 1}  dist {p.dist_to_goal:6.2f} m" if p.dist_to_goal == p.dist_to_goal
                 else "VDA 5050 orders")
        text = (f"t={p.t:6.1f} s  {where}  "
                f"v {p.v:4.2f} m/s  w {p.omega:+5.2f} rad/s  health {p.health:10s} {p.mode}")
        if self.tty:
            self.stream.write("\r" + text.ljust(self.width))
            self.width = len(text)
        elif p.t >= self._next:
            self.stream.write(text + "\n")
            self._next = p.t + self.log_every
        self.stream.flush()

    def done(self) -> None:
        if self.tty and self.width:
            self.stream.write("\n")
            self.stream.flush()


def print_summary(summary, scn, extra_lines=(), stream=None, vda5050: bool = False) -> None:
    stream = sys.stdout if stream is None else stream  # looked up per call (redirections, tests)
    s = summary
    verdict = "REACHED" if s.reached and not s.collision else ("COLLISION" if s.collision else "NOT REACHED")
    if vda5050:  # driven by a master: no goals of the scenario's own to reach
        verdict = "COLLISION" if s.collision else "ended (VDA 5050 run, no collision)"
    print(f"scenario {scn.name}: {verdict}", file=stream)
    print(f"  time {s.time_s:.1f} s, path {s.path_length_m:.1f} m, min clearance {s.min_clearance_m:.3f} m, "
          f"ticks {s.ticks} (tick p50 {s.tick_ms_p50:.2f} ms, p99 {s.tick_ms_p99:.2f} ms)", file=stream)
    ex = s.extra or {}
    why = ", ".join(f"{name} {n}" for name, n in (ex.get("stop_reasons") or {}).items())
    print(f"  replans {s.replans}, stop events {s.stop_events}{f' ({why})' if why else ''}", file=stream)
    if "pose_rms_m" in ex:
        print(f"  pose error ({ex.get('localization', '?')}): RMS {ex['pose_rms_m']:.3f} m, "
              f"max {ex['pose_max_m']:.3f} m; end: {ex.get('end', '')}", file=stream)
    if not s.reached and ex.get("failure_reason"):
        print(f"  why: {ex.get('end', 'failed')}: {ex['failure_reason']}", file=stream)
    for line in extra_lines:
        print(f"  {line}", file=stream)


def parse_broker(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); CliError otherwise."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise CliError(f"--vda5050: expected HOST:PORT (e.g. 127.0.0.1:1883), got {text!r}")
    return host, int(port)


def run(args: argparse.Namespace) -> int:
    check_flags(args)
    broker = parse_broker(args.vda5050) if args.vda5050 is not None else None
    scn, cfg, grid = load(args)
    progress = None if (args.quiet or args.json) else ProgressLine()
    if args.fast:
        summary, extra_lines = _run_fast(args, scn, cfg, grid, progress)
    else:
        summary, extra_lines = _run_hil(args, scn, cfg, progress, broker)
    if progress is not None:
        progress.done()
    if args.json:
        print(json.dumps(summary.to_json()))
    else:
        print_summary(summary, scn, extra_lines, vda5050=broker is not None)
    return 0 if summary.reached and not summary.collision else 1


def _run_fast(args, scn, cfg, grid, progress):
    from agv_runtime.devtools.sim.fast import run_scenario_core

    res = run_scenario_core(scn, cfg, grid, args.planner or "hybrid", progress=progress)
    lines = []
    if args.plot:
        lines.append(f"plot: {plot_result(args.plot, scn, grid, res, cfg)}")
    return res.summary, lines


def plot_result(out, scn, grid, res, cfg) -> Path:
    """PNG of a :class:`agv_runtime.devtools.sim.fast.CoreResult` (the last plan installed is drawn)."""
    from agv_runtime.devtools.sim.plot import plot_run

    plan = res.plans[-1][1] if res.plans else None
    title = f"{scn.name}: {res.summary.extra.get('planner', '')} ({res.end}, {res.summary.time_s:.1f} s)"
    try:
        return plot_run(out, grid, world=scn.world(grid),
                        planned_path_xy=None if plan is None else plan.path_xy,
                        key_points_xy=None if plan is None else plan.key_points_xy,
                        track_xy=res.track[:, 1:3], start=(scn.start.x, scn.start.y), goals=scn.goals,
                        contact_xy=None if res.contact is None else res.contact[1:],
                        robot_radius=cfg.robot.radius, t_end=res.summary.time_s, title=title)
    except OSError as exc:
        raise CliError(f"cannot write plot {out}: {exc.strerror}") from None


def _run_hil(args, scn, cfg, progress, broker=None):
    from agv_runtime.devtools.sim.hil import HilError, run_hil

    out_dir = Path(args.out_dir) if args.out_dir else Path.cwd() / "sim-out"
    on_ready = None
    if broker is not None:
        def on_ready(app) -> None:
            ident = app.vda5050.ident if app.vda5050 is not None else None
            where = ident.topic("...") if ident is not None else "?"
            print(f"vda5050: robot ready at ({scn.start.x:.2f}, {scn.start.y:.2f}, {scn.start.theta:.3f}) on map "
                  f"{app.grid.name!r}, topics {where}, broker {broker[0]}:{broker[1]}; waiting for orders",
                  file=sys.stderr, flush=True)
    try:
        res = run_hil(scn, cfg, can_mode=args.can or "virtual", out_dir=out_dir, progress=progress, realtime=True,
                      vda5050=broker, duration=args.duration, on_ready=on_ready,
                      png_path=Path(args.plot) if args.plot else None)
    except HilError as exc:  # no vcan0, python-can-remote missing, a mock did not start
        raise CliError(str(exc)) from None
    lines = [f"mcap: {p}" for p in res.mcap_paths]
    vda = (res.diagnostics or {}).get("vda5050")
    if broker is not None and vda:
        m = vda.get("machine", {})
        lines.append(f"vda5050: {m.get('orders', 0)} order message(s), {m.get('accepted', 0)} accepted, "
                     f"{m.get('rejected', 0)} refused, {m.get('instant_actions', 0)} instant action(s), "
                     f"{vda.get('published', 0)} message(s) published, {vda.get('connects', 0)} connection(s)")
    if res.png_path is not None:
        lines.append(f"png: {res.png_path}")
    return res.summary, lines
