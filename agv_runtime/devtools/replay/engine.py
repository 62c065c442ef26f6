"""Re-run a recorded run: decoders and planner on the logged raw inputs, tick by tick.

For each ``/runtime/tick`` record, in order:

1. plan outcomes the log delivered before this tick are recomputed with
   :meth:`RuntimeCore.compute_plan` for the job this replay's core asked for under that id, and
   delivered at the same place; a job the log never asked for (only possible once the replay
   diverged, e.g. with ``--set``) is computed and delivered before the next tick, as the
   simulator does;
2. the scan is decoded again from the referenced raw telegram with
   ``agv_runtime.drivers.lms111.decode_frame`` (mount and range limits from the config, the logged stamp);
3. odometry is decoded again from every ``/can/rx`` frame up to the record's ``can_rx_seq``
   with the drive driver's :class:`~agv_runtime.drivers.cia402.feedback.FeedbackDecoder`, and compared with
   the logged value (``logged_odometry=True`` feeds the logged value instead);
4. :meth:`RuntimeCore.tick` runs on the rebuilt :class:`TickInputs`, and its
   :class:`TickResult` is compared field by field, bit for bit, with the logged one.

With the recorded config the commands must match exactly; with overrides the replay is open
loop: the robot's logged sensor data are fed unchanged, so it shows what the other parameters
would have commanded from the same observations. Units: s, m, rad, rad/s; map frame.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from agv_runtime.config import Config
from agv_runtime.devtools.replay.log import LogContents
from agv_runtime.drivers.cia402.feedback import FeedbackDecoder
from agv_runtime.drivers.lms111 import DecodeError, MountPose, decode_frame
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.runtime import tick_record as tr
from agv_runtime.runtime.core import PlanJob, RuntimeCore, TickInputs
from agv_runtime.runtime.device_settings import drive_settings, lidar_settings
from agv_runtime.types import Scan, WheelOdometry

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class Divergence:
    """The first tick whose outputs differ: index in the log, tick number, time, the field
    (``field: recorded ..., replayed ...``), both commands, and the inputs known to differ at
    or before it."""

    index: int
    tick: int
    now: float
    difference: str
    logged_command: tuple[float, float]
    replayed_command: tuple[float, float]
    inputs: tuple[str, ...]


@dataclass
class ReplayResult:
    ticks: int  # records in the log
    replayed: int  # ticks actually re-run
    times: np.ndarray  # (n,) tick times (s)
    logged_commands: np.ndarray  # (n, 2) v, omega
    replayed_commands: np.ndarray  # (n, 2)
    logged_wheels: np.ndarray  # (n, 2) left, right rad/s
    replayed_wheels: np.ndarray
    poses: np.ndarray  # (n, 3) the replayed pose estimate (NaN before the first)
    differing_ticks: list[int] = field(default_factory=list)  # indices whose outputs differ
    command_differing: int = 0  # ticks whose wheel command differs bit-wise
    first: Optional[Divergence] = None
    input_differences: list[str] = field(default_factory=list)  # in tick order, first ones kept
    input_difference_count: int = 0
    stopped: Optional[str] = None  # why the replay ended before the last record
    plans: list[tuple[float, np.ndarray]] = field(default_factory=list)  # (tick time, path) replayed
    odometry_stamp_only: int = 0  # ticks where only the odometry stamp differed (see Replayer._odometry)
    replans: int = 0
    wall_s: float = 0.0

    @property
    def match(self) -> bool:
        return self.first is None and self.stopped is None and self.replayed == self.ticks


_KEEP_INPUT_DIFFS = 20


class Replayer:
    """One replay of ``log`` under ``cfg`` on ``grid`` (see the module docstring)."""

    def __init__(self, log: LogContents, cfg: Config, grid: GridMap, logged_odometry: bool = False):
        self.log = log
        self.cfg = cfg
        self.grid = grid
        self.logged_odometry = logged_odometry
        self.core = RuntimeCore(cfg, grid)
        self.decoder = FeedbackDecoder.from_settings(drive_settings(cfg.drives))
        self.mount = MountPose.from_settings(lidar_settings(cfg.lidar))
        self._can_pos = 0
        self._gap_from: Optional[int] = None  # first seq of a gap in /can/rx not closed yet
        self.stamp_only = 0  # ticks whose re-decoded odometry differed from the log only in its stamp
        self._scan_cache: tuple[int, Optional[Scan]] = (-1, None)
        self._jobs: dict[int, PlanJob] = {}
        self._logged_jobs = {r.result.plan_job.job_id: (i, r.result.plan_job) for i, r in enumerate(log.ticks)
                             if r.result.plan_job is not None}
        self._own: list[PlanJob] = []  # jobs to deliver before the next tick (not the log's)
        self._input_notes: list[str] = []
        self._input_count = 0

    # ---- inputs ----------------------------------------------------------------------------
    def _note(self, k: int, rec: tr.TickRecord, text: str) -> None:
        self._input_count += 1
        if len(self._input_notes) < _KEEP_INPUT_DIFFS:
            self._input_notes.append(f"tick {rec.tick} (t={rec.now:.3f} s): {text}")

    def _scan(self, k: int, rec: tr.TickRecord) -> tuple[Optional[Scan], Optional[str]]:
        """The decoded scan, or (None, why the replay must stop)."""
        ref = rec.scan
        if ref is None:
            return None, None
        if self._scan_cache[0] == ref.telegram_seq:
            return self._scan_cache[1], None
        tel = self.log.telegrams.get(ref.telegram_seq)
        if tel is None:
            return None, (f"tick {rec.tick} (t={rec.now:.3f} s) uses LiDAR telegram seq {ref.telegram_seq}, "
                          f"which is not in the log")
        li = self.cfg.lidar
        try:
            frame = decode_frame(tel.raw, tel.dialect, self.mount, stamp=ref.stamp, range_min=li.range_min,
                                 range_max=li.range_max, received_at=ref.received_at)
        except DecodeError as exc:
            return None, f"tick {rec.tick}: LiDAR telegram seq {ref.telegram_seq} does not decode: {exc}"
        self._scan_cache = (ref.telegram_seq, frame.scan)
        return frame.scan, None

    def _odometry(self, k: int, rec: tr.TickRecord) -> Optional[WheelOdometry]:
        ref = rec.odometry
        if ref is None:
            return None
        frames = self.log.can_rx
        expect = frames[self._can_pos - 1].seq + 1 if self._can_pos else (frames[0].seq if frames else 0)
        while self._can_pos < len(frames) and frames[self._can_pos].seq <= ref.can_rx_seq:
            fr = frames[self._can_pos]
            if fr.seq != expect:
                first = expect if self._gap_from is None else self._gap_from
                self._note(k, rec, f"/can/rx frames {first}..{fr.seq - 1} are missing from the log")
                self._gap_from = None
            expect = fr.seq + 1
            self.decoder.on_frame(fr.arbitration_id, fr.data, fr.stamp, extended=fr.extended, remote=fr.remote,
                                  error=fr.error)
            self._can_pos += 1
        if expect <= ref.can_rx_seq and self._gap_from is None:
            # The gap is still open: name it now, its end when the frames resume.
            self._gap_from = expect
            self._note(k, rec, f"/can/rx frames from seq {expect} are missing from the log "
                               f"(this tick needs frames up to seq {ref.can_rx_seq})")
        logged = ref.odometry
        if self.decoder.frames == 0:
            self._note(k, rec, "odometry: no TPDO frame in the log before this tick; using the logged value")
            return logged
        replayed = self.decoder.odometry(self.cfg.drives.wheel_radius)
        if replayed != logged:
            if (replayed.left_m, replayed.right_m) == (logged.left_m, logged.right_m) and self._gap_from is None:
                # Same wheel travel, another stamp: the recording stamped its /can/rx frames
                # later than the controller received them. The travel is re-decoded; the
                # receipt time the controller used is the one in the tick record.
                self.stamp_only += 1
                replayed = WheelOdometry(logged.stamp, replayed.left_m, replayed.right_m)
            else:
                self._note(k, rec, f"odometry re-decoded from /can/rx up to seq {ref.can_rx_seq} is "
                                   f"(t={replayed.stamp!r}, L={replayed.left_m!r}, R={replayed.right_m!r}) m, "
                                   f"logged (t={logged.stamp!r}, L={logged.left_m!r}, R={logged.right_m!r})")
        return logged if self.logged_odometry else replayed

    def _deliver(self, k: int, rec: tr.TickRecord) -> None:
        for job in self._own:
            self.core.deliver_plan(self._compute(job))
        self._own = []
        for d in rec.delivered:
            asked = self._jobs.pop(d.job_id, None)
            if asked is None:
                self._note(k, rec, f"the log delivers plan job {d.job_id}, which this replay did not ask for")
                continue
            outcome = self._compute(asked)
            if (outcome.plan is not None) != d.ok or (not d.ok and outcome.error != d.error):
                got = "a plan" if outcome.plan is not None else f"error {outcome.error!r}"
                want = "a plan" if d.ok else f"error {d.error!r}"
                self._note(k, rec, f"plan job {d.job_id} ({asked.reason}): the log got {want}, the replay {got}")
            self.core.deliver_plan(outcome)

    def _compute(self, job: PlanJob):
        outcome = self.core.compute_plan(job)
        if outcome.plan is not None:
            self._plans.append((self._now, np.asarray(outcome.plan.path_xy, dtype=float)))
            if job.reason != "goal":
                self._replans += 1
        return outcome

    def _ask(self, k: int, job: Optional[PlanJob]) -> None:
        if job is None:
            return
        logged = self._logged_jobs.get(job.job_id)
        if logged is not None and logged[0] == k:
            self._jobs[job.job_id] = job  # delivered where the log delivers it (or never)
        else:
            self._own.append(job)

    # ---- the loop --------------------------------------------------------------------------
    def run(self, progress: Optional[Progress] = None) -> ReplayResult:
        recs = self.log.ticks
        n = len(recs)
        times = np.full(n, np.nan)
        lc = np.full((n, 2), np.nan)
        rc = np.full((n, 2), np.nan)
        lw = np.full((n, 2), np.nan)
        rw = np.full((n, 2), np.nan)
        poses = np.full((n, 3), np.nan)
        self._plans: list[tuple[float, np.ndarray]] = []
        self._replans = 0
        self._now = recs[0].now if recs else 0.0
        res = ReplayResult(n, 0, times, lc, rc, lw, rw, poses)
        t_start = time.perf_counter()
        step = max(1, n // 200)
        for k, rec in enumerate(recs):
            if progress is not None and k % step == 0:
                progress(k, n)
            self._now = rec.now
            self._deliver(k, rec)
            scan, stop = self._scan(k, rec)
            if stop is not None:
                res.stopped = stop
                break
            odo = self._odometry(k, rec)
            inp = TickInputs(now=rec.now, scan=scan, scan_seq=-1 if rec.scan is None else rec.scan.telegram_seq,
                             odometry=odo, odometry_seq=-1 if rec.odometry is None else rec.odometry.seq,
                             drive_fault=rec.drive_fault, lidar_connected=rec.lidar_connected,
                             overrun_streak=rec.overrun_streak, commands=rec.commands)
            out = self.core.tick(inp)
            self._ask(k, out.plan_job)
            got = tr.TickResult.of(out)
            times[k] = rec.now
            lc[k] = rec.result.command
            rc[k] = got.command
            lw[k] = rec.result.wheels
            rw[k] = got.wheels
            if out.pose is not None:
                p = out.pose.pose
                poses[k] = (p.x, p.y, p.theta)
            res.replayed = k + 1
            if got.command != rec.result.command or got.wheels != rec.result.wheels:
                res.command_differing += 1
            diff = tr.first_difference(rec.result, got)
            if diff is not None:
                res.differing_ticks.append(k)
                if res.first is None:
                    res.first = Divergence(k, rec.tick, rec.now, diff, rec.result.command, got.command,
                                           tuple(self._input_notes))
        if progress is not None:
            progress(res.replayed, n)
        res.wall_s = time.perf_counter() - t_start
        res.input_differences = list(self._input_notes)
        res.input_difference_count = self._input_count
        res.plans = self._plans
        res.replans = self._replans
        res.odometry_stamp_only = self.stamp_only
        return res
