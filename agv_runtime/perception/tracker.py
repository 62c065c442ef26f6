"""Multi-target tracking of the returns static structure does not explain.

Per scan (:meth:`Tracker.update`): the valid returns within ``max_range`` go to the map frame
with the pose given; those no :class:`~agv_runtime.perception.explain.StaticExplainer` claims are
clustered (:mod:`agv_runtime.perception.clustering`); the clusters are assigned to the tracks'
predicted centres (Hungarian assignment on the negative log-likelihood, gated by the squared
Mahalanobis distance and by distance; clusters left over then take confirmed tracks left over
within the distance gate, so a person who turned round or changed pace behind an occlusion
keeps the id); each track is a constant-velocity Kalman filter
(:mod:`agv_runtime.perception.kalman`).

Life of a track: born tentative from an unassigned cluster, confirmed after ``confirm_hits``
associated scans, coasting (predicted only) through up to ``max_misses`` missed scans and
``max_coast`` seconds while something hides it; deleted after ``tentative_misses`` misses when it
is tentative or when the LiDAR sees through it (returns from beyond its centre: nothing is there,
coasting is for occlusion only). ``moving``: confirmed, the speed above ``moving_speed`` for
``moving_time`` and at least ``moving_distance`` covered meanwhile (pose jitter and the drift of
a box's centre as the view changes give speed without distance); it ends after ``still_time``
below ``still_speed``. Ids are integers 1, 2, ... in order of birth, never reused.

Deterministic: the output is a function of the sequence of (scan, pose, t) and the explainers'
answers; no clock, no randomness, no I/O. Frames and units: map frame (REP-103), metres,
seconds; scans in the robot frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional

import numpy as np
from numba import njit
from scipy.optimize import linear_sum_assignment

from agv_runtime.config.sections.perception import TrackingConfig
from agv_runtime.perception.clustering import Clusters, candidates, cluster_returns
from agv_runtime.perception.explain import StaticExplainer, explained
from agv_runtime.perception.kalman import P, X, innovation_row, predict_row, update_row
from agv_runtime.types import Pose2D, Scan

if TYPE_CHECKING:  # prediction imports this module
    from agv_runtime.perception.prediction import Prediction

# Columns of the state table, one row per live track (column 0 the id, X..X+3 the state
# x, y, vx, vy and P..P+15 its covariance, see agv_runtime.perception.kalman).
ID = 0
RADIUS, HITS, MISSES, BORN, LAST, MOVING, SINCE, REST_X, REST_Y, HIDDEN = range(21, 31)
NCOL = 31

# Indices of the tracker's parameters in the vector handed to the kernels.
(_CONFIRM, _TENTATIVE, _MAX_MISSES, _MAX_COAST, _MOVING_SPEED, _MOVING_TIME, _MOVING_DISTANCE, _STILL_SPEED,
 _STILL_TIME, _RADIUS_W, _MAX_RANGE, _INIT_V, _BLIND_COAST) = range(13)

_NO_MATCH = 1e9
# A cluster whose returns the cluster explainers explain at least this fraction of is static.
CLUSTER_EXPLAINED = 0.5


@dataclass(frozen=True, slots=True)
class Track:
    """One tracked obstacle at time ``stamp`` (s): centre ``x``, ``y`` (m) and velocity ``vx``,
    ``vy`` (m/s), map frame; ``radius`` (m); ``moving`` (see the module doc); ``confirmed``;
    ``age`` since birth (s); ``hits`` associated scans; ``misses`` consecutive scans without a
    cluster (> 0: coasting); ``pos_std`` and ``vel_std`` (m, m/s) RMS over the axes of the
    position and velocity standard deviations; ``cov`` the position covariance
    (xx, xy, yy) (m^2)."""

    id: int
    x: float
    y: float
    vx: float
    vy: float
    radius: float
    moving: bool
    confirmed: bool
    age: float
    hits: int
    misses: int
    stamp: float
    pos_std: float
    vel_std: float
    cov: tuple[float, float, float]

    @property
    def speed(self) -> float:
        """|v| (m/s)."""
        return math.hypot(self.vx, self.vy)


@dataclass(frozen=True, eq=False)
class TrackerOutput:
    """One update's result. ``tracks``: every live track (tentative ones too; see
    ``Track.confirmed``), oldest first. ``beam_track`` (n_beams,) int32: the id of the track
    whose cluster each beam's return belongs to in this scan, -1 for none (the obstacle memory
    skips people with it: look the id up for ``moving``, or use :meth:`beam_mask`).
    ``clusters_xy`` (K, 2) map frame and ``clusters_radius`` (K,) (m): every cluster of this
    scan. ``candidates``: returns within range that no explainer claimed."""

    stamp: float
    tracks: tuple[Track, ...]
    beam_track: np.ndarray
    clusters_xy: np.ndarray
    clusters_radius: np.ndarray
    candidates: int = 0

    def beam_mask(self, moving_only: bool = True) -> np.ndarray:
        """bool (n_beams,): beams on a (moving, by default) track's cluster."""
        if not moving_only:
            return self.beam_track >= 0
        ids = [t.id for t in self.tracks if t.moving]
        return np.isin(self.beam_track, ids) if ids else np.zeros(self.beam_track.shape, dtype=bool)

    def confirmed(self) -> tuple[Track, ...]:
        """The confirmed tracks."""
        return tuple(t for t in self.tracks if t.confirmed)


def pose_at(pose: Pose2D, v: float, omega: float, dt: float) -> Pose2D:
    """``pose`` moved on by body speed ``v`` (m/s) and turn rate ``omega`` (rad/s) for ``dt``
    (s, may be negative: back to an earlier instant), along the exact arc."""
    if dt == 0.0 or (v == 0.0 and omega == 0.0):
        return pose
    dth = omega * dt
    if abs(dth) < 1e-9:
        dx, dy = v * dt, 0.0
    else:
        rad = v / omega
        dx, dy = rad * math.sin(dth), rad * (1.0 - math.cos(dth))
    return pose.compose(Pose2D(dx, dy, dth))


# ----------------------------------------------------------------------------- kernels
@njit(nogil=True, cache=True, inline="always")
def _sigma(sigma: float, occluded: bool, cluster_radius: float, track_radius: float) -> float:  # pragma: no cover - compiled
    """Measurement noise (m) of a cluster centre for a track: a partly hidden cluster's centre
    may be off by up to the obstacle's radius."""
    if occluded:
        r = max(cluster_radius, track_radius)
        return math.sqrt(sigma * sigma + r * r)
    return sigma


@njit(nogil=True, cache=True, inline="always")
def _out_of_view(row: np.ndarray, x0: float, y0: float, cth: float, sth: float, angle_min: float, inc: float,
                 n_beams: int) -> bool:  # pragma: no cover - compiled
    """True when the track's centre lies outside the scanner's field of view (the angles its
    beams cover, one beam's width of slack at each edge)."""
    dx = row[X] - x0
    dy = row[X + 1] - y0
    lx = cth * dx + sth * dy
    ly = -sth * dx + cth * dy
    d = (math.atan2(ly, lx) - angle_min) % (2.0 * math.pi)
    if inc < 0.0 and d > 0.0:
        d -= 2.0 * math.pi
    b = d / inc
    return b < -1.0 or b > n_beams


@njit(nogil=True, cache=True, inline="always")
def _seen_through(row: np.ndarray, x0: float, y0: float, cth: float, sth: float, scan_r: np.ndarray,
                  scan_valid: np.ndarray, angle_min: float, inc: float, max_range: float) -> bool:  # pragma: no cover
    """True when every beam across the middle half of the track's disk returns from beyond its
    centre: the LiDAR sees the floor where the track should be, so nothing is there (a track
    beside or behind something nearer is not seen through)."""
    dx = row[X] - x0
    dy = row[X + 1] - y0
    lx = cth * dx + sth * dy
    ly = -sth * dx + cth * dy
    rho = math.sqrt(lx * lx + ly * ly)
    if rho > max_range or rho <= row[RADIUS]:
        return False
    # Beam index of the bearing, whatever the mounting yaw (angles may pass +-pi).
    d = (math.atan2(ly, lx) - angle_min) % (2.0 * math.pi)  # [0, 2 pi)
    if inc < 0.0 and d > 0.0:
        d -= 2.0 * math.pi
    centre = d / inc
    half = math.asin(0.5 * row[RADIUS] / rho) / abs(inc)
    b0 = int(math.floor(centre - half + 0.5))
    b1 = int(math.floor(centre + half + 0.5))
    if b0 < 0 or b1 >= scan_r.shape[0]:
        return False
    for b in range(b0, b1 + 1):
        if not scan_valid[b] or scan_r[b] <= rho:
            return False
    return True


# The kernels are compiled for their one signature at import (or loaded from numba's cache),
# so the first tick never compiles.
@njit("int64(float64[:, ::1], int64, float64, float64, float64[:, ::1], float64[::1], boolean[::1], float64, "
      "float64, float64, float64[:, ::1])", nogil=True, cache=True)
def _predict_gate(st: np.ndarray, n: int, dt: float, q: float, cxy: np.ndarray, crad: np.ndarray, cocc: np.ndarray,
                  sigma: float, gate_chi2: float, gate_d2: float, cost: np.ndarray) -> int:  # pragma: no cover - compiled
    """Predict the n live rows by ``dt`` and fill ``cost`` (n, K): the negative log-likelihood
    d^2 + ln det S of each cluster for each track, _NO_MATCH outside the gates. Returns the
    number of pairs inside."""
    k = cxy.shape[0]
    inside = 0
    for r in range(n):
        row = st[r]
        if dt > 0.0:
            predict_row(row, dt, q)
        for c in range(k):
            sxx, sxy, syy, det = innovation_row(row, _sigma(sigma, cocc[c], crad[c], row[RADIUS]))
            ex = cxy[c, 0] - row[X]
            ey = cxy[c, 1] - row[X + 1]
            m2 = (syy * ex * ex - 2.0 * sxy * ex * ey + sxx * ey * ey) / det
            if m2 <= gate_chi2 and ex * ex + ey * ey <= gate_d2:
                cost[r, c] = m2 + math.log(det)
                inside += 1
            else:
                cost[r, c] = _NO_MATCH
    return inside


@njit("UniTuple(int64, 2)(float64[:, ::1], int64, int64[::1], int64[::1], float64[:, ::1], float64[::1], "
      "boolean[::1], float64, float64, float64[::1], float64[::1], boolean[::1], float64, float64, float64[::1], "
      "int64[::1], int64, int64[::1], int64[::1], int32[::1])", nogil=True, cache=True)
def _commit(st: np.ndarray, n: int, rows: np.ndarray, cols: np.ndarray, cxy: np.ndarray, crad: np.ndarray,
            cocc: np.ndarray, sigma: float, t: float, prm: np.ndarray, scan_r: np.ndarray, scan_valid: np.ndarray,
            angle_min: float, inc: float, pose: np.ndarray, track_of: np.ndarray, next_id: int, beam: np.ndarray,
            label: np.ndarray, beam_track: np.ndarray) -> tuple[int, int]:  # pragma: no cover - compiled
    """Apply the assignment (rows[i] <- cols[i]), count misses, delete, give birth to tracks
    for the unassigned clusters, update the moving flags. ``track_of`` (K,) receives each
    cluster's row (-1: none), ``beam_track`` (n_beams,) the track id of each beam (-1: none)
    from the candidates' beams ``beam`` and clusters ``label``. Returns (live rows, next id)."""
    cap = st.shape[0]
    k = cxy.shape[0]
    confirm = prm[_CONFIRM]
    w = prm[_RADIUS_W]
    matched = np.zeros(n, dtype=np.bool_)
    for m in range(rows.shape[0]):
        r = rows[m]
        c = cols[m]
        row = st[r]
        update_row(row, cxy[c, 0], cxy[c, 1], _sigma(sigma, cocc[c], crad[c], row[RADIUS]))
        if not cocc[c]:  # a partly hidden cluster looks smaller than the obstacle
            row[RADIUS] += w * (crad[c] - row[RADIUS])
        row[HITS] += 1.0
        row[MISSES] = 0.0
        row[LAST] = t
        row[HIDDEN] = 1.0 if cocc[c] else 0.0
        matched[r] = True
        track_of[c] = r

    # Misses and deletion, compacting the table in place (order kept: oldest first).
    cth = math.cos(pose[2])
    sth = math.sin(pose[2])
    remap = np.full(n, -1, dtype=np.int64)
    live = 0
    for r in range(n):
        row = st[r]
        if not matched[r]:
            row[MISSES] += 1.0
        misses = row[MISSES]
        if row[HITS] >= confirm and _out_of_view(row, pose[0], pose[1], cth, sth, angle_min, inc,
                                                  scan_r.shape[0]):
            # Behind the scanner's field of view no scan can see a person: a confirmed track
            # is carried on (predicted) for blind_coast, so who walks up behind is not forgotten.
            dead = t - row[LAST] >= prm[_BLIND_COAST]
        else:
            dead = misses >= prm[_MAX_MISSES] or t - row[LAST] >= prm[_MAX_COAST]
        if not dead and misses >= prm[_TENTATIVE]:
            quick = row[HITS] < confirm
            if not quick:
                quick = _seen_through(row, pose[0], pose[1], cth, sth, scan_r, scan_valid, angle_min, inc,
                                      prm[_MAX_RANGE])
            dead = quick
        if not dead:
            if live != r:
                st[live, :] = st[r, :]
            remap[r] = live
            live += 1
    for c in range(k):
        if track_of[c] >= 0:
            track_of[c] = remap[track_of[c]]

    # Births: unassigned clusters clear of every live track (one overlapping a track is a
    # part of it, a leg or a split view, not a newcomer).
    for c in range(k):
        if track_of[c] >= 0 or live >= cap:
            continue
        clear = True
        for r in range(live):
            dx = cxy[c, 0] - st[r, X]
            dy = cxy[c, 1] - st[r, X + 1]
            if math.sqrt(dx * dx + dy * dy) <= crad[c] + st[r, RADIUS]:
                clear = False
                break
        if not clear:
            continue
        row = st[live]
        row[:] = 0.0
        row[ID] = next_id
        next_id += 1
        row[X] = cxy[c, 0]
        row[X + 1] = cxy[c, 1]
        sig = _sigma(sigma, cocc[c], crad[c], crad[c])
        row[P + 0] = row[P + 5] = sig * sig
        row[P + 10] = row[P + 15] = prm[_INIT_V] * prm[_INIT_V]
        row[RADIUS] = crad[c]
        row[HITS] = 1.0
        row[BORN] = row[LAST] = t
        row[SINCE] = np.nan
        row[REST_X] = np.nan  # no whole view yet
        row[REST_Y] = np.nan
        row[HIDDEN] = 1.0 if cocc[c] else 0.0
        track_of[c] = live
        live += 1

    # Moving: fast through consecutive whole views for a while and displaced meanwhile; still:
    # slow for a while. A coasting track's motion is the model's, and the centre of a partly
    # hidden cluster shifts as more or less of it shows: neither is evidence, and either ends
    # a run of fast views. Displacement counts from the last slow whole view.
    for r in range(live):
        row = st[r]
        if row[MISSES] > 0.0 or row[HIDDEN] != 0.0:
            if row[MOVING] == 0.0:
                row[SINCE] = np.nan
            continue
        speed = math.sqrt(row[X + 2] ** 2 + row[X + 3] ** 2)
        if row[MOVING] == 0.0:
            if np.isnan(row[REST_X]) or row[HITS] < confirm:
                row[REST_X] = row[X]
                row[REST_Y] = row[X + 1]
            elif speed > prm[_MOVING_SPEED]:
                if np.isnan(row[SINCE]):
                    row[SINCE] = t
                moved = math.sqrt((row[X] - row[REST_X]) ** 2 + (row[X + 1] - row[REST_Y]) ** 2)
                if t - row[SINCE] >= prm[_MOVING_TIME] and moved >= prm[_MOVING_DISTANCE]:
                    row[MOVING] = 1.0
                    row[SINCE] = np.nan
            else:
                row[SINCE] = np.nan
                row[REST_X] = row[X]
                row[REST_Y] = row[X + 1]
        elif speed < prm[_STILL_SPEED]:
            if np.isnan(row[SINCE]):
                row[SINCE] = t
            if t - row[SINCE] >= prm[_STILL_TIME]:
                row[MOVING] = 0.0
                row[SINCE] = np.nan
                row[REST_X] = row[X]
                row[REST_Y] = row[X + 1]
        else:
            row[SINCE] = np.nan

    beam_track[:] = -1
    for q in range(beam.shape[0]):
        c = label[q]
        if c >= 0 and track_of[c] >= 0:
            beam_track[beam[q]] = int(st[track_of[c], ID])
    return live, next_id


# ----------------------------------------------------------------------------- the tracker
def _unexplained_clusters(cl: Clusters, point_explained: np.ndarray) -> np.ndarray:
    """bool (K,): clusters fewer than CLUSTER_EXPLAINED of whose returns are explained."""
    k = len(cl)
    on = cl.label >= 0
    total = np.bincount(cl.label[on], minlength=k)
    hits = np.bincount(cl.label[on], weights=point_explained[on].astype(np.float64), minlength=k)
    keep: np.ndarray = hits < CLUSTER_EXPLAINED * np.maximum(total, 1)
    return keep


class Tracker:
    """Tracks moving and unknown obstacles; see the module doc. ``cfg`` is a
    :class:`~agv_runtime.config.sections.perception.TrackingConfig`; ``explainers`` are asked,
    in order, which returns static structure explains (those returns are never clustered);
    ``cluster_explainers`` (the obstacle memory) judge whole clusters: a cluster at least
    CLUSTER_EXPLAINED of whose returns they explain is static and is not tracked. A remembered
    post seen from a new side adds a few new returns to a cluster of remembered ones; a person
    who stood still and starts walking leaves their remembered cells within a step."""

    def __init__(self, cfg: TrackingConfig, explainers: Sequence[StaticExplainer] = (),
                 cluster_explainers: Sequence[StaticExplainer] = ()):
        self.cfg = cfg
        self.explainers = tuple(explainers)
        self.cluster_explainers = tuple(cluster_explainers)
        self._prm = np.zeros(13)
        self._prm[[_CONFIRM, _TENTATIVE, _MAX_MISSES, _MAX_COAST, _MOVING_SPEED, _MOVING_TIME, _MOVING_DISTANCE,
                   _STILL_SPEED, _STILL_TIME, _RADIUS_W, _MAX_RANGE, _INIT_V]] = (
            cfg.confirm_hits, cfg.tentative_misses, cfg.max_misses, cfg.max_coast, cfg.moving_speed,
            cfg.moving_time, cfg.moving_distance, cfg.still_speed, cfg.still_time, cfg.radius_smoothing,
            cfg.max_range, cfg.init_speed_std)
        self._prm[_BLIND_COAST] = cfg.blind_coast
        self._st = np.zeros((int(cfg.max_tracks), NCOL))
        self._trig_key: Optional[tuple[int, float, float]] = None
        self._next_id = 1
        self.reset()

    def reset(self) -> None:
        """Forget every track (ids go on counting, so an id never names two obstacles)."""
        self._t: Optional[float] = None
        self._n = 0
        self.last: Optional[TrackerOutput] = None

    def _trig(self, scan: Scan) -> tuple[np.ndarray, np.ndarray]:
        key = (scan.count, scan.angle_min, scan.angle_increment)
        if key != self._trig_key:
            self._cos = np.ascontiguousarray(np.cos(scan.angles))
            self._sin = np.ascontiguousarray(np.sin(scan.angles))
            self._trig_key = key
        return self._cos, self._sin

    def update(self, scan: Scan, pose: Pose2D, t: float) -> TrackerOutput:
        """Track with ``scan`` (robot frame), taken at ``pose`` (map frame: where the robot was
        at the scan's instant) and time ``t`` (s). A ``t`` earlier than the previous update's
        restarts tracking (a reset clock); the same ``t`` again updates without prediction."""
        cfg = self.cfg
        t = float(t)
        if self._t is not None and t < self._t:
            self.reset()
        dt = 0.0 if self._t is None else t - self._t
        self._t = t

        # Returns within range that no explainer claims, in beam order.
        cos_a, sin_a = self._trig(scan)
        beam, px, py, r, mxy = candidates(scan, cos_a, sin_a, cfg.max_range + cfg.max_extent, pose)
        if beam.size and self.explainers:
            free = ~explained(self.explainers, mxy)
            beam, px, py, r, mxy = beam[free], px[free], py[free], r[free], mxy[free]
        cl = cluster_returns(scan, beam, px, py, r, pose, cfg)
        if len(cl) and self.cluster_explainers:
            keep = _unexplained_clusters(cl, explained(self.cluster_explainers, mxy))
            if not keep.all():
                kept = keep[cl.label] & (cl.label >= 0)
                beam, px, py, r = beam[kept], px[kept], py[kept], r[kept]
                cl = cluster_returns(scan, beam, px, py, r, pose, cfg)
        k = len(cl)

        st, n = self._st, self._n
        rows = cols = np.zeros(0, dtype=np.int64)
        if n:
            cost = np.empty((n, k))
            if _predict_gate(st, n, dt, cfg.accel_noise, cl.xy, cl.radius, cl.occluded, cfg.measurement_std,
                             cfg.gate_chi2, cfg.gate_distance ** 2, cost):
                rows, cols = linear_sum_assignment(cost)
                good = cost[rows, cols] < _NO_MATCH
                rows, cols = rows[good].astype(np.int64), cols[good].astype(np.int64)
            if rows.size < min(n, k):
                rows, cols = self._reacquire(rows, cols, cl.xy)
        track_of = np.full(k, -1, dtype=np.int64)
        pose_v = np.array([pose.x, pose.y, pose.theta])
        labels = np.empty(scan.count, dtype=np.int32)
        self._n, self._next_id = _commit(st, n, rows, cols, cl.xy, cl.radius, cl.occluded, cfg.measurement_std, t,
                                         self._prm, np.ascontiguousarray(scan.ranges),
                                         np.ascontiguousarray(scan.valid), float(scan.angle_min),
                                         float(scan.angle_increment), pose_v, track_of, self._next_id, beam,
                                         cl.label, labels)
        out = self._output(t, labels, beam.size, cl)
        self.last = out
        return out

    def _reacquire(self, rows: np.ndarray, cols: np.ndarray, cxy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Second round: clusters left over take confirmed tracks left over within
        ``gate_distance`` of their prediction (nearest first, Hungarian on distance). A track whose
        person turned round or changed pace behind an occlusion falls outside the Mahalanobis
        gate, yet the person is still the one it tracks; a new id would be a switch."""
        st, n = self._st, self._n
        free_t = np.setdiff1d(np.arange(n), rows)
        free_t = free_t[st[free_t, HITS] >= self.cfg.confirm_hits]
        if free_t.size == 0:
            return rows, cols
        free_c = np.setdiff1d(np.arange(cxy.shape[0]), cols)
        d = np.hypot(cxy[free_c, None, 0] - st[None, free_t, X], cxy[free_c, None, 1] - st[None, free_t, X + 1])
        ok = d <= self.cfg.gate_distance
        if not ok.any():
            return rows, cols
        c2, r2 = linear_sum_assignment(np.where(ok, d, _NO_MATCH))
        good = ok[c2, r2]
        rows = np.concatenate([rows, free_t[r2[good]]]).astype(np.int64)
        cols = np.concatenate([cols, free_c[c2[good]]]).astype(np.int64)
        return rows, cols

    def _output(self, t: float, labels: np.ndarray, candidates: int, cl: Clusters) -> TrackerOutput:
        n = self._n
        st = self._st
        confirm = self.cfg.confirm_hits
        tracks = []
        for row in st[:n].tolist():
            pxx, pxy, pyy = row[P], row[P + 1], row[P + 5]
            tracks.append(Track(int(row[ID]), row[X], row[X + 1], row[X + 2], row[X + 3], row[RADIUS],
                                row[MOVING] != 0.0, row[HITS] >= confirm, t - row[BORN], int(row[HITS]),
                                int(row[MISSES]), t, math.sqrt(0.5 * (pxx + pyy)),
                                math.sqrt(0.5 * (row[P + 10] + row[P + 15])), (pxx, pxy, pyy)))
        return TrackerOutput(stamp=t, tracks=tuple(tracks), beam_track=labels, clusters_xy=cl.xy,
                             clusters_radius=cl.radius, candidates=int(candidates))

    # ------------------------------------------------------------------ prediction
    def predict(self, tracks: Sequence[Track], t0: Optional[float] = None) -> Prediction:
        """:func:`agv_runtime.perception.prediction.predict` with this tracker's
        ``predict_horizon``, ``predict_dt`` and ``predict_sigma``."""
        from agv_runtime.perception.prediction import predict

        cfg = self.cfg
        return predict(tracks, cfg.predict_horizon, cfg.predict_dt, t0=t0, n_sigma=cfg.predict_sigma)
