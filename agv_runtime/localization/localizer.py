"""Map-based localization (pure): wheel odometry prediction fused with scan-to-map matching.

Frames and units: map frame, metres, radians (REP-103); times are the caller's stamps (s).
Implements :class:`agv_runtime.localization.interface.PoseEstimator`.

How it works
- Odometry is integrated in its own "odom" frame; the estimate is ``map_from_odom ⊕ odom``, so
  odometry moves the pose smoothly between corrections (as in ROS's map -> odom -> base_link).
- An extended Kalman filter on the map pose carries a 3 x 3 covariance: each wheel increment
  adds noise proportional to the wheel travel (``odom_noise`` per sqrt(m)); each accepted scan
  match is a full-pose measurement whose covariance comes from the matcher (point-to-surface
  normal matrix, with ``match_std_*`` floors). A correction outside the ``innovation_gate`` is
  rejected while tracking, so a single bad match cannot teleport the robot; the rejection widens
  the covariance by the disagreement, so a second match that agrees with the first is taken.
- A scan is placed at its own stamp by interpolating the odometry history, so a scan that is a
  few ticks old corrects the pose it was taken from.
- Confidence: each matched scan's score (mean likelihood in [0, 1]) maps linearly from
  ``score_floor`` (0) to ``score_good`` (1), smoothed with time constant
  ``confidence_time_constant``. Below ``min_confidence`` for ``lost_time`` -> ``lost`` (the
  safety supervisor stops the robot); it clears when confidence is back at ``recover_confidence``.
- Searching: after a rough reset and while lost, each matched scan runs the global search (the
  wide window around the current estimate); a result scoring at least ``accept_score`` is taken
  as the pose outright and tracking resumes. A search that finds nothing that good counts as
  confidence 0 for that scan. While tracking, a scan whose match scores below
  ``min_match_score`` (the pose may have left the tracking window: slip, a bump) is searched
  again in the wide window, and taken from there only at ``accept_score``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, Optional

import numpy as np

from agv_runtime.config.sections.localization import LocalizationConfig
from agv_runtime.control.odometry import integrate_wheel_travel
from agv_runtime.localization.interface import PoseEstimate, PoseEstimator, WheelOdometry
from agv_runtime.localization.likelihood_field import likelihood_field_for
from agv_runtime.localization.scan_matcher import CorrelativeScanMatcher, MatchResult, SearchWindow
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.types import Pose2D, Scan, wrap_angle

if TYPE_CHECKING:
    from agv_runtime.config import Config

N_LEVELS = 4  # resolution levels of the likelihood pyramid: 1, 2, 4, 8 cells

Mode = Literal["uninitialised", "searching", "tracking"]


@dataclass(frozen=True)
class LocalizationStatus:
    """What the localizer knows about its own state, for diagnostics, telemetry and safety.

    ``mode``: "uninitialised" (no reset yet), "searching" (global search each scan), "tracking".
    ``lost``: confidence has been below ``min_confidence`` for ``lost_time``; stop the robot.
    ``match_score``: score of the newest matched scan (None before the first).
    ``std_x``/``std_y`` (m), ``std_theta`` (rad): square roots of the filter covariance diagonal.
    Counters: scans matched, corrections applied, corrections rejected by the gate, scans skipped
    (rate limit), scans with too few points, tracking matches searched again in the wide window.
    """

    stamp: float
    mode: Mode
    confidence: float
    lost: bool
    match_score: Optional[float]
    last_match_stamp: Optional[float]
    std_x: float
    std_y: float
    std_theta: float
    matched: int
    corrected: int
    rejected: int
    skipped: int
    sparse: int
    widened: int

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class ScanMatchLocalizer:
    """The map-based localizer on ``grid`` for a robot with wheel track ``track_width`` (m)."""

    def __init__(self, grid: GridMap, cfg: LocalizationConfig, track_width: float):
        if not track_width > 0:
            raise ValueError(f"track_width must be > 0 m, got {track_width!r}")
        self.cfg = cfg
        self.track_width = float(track_width)
        self.grid = grid
        self.field = likelihood_field_for(
            grid, cfg.sigma, cfg.max_distance, N_LEVELS, max(cfg.global_search_linear, cfg.search_linear)
        )
        self.matcher = CorrelativeScanMatcher(self.field, cfg.angular_resolution, cfg.refine_iterations)
        self.tracking_window = SearchWindow(cfg.search_linear, cfg.search_angular, cfg.search_keep, cfg.coarse_points)
        self.global_window = SearchWindow(
            cfg.global_search_linear, cfg.global_search_angular, cfg.global_search_keep, cfg.coarse_points
        )
        # Odometry frame state.
        self._odom = Pose2D(0.0, 0.0, 0.0)
        self._last_wheels: Optional[WheelOdometry] = None
        self._history: deque[tuple[float, float, float, float]] = deque()
        # Map frame state.
        self._map_from_odom: Optional[Pose2D] = None
        self._cov = np.zeros((3, 3))
        self._stamp = 0.0
        self._v = 0.0
        self._omega = 0.0
        self._mode: Mode = "uninitialised"
        self._confidence = 0.0
        self._confidence_stamp: Optional[float] = None
        self._low_since: Optional[float] = None
        self._lost = False
        self._last_scan_stamp: Optional[float] = None
        self._last_match: Optional[MatchResult] = None
        self._last_match_stamp: Optional[float] = None
        self._counts = {"matched": 0, "corrected": 0, "rejected": 0, "skipped": 0, "sparse": 0, "widened": 0}

    # -- PoseEstimator ----------------------------------------------------------------------

    def reset(self, pose: Pose2D, stamp: float, rough: Optional[bool] = None) -> None:
        """Set the pose. ``rough`` (default ``cfg.initial_pose_rough``): the next scans run the
        global search around ``pose`` and confidence starts at 0; otherwise the pose is trusted
        (confidence 1) and tracking goes on from it."""
        rough = self.cfg.initial_pose_rough if rough is None else bool(rough)
        self._map_from_odom = pose.compose(self._odom.inverse())
        self._stamp = max(self._stamp, float(stamp))
        self._lost = False
        self._low_since = None
        self._confidence_stamp = float(stamp)
        if rough:
            lin, ang = self.cfg.global_search_linear / 2.0, self.cfg.global_search_angular / 2.0
            self._cov = np.diag([lin * lin, lin * lin, ang * ang])
            self._mode = "searching"
            self._confidence = 0.0
            self._low_since = float(stamp)
        else:
            self._cov = np.diag([self.cfg.match_std_xy**2, self.cfg.match_std_xy**2, self.cfg.match_std_theta**2])
            self._mode = "tracking"
            self._confidence = 1.0
        self._last_scan_stamp = None

    def update_odometry(self, odom: WheelOdometry) -> None:
        last, self._last_wheels = self._last_wheels, odom
        if last is None:
            self._push_history(odom.stamp)
            return
        d_left = odom.left_m - last.left_m
        d_right = odom.right_m - last.right_m
        before = self._odom
        self._odom = integrate_wheel_travel(before, d_left, d_right, self.track_width)
        dt = odom.stamp - last.stamp
        if dt > 0:
            self._v = 0.5 * (d_left + d_right) / dt
            self._omega = (d_right - d_left) / self.track_width / dt
        self._stamp = max(self._stamp, odom.stamp)
        self._push_history(odom.stamp)
        if self._map_from_odom is not None:
            theta_map = self._map_from_odom.theta + before.theta
            self._cov = _propagate(self._cov, theta_map, d_left, d_right, self.track_width, self.cfg.odom_noise)
            self._update_lost(self._stamp)

    def update_scan(self, scan: Scan) -> None:
        if self._map_from_odom is None:
            return
        stamp = float(scan.stamp)
        # 10 % slack so that stamp jitter does not skip every other scan at a matching rate.
        if self._last_scan_stamp is not None and 0.0 <= stamp - self._last_scan_stamp < 0.9 * self.cfg.update_period:
            self._counts["skipped"] += 1
            return
        self._last_scan_stamp = stamp
        pts = _points(scan)
        odom_at_scan = self._odom_at(stamp)
        prior = self._map_from_odom.compose(odom_at_scan)
        if pts.shape[0] < self.cfg.min_points:
            self._counts["sparse"] += 1
            self._update_confidence(0.0, stamp)
            return
        searching = self._mode == "searching"
        result = self.matcher.match(pts, prior, self.global_window if searching else self.tracking_window)
        if not searching and result.score < self.cfg.min_match_score:
            # The pose may have left the tracking window (wheel slip, a bump): look wider, but
            # take what is found there only if it is as convincing as an acquisition.
            self._counts["widened"] += 1
            wide = self.matcher.match(pts, prior, self.global_window)
            if wide.score >= self.cfg.accept_score:
                result = wide
                searching = True
        self._counts["matched"] += 1
        self._last_match = result
        self._last_match_stamp = stamp
        quality = _clip01((result.score - self.cfg.score_floor) / (self.cfg.score_good - self.cfg.score_floor))
        if searching:
            if result.score >= self.cfg.accept_score:
                self._set_map_pose(result.pose, odom_at_scan)
                self._cov = self._measurement_cov(result)
                self._mode = "tracking"
                self._counts["corrected"] += 1
                self._confidence = quality
                self._confidence_stamp = stamp
                self._update_lost(stamp)
                return
            # The best of a wide search that is not good enough says nothing about where we are.
            quality = 0.0
        elif result.score >= self.cfg.min_match_score:
            if self._correct(prior, result, odom_at_scan):
                self._counts["corrected"] += 1
            else:
                self._counts["rejected"] += 1
        self._update_confidence(quality, stamp)

    def estimate(self) -> Optional[PoseEstimate]:
        if self._map_from_odom is None:
            return None
        pose = self._map_from_odom.compose(self._odom)
        return PoseEstimate(pose, self._stamp, self._confidence, self._v, self._omega)

    # -- extras -----------------------------------------------------------------------------

    @property
    def lost(self) -> bool:
        """True once confidence has stayed below ``min_confidence`` for ``lost_time``."""
        return self._lost

    @property
    def confidence(self) -> float:
        return self._confidence

    @property
    def covariance(self) -> np.ndarray:
        """3 x 3 covariance of the map pose (x, y in m^2, theta in rad^2)."""
        return self._cov.copy()

    @property
    def last_match(self) -> Optional[MatchResult]:
        return self._last_match

    def status_dict(self) -> dict[str, Any]:
        return self.status().as_dict()

    def status(self) -> LocalizationStatus:
        sd = np.sqrt(np.maximum(np.diag(self._cov), 0.0))
        return LocalizationStatus(
            stamp=self._stamp,
            mode=self._mode,
            confidence=self._confidence,
            lost=self._lost,
            match_score=None if self._last_match is None else self._last_match.score,
            last_match_stamp=self._last_match_stamp,
            std_x=float(sd[0]),
            std_y=float(sd[1]),
            std_theta=float(sd[2]),
            **self._counts,
        )

    # -- internals --------------------------------------------------------------------------

    def _correct(self, prior: Pose2D, result: MatchResult, odom_at_scan: Pose2D) -> bool:
        """EKF update with the match as a full-pose measurement; False if gated out."""
        R = self._measurement_cov(result)
        P = self._cov
        innov = np.array([result.pose.x - prior.x, result.pose.y - prior.y, wrap_angle(result.pose.theta - prior.theta)])
        S = P + R
        try:
            S_inv = np.linalg.inv(S)
        except np.linalg.LinAlgError:
            return False
        if float(innov @ S_inv @ innov) > self.cfg.innovation_gate:
            # Widen the prior by the disagreement: one outlier is ignored, but if the next match
            # says the same (the robot was pushed, the filter was overconfident) it gets through.
            self._cov = P + np.diag(innov * innov)
            return False
        K = P @ S_inv
        dx = K @ innov
        fused = Pose2D(prior.x + dx[0], prior.y + dx[1], float(wrap_angle(prior.theta + dx[2])))
        I_K = np.eye(3) - K
        self._cov = I_K @ P @ I_K.T + K @ R @ K.T  # Joseph form: stays symmetric positive
        self._set_map_pose(fused, odom_at_scan)
        return True

    def _measurement_cov(self, result: MatchResult) -> np.ndarray:
        floor = np.diag([self.cfg.match_std_xy**2, self.cfg.match_std_xy**2, self.cfg.match_std_theta**2])
        cov = floor if result.covariance is None else result.covariance + floor
        if result.covariance is None:
            cov = cov * 100.0  # no geometric constraint: a weak measurement
        sym: np.ndarray = 0.5 * (cov + cov.T)
        return sym

    def _set_map_pose(self, pose: Pose2D, odom_at: Pose2D) -> None:
        self._map_from_odom = pose.compose(odom_at.inverse())

    def _update_confidence(self, quality: float, stamp: float) -> None:
        last = self._confidence_stamp
        dt = 0.0 if last is None else max(stamp - last, 0.0)
        alpha = 1.0 - math.exp(-dt / self.cfg.confidence_time_constant) if last is not None else 1.0
        self._confidence = _clip01(self._confidence + alpha * (quality - self._confidence))
        self._confidence_stamp = stamp if last is None else max(last, stamp)
        self._update_lost(stamp)

    def _update_lost(self, stamp: float) -> None:
        c = self._confidence
        if c >= self.cfg.recover_confidence:
            self._low_since = None
            self._lost = False
        elif c < self.cfg.min_confidence:
            if self._low_since is None:
                self._low_since = stamp
            if not self._lost and stamp - self._low_since >= self.cfg.lost_time:
                self._lost = True
                self._mode = "searching"

    def _push_history(self, stamp: float) -> None:
        o = self._odom
        h = self._history
        if h and stamp < h[-1][0]:
            h.clear()  # time went backwards (a new run): start over
        h.append((float(stamp), o.x, o.y, o.theta))
        while len(h) > 2 and h[-1][0] - h[1][0] >= self.cfg.history:
            h.popleft()

    def _odom_at(self, stamp: float) -> Pose2D:
        """Odometry-frame pose at ``stamp``, interpolated in the history (clamped at its ends)."""
        h = self._history
        if not h or stamp >= h[-1][0]:
            return self._odom
        if stamp <= h[0][0]:
            t, x, y, th = h[0]
            return Pose2D(x, y, th)
        # History is short (about cfg.history / odometry period entries): a reverse scan is cheap.
        for k in range(len(h) - 1, 0, -1):
            t0, x0, y0, th0 = h[k - 1]
            t1, x1, y1, th1 = h[k]
            if t0 <= stamp <= t1:
                f = 0.0 if t1 == t0 else (stamp - t0) / (t1 - t0)
                dth = float(wrap_angle(th1 - th0))
                return Pose2D(x0 + f * (x1 - x0), y0 + f * (y1 - y0), float(wrap_angle(th0 + f * dth)))
        return self._odom


def _propagate(P: np.ndarray, theta: float, d_left: float, d_right: float, track: float, noise: float) -> np.ndarray:
    """EKF prediction of the map-pose covariance over one wheel increment (exact-arc midpoint model)."""
    ds = 0.5 * (d_left + d_right)
    dth = (d_right - d_left) / track
    phi = theta + 0.5 * dth
    c, s = math.cos(phi), math.sin(phi)
    G = np.array([[1.0, 0.0, -ds * s], [0.0, 1.0, ds * c], [0.0, 0.0, 1.0]])
    k = ds / (2.0 * track)
    V = np.array([[0.5 * c + k * s, 0.5 * c - k * s], [0.5 * s - k * c, 0.5 * s + k * c], [-1.0 / track, 1.0 / track]])
    Qw = np.diag([noise * noise * abs(d_left) + 1e-12, noise * noise * abs(d_right) + 1e-12])
    cov: np.ndarray = G @ P @ G.T + V @ Qw @ V.T
    return cov


def _points(scan: Scan) -> np.ndarray:
    ok = scan.valid & (scan.ranges < scan.range_max) & (scan.ranges >= scan.range_min)
    r = scan.ranges[ok]
    a = scan.angles[ok]
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def _clip01(x: float) -> float:
    return float(min(max(x, 0.0), 1.0))


def make_pose_estimator(cfg: Config, grid: Optional[GridMap] = None) -> PoseEstimator:
    """The PoseEstimator the config asks for: ``localization.method`` odometry or scan_match.

    ``cfg`` is the full :class:`agv_runtime.config.Config` (track width from ``drives``);
    scan_match needs the map ``grid``.
    """
    from agv_runtime.localization.odometry_estimator import OdometryEstimator

    if cfg.localization.method == "odometry":
        return OdometryEstimator(cfg.drives.track_width)
    if grid is None:
        raise ValueError("localization.method scan_match needs a map (map.file)")
    return ScanMatchLocalizer(grid, cfg.localization, cfg.drives.track_width)
