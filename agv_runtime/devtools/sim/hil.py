"""Hardware-in-the-loop runs in real time: the unmodified runtime against the mocks, fed by the world.

:func:`run_hil` starts

* a :class:`~agv_runtime.devtools.mock_lidar.MockLms111` on 127.0.0.1 (free port) whose ranges come from a
  :class:`~agv_runtime.devtools.sim.feed.LidarFeed` ray-casting the world at the simulated robot's true pose;
* the mock drive: in-process on a private python-can ``virtual`` channel (``can_mode="virtual"``),
  or as separate processes: ``"remote"`` = a python-can-remote server plus ``agv mock-drive``
  on ``ws://127.0.0.1:PORT/``; ``"vcan"`` = ``agv mock-drive`` on socketcan ``vcan0``
  (:class:`HilError` when the interface is absent);
* a world task that moves the robot by the mock drive's actual wheel motion (its motor speeds
  in-process; the wheel encoder positions from its TPDOs, sniffed on the bus, out of process)
  with :func:`~agv_runtime.devtools.sim.robot.step_robot` and checks collision and clearance at every step
  (between ticks too), sending the next goal of a round trip over Zenoh;
* the runtime itself, :class:`~agv_runtime.runtime.app.RuntimeApp` (the `agv run` code path),
  configured only by addresses: LiDAR host/port, CAN interface/channel, a Zenoh endpoint, map,
  start pose and goal, recorder directory.

It writes the MCAP log (``out_dir``) and a PNG (map, planned path, key points, driven track) and
returns a :class:`HilResult` with the :class:`~agv_runtime.devtools.sim.scenario.SimSummary`. Units: metres,
radians, seconds; map frame. World time is seconds since the mock LMS111 started.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import math
import subprocess
import sys
import threading
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np

from agv_runtime.config import Config
from agv_runtime.devtools.loopback import free_port, wait_port
from agv_runtime.devtools.sim.collision import ClearanceField, check_motion
from agv_runtime.devtools.sim.contact import MOVING_SPEED
from agv_runtime.devtools.sim.fast import CoreSettings, Progress
from agv_runtime.devtools.sim.feed import LidarFeed
from agv_runtime.devtools.sim.robot import DriveGeometry, RobotState, step_robot
from agv_runtime.devtools.sim.scenario import Scenario, SimSummary, load_scenario, load_scenario_map, scenario_config
from agv_runtime.shipped import default_sim_config
from agv_runtime.types import Pose2D

CAN_MODES = ("virtual", "remote", "vcan")
WORLD_STEP = 0.01  # s between world steps (collision is checked on sub-steps of <= 1 cm)


class HilError(RuntimeError):
    """The HIL run cannot be set up (no vcan0, python-can-remote missing, a mock did not start)."""


# The live view of a run is the same record in both modes, so `agv sim` prints one progress line.
HilProgress = Progress

# How long (s) the runtime may report "arrived" away from the true goal before the run ends.
ARRIVED_HOLD = 1.0
# The runtime stops on its pose *estimate*: an arrival it reports counts when the true centre is
# within goal_tolerance + this (m), as in fast mode (the mock encoders and the simulated wheels
# are sampled apart, so the estimate is a few centimetres off).
ARRIVAL_SLACK = CoreSettings.arrival_slack


@dataclass
class HilResult:
    """``summary``: the issue's summary; ``mcap_paths``: the runtime's MCAP file(s); ``png_path``;
    ``track`` (K, 4) [t, x, y, theta] of the true motion; ``contact`` (t, x, y) of the first
    collision or None; ``goal_times`` (world s); ``diagnostics``: the runtime's final report."""

    summary: SimSummary
    mcap_paths: list[Path]
    png_path: Optional[Path]
    track: np.ndarray
    contact: Optional[tuple[float, float, float]] = None
    goal_times: list[float] = field(default_factory=list)
    diagnostics: dict = field(default_factory=dict)


def _replace(cfg: Config, **sections: dict) -> Config:
    """``cfg`` with some fields of some sections replaced (section name -> {field: value})."""
    changes = {}
    for name, fields in sections.items():
        changes[name] = dataclasses.replace(getattr(cfg, name), **fields)
    return dataclasses.replace(cfg, **changes)


def hil_config(cfg: Config, scn: Scenario, *, lidar_port: int, can_interface: str, can_channel: str,
               zenoh_port: int, out_dir: Path, vda5050: Optional[tuple[str, int]] = None) -> Config:
    """The runtime config of a HIL run: only addresses, map, mission and the log folder change.
    With ``vda5050`` = (broker host, port) the VDA 5050 interface is on and there is no goal:
    the robot waits at the scenario's start for orders."""
    tel = cfg.telemetry
    zen = dataclasses.replace(tel.zenoh, config_file=None, mode="peer", listen=[f"tcp/127.0.0.1:{zenoh_port}"],
                              connect=[], multicast_scouting=False, gossip=False)
    extra = {}
    if vda5050 is not None:
        extra["vda5050"] = {"enabled": True, "broker_host": vda5050[0], "broker_port": int(vda5050[1])}
    return _replace(
        cfg,
        lidar={"host": "127.0.0.1", "port": lidar_port, "frequency": scn.lidar.frequency,
               "resolution": scn.lidar.resolution},
        can={"interface": can_interface, "channel": can_channel},
        map={"file": str(scn.map_path)},
        mission={"initial_pose": (scn.start.x, scn.start.y, scn.start.theta),
                 "goal": None if vda5050 is not None else tuple(scn.goals[0])},
        recorder={"dir": str(Path(out_dir).resolve())},
        telemetry={"zenoh": zen, "accept_commands": True, "enabled": True},
        **extra,
    )


# The progress line's speed is the true motion over this long (s). Per world step it is not: out
# of process the encoder positions arrive in TPDO bursts (every 20 ms, bunched further by the
# websocket of python-can-remote), so one 10 ms step sees 0 and the next 2-4x the real speed
# (0.90 m/s shown at v_max 0.5; the travelled distance itself is exact).
PROGRESS_WINDOW = 1.0


def track_motion(track: list, window: float = PROGRESS_WINDOW) -> tuple[float, float]:
    """(v m/s, omega rad/s) of the true motion over the last ``window`` s of ``track``, a list
    of (t, x, y, theta): v = the forward (heading-projected) displacement per second, signed
    (reversing is negative); omega = the heading change per second. (0, 0) before two samples."""
    if len(track) < 2:
        return 0.0, 0.0
    t_end = track[-1][0]
    k = len(track) - 1
    while k > 0 and t_end - track[k - 1][0] <= window:
        k -= 1
    k = min(k, len(track) - 2)
    seg = np.asarray(track[k:], dtype=np.float64)
    span = seg[-1, 0] - seg[0, 0]
    if span <= 0.0:
        return 0.0, 0.0
    d = np.diff(seg[:, 1:3], axis=0)
    heading = seg[:-1, 3]
    forward = float(np.sum(d[:, 0] * np.cos(heading) + d[:, 1] * np.sin(heading)))
    turn = float(np.sum(np.angle(np.exp(1j * np.diff(seg[:, 3])))))
    return forward / span, turn / span


# ----------------------------------------------------------------------------- wheel sources
class _InProcessWheels:
    """Wheel speeds (rad/s, + forward) read from an in-process MockDrive's motors."""

    def __init__(self, mock, drives_cfg):
        from agv_runtime.drivers.cia402.profiles import LEFT, RIGHT, wheel_scaling
        from agv_runtime.runtime.device_settings import drive_settings

        self.mock, self.scaling = mock, wheel_scaling(drive_settings(drives_cfg))
        if drives_cfg.profile == "zlac8015d":
            self.where = {LEFT: (drives_cfg.node_id, 0), RIGHT: (drives_cfg.node_id, 1)}
        else:
            self.where = {LEFT: (drives_cfg.left_node_id, 0), RIGHT: (drives_cfg.right_node_id, 0)}
        self.sides = (LEFT, RIGHT)

    def speeds(self, dt: float) -> tuple[float, float]:
        out = []
        for side in self.sides:
            nid, axis = self.where[side]
            out.append(self.scaling.wheel_rad_s(side, self.mock.rpm(nid, axis)))
        return out[0], out[1]

    def close(self) -> None:
        pass


class _SniffedWheels:
    """Wheel motion from the drives' TPDO encoder positions, received on our own bus connection
    (the mock runs in another process). ``speeds(dt)`` = wheel angle travelled since the last
    call / dt, so the world moves exactly as far as the encoders count."""

    def __init__(self, bus, drives_cfg):
        import can

        from agv_runtime.drivers.cia402.profiles import LEFT, RIGHT, build_profile, wheel_scaling
        from agv_runtime.runtime.device_settings import drive_settings
        from agv_runtime.wheels import EncoderUnwrapper

        self.bus = bus
        settings = drive_settings(drives_cfg)
        self.profile = build_profile(settings)
        self.scaling = wheel_scaling(settings)
        self.routes = {t.cob_id: t for node in self.profile.nodes for t in node.tpdos}
        self.unwrap = {LEFT: EncoderUnwrapper(), RIGHT: EncoderUnwrapper()}
        self.sides = (LEFT, RIGHT)
        self.lock = threading.Lock()
        self.last = {LEFT: None, RIGHT: None}

        outer = self

        class _L(can.Listener):
            def on_message_received(self, msg):
                outer._on(msg)

        self.notifier = can.Notifier(bus, [_L()], timeout=0.05)

    def _on(self, msg) -> None:
        tpdo = self.routes.get(msg.arbitration_id)
        if tpdo is None or msg.is_extended_id or msg.is_remote_frame:
            return
        values = self.profile.decode_tpdo(tpdo, bytes(msg.data))
        if values is None:
            return
        with self.lock:
            for entry, value in values:
                if entry.field == "position":
                    self.unwrap[entry.side].update(value)

    def speeds(self, dt: float) -> tuple[float, float]:
        out = []
        with self.lock:
            for side in self.sides:
                u = self.unwrap[side]
                angle = self.scaling.wheel_rad(side, u.total) if u.last_raw is not None else None
                prev = self.last[side]
                self.last[side] = angle
                out.append(0.0 if angle is None or prev is None or dt <= 0 else (angle - prev) / dt)
        return out[0], out[1]

    def close(self) -> None:
        self.notifier.stop(1.0)
        self.bus.shutdown()


# ----------------------------------------------------------------------------- processes
def _spawn_mock_drive(interface: str, channel: str, cfg: Config, procs: list) -> None:
    drives = cfg.drives
    sets = [f"drives.profile={drives.profile}", f"drives.left_node_id={drives.left_node_id}",
            f"drives.right_node_id={drives.right_node_id}", f"drives.node_id={drives.node_id}",
            f"drives.encoder_cpr={drives.encoder_cpr}", f"drives.velocity_command_scale={drives.velocity_command_scale}",
            f"drives.velocity_feedback_scale={drives.velocity_feedback_scale}"]
    cmd = [sys.executable, "-m", "agv_runtime", "mock-drive", "--interface", interface, "--channel", channel]
    for s in sets:
        cmd += ["--set", s]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    procs.append(p)
    assert p.stdout is not None and p.stderr is not None  # both piped above
    line = p.stdout.readline()
    if "ready" not in line:
        err = p.stderr.read() if p.poll() is not None else line
        raise HilError(f"agv mock-drive on {interface}:{channel} did not start: {err.strip()[:300]}")


def _start_can(mode: str, cfg: Config, procs: list):
    """(runtime can.interface, can.channel, wheel source factory)."""
    import can

    if mode == "virtual":
        from agv_runtime.devtools.mock_drive import MockDrive

        channel = f"hil-{uuid.uuid4().hex[:10]}"
        bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        mock = MockDrive.from_config(bus, cfg.drives, own_bus=True).start()
        return "virtual", channel, _InProcessWheels(mock, cfg.drives), mock
    if mode == "remote":
        try:
            import can_remote  # noqa: F401
        except ImportError:
            raise HilError("can mode 'remote' needs python-can-remote (pip install python-can-remote)") from None
        port = free_port()
        server = subprocess.Popen(
            [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", f"hil-{uuid.uuid4().hex[:6]}",
             "-H", "127.0.0.1", "-p", str(port)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        procs.append(server)
        if not wait_port(port, 10.0):
            raise HilError(f"python-can-remote server did not listen on 127.0.0.1:{port}")
        url = f"ws://127.0.0.1:{port}/"
        _spawn_mock_drive("remote", url, cfg, procs)
        sniff = can.Bus(interface="remote", channel=url, bitrate=cfg.can.bitrate)
        return "remote", url, _SniffedWheels(sniff, cfg.drives), None
    if mode == "vcan":
        if not Path("/sys/class/net/vcan0").exists():
            raise HilError("can mode 'vcan' needs the socketcan interface vcan0 (/sys/class/net/vcan0 is absent; "
                           "`sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0`)")
        _spawn_mock_drive("socketcan", "vcan0", cfg, procs)
        sniff = can.Bus(interface="socketcan", channel="vcan0", receive_own_messages=False)
        return "socketcan", "vcan0", _SniffedWheels(sniff, cfg.drives), None
    raise HilError(f"unknown can mode {mode!r} (expected one of {', '.join(CAN_MODES)})")


# ----------------------------------------------------------------------------- the run
def run_hil(scenario: Union[Scenario, str, Path], cfg: Optional[Config] = None, can_mode: str = "virtual",
            out_dir: Union[str, Path] = "sim_out", progress: Optional[Callable[[HilProgress], None]] = None,
            realtime: bool = True, vda5050: Optional[tuple[str, int]] = None, duration: Optional[float] = None,
            on_ready: Optional[Callable[[Any], None]] = None, png_path: Optional[Union[str, Path]] = None) -> HilResult:
    """Run ``scenario`` in real time against the mocks; see the module docstring.

    ``cfg``: the runtime config (default: config/sim.yaml plus the scenario's ``set:``); the run
    replaces only addresses, map, mission and recorder.dir. ``progress`` is called about twice a
    second from the event loop. ``realtime`` must be True (lockstep runs are agv_runtime.devtools.sim.fast).
    Blocks until every goal is reached, the robot collides, or ``time_limit`` passes.

    ``vda5050`` = (broker host, port): a VDA 5050 master drives the robot instead of the
    scenario's goals (ignored): it starts at the scenario's start and waits for orders; the run
    ends on SIGTERM/SIGINT (when called from the main thread), after ``duration`` s, or at a
    collision. ``on_ready(app)`` is called once the runtime ticks. ``png_path``: where the PNG
    goes (default ``out_dir/<scenario>_hil.png``).
    """
    if not realtime:
        raise ValueError("run_hil runs in real time; use agv_runtime.devtools.sim.fast for lockstep simulated time")
    if can_mode not in CAN_MODES:
        raise HilError(f"unknown can mode {can_mode!r} (expected one of {', '.join(CAN_MODES)})")
    scn = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if cfg is None:
        cfg = scenario_config(scn, default_sim_config())
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    png = Path(png_path) if png_path is not None else out_dir / f"{scn.name}_hil.png"
    return asyncio.run(_run(scn, cfg, can_mode, out_dir, progress, vda5050, duration, on_ready, png))


async def _run(scn: Scenario, base_cfg: Config, can_mode: str, out_dir: Path, progress, vda5050=None,
               duration: Optional[float] = None, on_ready=None, png_path: Optional[Path] = None) -> HilResult:
    from agv_runtime.devtools.mock_lidar import MockLms111
    from agv_runtime.runtime.app import RuntimeApp

    grid = load_scenario_map(scn)
    world = scn.world(grid)
    field_ = ClearanceField(world, base_cfg.robot.radius)
    li = base_cfg.lidar
    model = scn.lidar.model(mount=Pose2D(li.mount_x, li.mount_y, li.mount_yaw), upside_down=li.upside_down)
    d = base_cfg.drives
    geom = DriveGeometry(d.wheel_radius, d.track_width)
    truth = {"state": RobotState(scn.start)}
    feed = LidarFeed(world, model, lambda t: truth["state"].pose, seed=0)
    procs: list[subprocess.Popen] = []
    # The world's compiled kernels (ray cast, people's routes, contact check) run once here: on a
    # cold numba cache they would otherwise compile inside the event loop the runtime shares.
    LidarFeed(world, model, lambda t: scn.start, seed=0)(0.0)  # its own noise stream, not the run's
    check_motion(field_, np.array([[scn.start.x, scn.start.y, scn.start.theta]]), np.array([0.0]))
    mock_lidar = MockLms111("127.0.0.1", 0, li.dialect, scn.lidar.frequency, scn.lidar.resolution, source=feed)
    wheels = None
    mock_drive = None
    zsession = None
    app = None
    app_task = None
    try:
        await mock_lidar.start()
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        iface, channel, wheels, mock_drive = await asyncio.to_thread(_start_can, can_mode, base_cfg, procs)
        zport = free_port()
        cfg = hil_config(base_cfg, scn, lidar_port=mock_lidar.port, can_interface=iface, can_channel=channel,
                         zenoh_port=zport, out_dir=out_dir, vda5050=vda5050)
        ticks: dict[str, Any] = {"first": None, "last": None}  # times (s), "rejected": why
        stop = asyncio.Event()
        if vda5050 is not None and threading.current_thread() is threading.main_thread():
            import signal

            for sig in (signal.SIGTERM, signal.SIGINT):
                with contextlib.suppress(ValueError, RuntimeError, NotImplementedError):
                    loop.add_signal_handler(sig, stop.set)

        def observer(rep) -> None:
            for e in rep.output.events:  # the runtime refused the goal: say why, do not idle on
                if str(e).startswith("goal rejected:") and ticks.get("rejected") is None:
                    ticks["rejected"] = str(e).removeprefix("goal rejected:").strip()
            if ticks["first"] is None:
                ticks["first"] = loop.time() - t0
                if on_ready is not None:
                    on_ready(app)
            ticks["last"] = rep

        app = RuntimeApp(cfg, grid=grid, observer=observer, install_signals=False, env={},
                         run_metadata={"scenario": scn.name, "hil_can_mode": can_mode})
        app_task = loop.create_task(app.run())
        goals = () if vda5050 is not None else tuple(scn.goals)
        until = None
        if vda5050 is not None:
            def until(t: float) -> bool:
                return stop.is_set() or (duration is not None and ticks["first"] is not None
                                         and t - ticks["first"] >= duration)
        result = await _world(scn, cfg, world, field_, geom, truth, wheels, loop, t0, app, app_task, ticks,
                              progress, lambda: zsession, goals=goals, until=until)
    finally:
        if app is not None and app_task is not None:
            app.request_stop("HIL run finished")
            with contextlib.suppress(BaseException):
                await asyncio.wait_for(app_task, 5.0)
        with contextlib.suppress(BaseException):
            await mock_lidar.stop()
        if wheels is not None:
            with contextlib.suppress(Exception):
                wheels.close()
        if mock_drive is not None:
            with contextlib.suppress(Exception):
                mock_drive.stop()
        for p in reversed(procs):
            p.terminate()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        if zsession is not None:
            zsession.close()
    track, contact, goal_times, min_clear, path_len, end_t = result
    stats = app.stats.summary()
    comp = stats["compute_ms"]
    first = ticks["first"] or 0.0
    reached = len(goal_times) == len(scn.goals) if vda5050 is None else contact is None
    summary = SimSummary(
        reached=reached,
        collision=contact is not None,
        time_s=float((goal_times[-1] if reached and goal_times else end_t) - first),
        path_length_m=float(path_len),
        min_clearance_m=float(min_clear),
        ticks=int(app.tick_index),
        tick_ms_p50=float(comp["p50"] or 0.0),
        tick_ms_p99=float(comp["p99"] or 0.0),
        replans=int(app.counters.replans),
        stop_events=int(app.counters.stop_events),
        extra={"goals_reached": len(goal_times), "collision_moving": truth.get("collision_moving"),
               "can_mode": can_mode, "overruns": stats["overruns"],
               "stop_reasons": dict(sorted(app.counters.stop_reasons.items())),
               **({"end": "goal_rejected", "failure_reason": ticks["rejected"]} if ticks.get("rejected") else {}),
               "jitter_ms_p99": stats["jitter_ms"]["p99"], "scan_age_ms_p99": stats["scan_age_ms"]["p99"],
               "recorder_dropped": app.recorder.status.dropped if app.recorder else 0},
    )
    mcaps = list(app.recorder.files) if app.recorder is not None else []
    png = None
    with contextlib.suppress(Exception):
        from agv_runtime.devtools.sim.plot import plot_run

        plan = app.plan_path
        png = plot_run(png_path or out_dir / f"{scn.name}_hil.png", grid, world=world,
                       planned_path_xy=None if plan is None else plan[0], key_points_xy=None if plan is None else plan[1],
                       track_xy=track[:, 1:3], start=(scn.start.x, scn.start.y), goals=scn.goals if vda5050 is None else [],
                       contact_xy=None if contact is None else contact[1:], robot_radius=cfg.robot.radius,
                       t_end=float(track[-1, 0]),
                       title=f"HIL {scn.name}: {'reached' if reached else 'not reached'}"
                             f"{', collision' if contact else ''} ({summary.time_s:.1f} s)")
    return HilResult(summary, mcaps, png, track, contact, [g - first for g in goal_times], app.diagnostics())


async def _world(scn, cfg, world, field_, geom, truth, wheels, loop, t0, app, app_task, ticks, progress, _z,
                 goals=None, until=None):
    """Step the true robot until all goals are reached, a collision, or the time limit; with no
    ``goals`` until ``until(t)`` (world s) says so, or a collision."""
    goals = tuple(scn.goals) if goals is None else tuple(goals)
    import zenoh

    tol = cfg.planner.local.goal_tolerance
    state: RobotState = truth["state"]
    first = check_motion(field_, np.array([[state.pose.x, state.pose.y, state.pose.theta]]), np.array([0.0]))
    min_clear = first.min_clearance
    contact = (0.0, state.pose.x, state.pose.y) if first.collided else None
    track = [(0.0, state.pose.x, state.pose.y, state.pose.theta)]
    path_len = 0.0
    goal_idx = 0
    goal_times: list[float] = []
    last = loop.time()
    next_progress = last
    session = None
    arrived_since = None
    max_obs = world.max_obstacle_speed()
    try:
        while contact is None:
            await asyncio.sleep(WORLD_STEP)
            now = loop.time()
            dt = now - last
            last = now
            t = now - t0
            if app_task.done():
                break
            left, right = wheels.speeds(dt)
            travel = (max(abs(left), abs(right)) * geom.wheel_radius + max_obs) * dt
            n = min(200, max(1, math.ceil(travel / 0.01)))
            state, sub = step_robot(state, left, right, dt, geom, substeps=n)
            truth["state"] = state
            sub_t = (t - dt) + dt * np.arange(1, n + 1) / n
            chk = check_motion(field_, sub[1:], sub_t)
            min_clear = min(min_clear, chk.min_clearance)
            seg = np.diff(sub[:, :2], axis=0)
            path_len += float(np.hypot(seg[:, 0], seg[:, 1]).sum())
            track.append((t, state.pose.x, state.pose.y, state.pose.theta))
            if chk.collided:
                c = sub[1 + chk.first_contact_index]
                contact = (chk.first_contact_time, float(c[0]), float(c[1]))
                rep = ticks["last"]
                cmd_v = 0.0 if rep is None else float(rep.output.command.v)
                true_v = 0.5 * geom.wheel_radius * (state.left_rad_s + state.right_rad_s)
                truth["collision_moving"] = abs(true_v) > MOVING_SPEED or abs(cmd_v) > MOVING_SPEED
                break
            if not goals:
                if until is not None and until(t):
                    break
                if progress is not None and now >= next_progress:
                    next_progress = now + 0.5
                    rep = ticks["last"]
                    speed, omega = track_motion(track)
                    progress(Progress(t, 0, math.nan, speed, omega,
                                      "starting" if rep is None else rep.output.safety.health.value,
                                      "starting" if rep is None else rep.output.mode))
                continue
            gx, gy = goals[goal_idx]
            dist = math.hypot(gx - state.pose.x, gy - state.pose.y)
            rep = ticks["last"]
            says_arrived = rep is not None and rep.output.mode == "arrived"
            if dist < tol or (says_arrived and dist < tol + ARRIVAL_SLACK):
                goal_times.append(t)
                goal_idx += 1
                if goal_idx == len(goals):
                    break
                if session is None:
                    zc = zenoh.Config()
                    zc.insert_json5("mode", '"peer"')
                    zc.insert_json5("scouting/multicast/enabled", "false")
                    zc.insert_json5("scouting/gossip/enabled", "false")
                    zc.insert_json5("listen/endpoints", "[]")
                    zc.insert_json5("connect/endpoints", json.dumps(list(cfg.telemetry.zenoh.listen)))
                    session = zenoh.open(zc)
                    await asyncio.sleep(0.3)  # let the link come up before the put
                nx, ny = goals[goal_idx]
                session.put(f"agv/{cfg.telemetry.robot_id}/cmd/goal", json.dumps({"x": nx, "y": ny}))
            # The robot thinks it has arrived but the truth is not within the tolerance (its pose
            # estimate is off by more): it will not move again, so end the run, not reached.
            if says_arrived and dist >= tol + ARRIVAL_SLACK:
                arrived_since = t if arrived_since is None else arrived_since
                if t - arrived_since > ARRIVED_HOLD:
                    break
            else:
                arrived_since = None
            if rep is not None and rep.output.mode == "failed":
                break  # the runtime gave the goal up (its reason is in its log and diagnostics)
            if ticks.get("rejected") is not None:
                break  # the runtime refused the goal (e.g. unreachable): it would idle to the time limit
            first_tick = ticks["first"]
            if first_tick is not None and t - first_tick > scn.time_limit:
                break
            if progress is not None and now >= next_progress:
                next_progress = now + 0.5
                rep = ticks["last"]
                speed, omega = track_motion(track)
                progress(Progress(t, goal_idx, dist, speed, omega,
                                  "starting" if rep is None else rep.output.safety.health.value,
                                  "starting" if rep is None else rep.output.mode))
    finally:
        if session is not None:
            session.close()
    return np.asarray(track), contact, goal_times, min_clear, path_len, loop.time() - t0
