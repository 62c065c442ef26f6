"""Correlative scan-to-map matching on a likelihood field, refined by Gauss-Newton (pure).

Frames and units: scan points in the robot frame (m), poses in the map frame (m, rad, REP-103).

The search is multi-resolution correlative matching (after Olson, "Real-time correlative scan
matching", 2009): every candidate pose of a window (translations on a grid of ``2**L`` cells,
rotations on a grid of ``2**L`` times the angular resolution) is scored against the max-pooled
likelihood field of level L, all candidates x points in one numpy gather; the best ``keep``
candidates are split into their 3 x 3 x 3 children one level finer, down to level 0 (one cell).
The best level-0 candidate is then refined off the grid by a few Gauss-Newton steps on the
bilinear signed distance field (point-to-surface least squares), whose normal matrix also gives
the match covariance (degenerate directions such as along a corridor come out uncertain).

Translations are whole cells relative to the prior, so a candidate only adds a constant to the
points' flat cell indices: no per-candidate rounding, no bounds checks (the field is padded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agv_runtime.localization.likelihood_field import LikelihoodField
from agv_runtime.types import Pose2D, wrap_angle


@dataclass(frozen=True)
class SearchWindow:
    """Half-widths of the search box around the prior, and how hard to look."""

    linear: float  # m, +/- in x and y
    angular: float  # rad, +/-
    keep: int = 3  # candidates kept per level
    coarse_points: int = 180  # points used above level 0 (decimated evenly)


@dataclass(frozen=True)
class MatchResult:
    """The best pose found and how well the scan fits the map there.

    ``score`` is the mean likelihood of all points at ``pose`` (in [0, 1]; 1 = every point on a
    surface). ``inlier_fraction`` is the share of points within ``3 sigma`` (at most the field's
    ``max_distance``) of a surface. ``covariance`` (3 x 3, x/y in m^2, theta in rad^2) is from the refinement's normal
    matrix; it is None when fewer than 3 inliers constrain the pose.
    """

    pose: Pose2D
    score: float
    inlier_fraction: float
    covariance: np.ndarray | None
    points: int
    candidates: int  # candidate poses scored (all levels)


class CorrelativeScanMatcher:
    """Matches robot-frame points against one :class:`LikelihoodField`.

    ``angular_resolution`` (rad) is the rotation step at level 0; ``refine_iterations`` the
    Gauss-Newton steps after the grid search (0 = grid pose only).
    """

    def __init__(self, field: LikelihoodField, angular_resolution: float = math.radians(0.5), refine_iterations: int = 5):
        if angular_resolution <= 0:
            raise ValueError("angular_resolution must be > 0")
        self.field = field
        self.angular_resolution = float(angular_resolution)
        self.refine_iterations = int(refine_iterations)
        # Points farther than this from a surface are outliers (unmapped objects, people): they
        # neither pull the refinement nor count as inliers.
        self.inlier_distance = min(field.max_distance * 0.999, 3.0 * field.sigma)

    # -- public ---------------------------------------------------------------------------

    def match(self, points: np.ndarray, prior: Pose2D, window: SearchWindow) -> MatchResult:
        """Best pose of ``points`` (N, 2 robot frame) within ``window`` around ``prior``."""
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        if pts.shape[0] == 0:
            return MatchResult(prior, 0.0, 0.0, None, 0, 0)
        res = self.field.resolution
        lin_cells = max(1, int(math.ceil(window.linear / res)))
        if lin_cells > self.field.max_offset_cells:
            raise ValueError(
                f"search window {window.linear} m exceeds the field's padding ({self.field.max_offset_cells * res:.2f} m)"
            )
        n_levels = len(self.field.levels)
        # Top level: the coarsest whose grid still has >= 2 steps per half-window.
        top = 0
        while top + 1 < n_levels and lin_cells // (2 ** (top + 1)) >= 2:
            top += 1
        coarse = _decimate(pts, window.coarse_points)
        total = 0

        # Level `top`: the full window. Candidates are (angle offset idx, di, dj) in level-0 units.
        step = 2**top
        n_lin = lin_cells // step
        lin = np.arange(-n_lin, n_lin + 1) * step
        n_ang = int(math.ceil(window.angular / (self.angular_resolution * step)))
        ang = np.arange(-n_ang, n_ang + 1) * step
        a, di, dj = np.meshgrid(ang, lin, lin, indexing="ij")
        cand = np.stack([a.ravel(), di.ravel(), dj.ravel()], axis=1)
        level_pts = coarse if top > 0 else pts
        scores = self._score(level_pts, prior, cand, self.field.levels[top])
        total += cand.shape[0]

        for level in range(top - 1, -1, -1):
            keep = min(window.keep, cand.shape[0])
            best = np.argpartition(-scores, keep - 1)[:keep]
            half = 2**level
            kids = np.array([(x, y, z) for x in (-half, 0, half) for y in (-half, 0, half) for z in (-half, 0, half)])
            cand = (cand[best][:, None, :] + kids[None, :, :]).reshape(-1, 3)
            cand = np.unique(cand, axis=0)
            ok = (np.abs(cand[:, 1]) <= lin_cells) & (np.abs(cand[:, 2]) <= lin_cells)
            cand = cand[ok]
            level_pts = coarse if level > 0 else pts
            scores = self._score(level_pts, prior, cand, self.field.levels[level])
            total += cand.shape[0]

        a_idx, bi, bj = cand[int(np.argmax(scores))]
        grid_pose = Pose2D(
            prior.x + bi * res,
            prior.y + bj * res,
            float(wrap_angle(prior.theta + a_idx * self.angular_resolution)),
        )
        pose, cov = self._refine(pts, grid_pose, max_shift=2.0 * res, max_turn=2.0 * self.angular_resolution)
        score, inliers = self.evaluate(pts, pose)
        return MatchResult(pose, score, inliers, cov, int(pts.shape[0]), total)

    def evaluate(self, points: np.ndarray, pose: Pose2D) -> tuple[float, float]:
        """(mean likelihood, inlier fraction) of robot-frame ``points`` placed at ``pose``."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if pts.shape[0] == 0:
            return 0.0, 0.0
        x, y = _transform(pts, pose.x, pose.y, pose.theta)
        d, _, _ = self.field.distance_at(x, y)
        s = self.field.sigma
        lik = np.exp(-(d * d) / (2.0 * s * s))
        far = np.abs(d) >= self.inlier_distance
        lik[np.abs(d) >= self.field.max_distance * 0.999] = 0.0
        return float(lik.mean()), float(1.0 - far.mean())

    # -- internals ------------------------------------------------------------------------

    def _score(self, pts: np.ndarray, prior: Pose2D, cand: np.ndarray, table: np.ndarray) -> np.ndarray:
        """Mean nearest-cell likelihood of ``pts`` for each candidate (angle idx, di, dj)."""
        f = self.field
        stride = f.row_stride
        flat_table = table.ravel()
        angles, inverse = np.unique(cand[:, 0], return_inverse=True)
        th = prior.theta + angles * self.angular_resolution
        c, s = np.cos(th)[:, None], np.sin(th)[:, None]
        px, py = pts[:, 0][None, :], pts[:, 1][None, :]
        col, row = f.padded_cell(c * px - s * py + prior.x, s * px + c * py + prior.y)
        base = row * stride + col  # [n_angles, n_points]
        offsets = cand[:, 2] * stride + cand[:, 1]
        idx = base[inverse.ravel()] + offsets[:, None]
        score: np.ndarray = flat_table[idx].mean(axis=1, dtype=np.float64)
        return score

    def _refine(self, pts: np.ndarray, start: Pose2D, max_shift: float, max_turn: float) -> tuple[Pose2D, np.ndarray | None]:
        """Gauss-Newton on sum of squared signed distances of the inlier points.

        Steps that leave the grid cell's neighbourhood (``max_shift``/``max_turn`` from
        ``start``) are rejected, so the refinement never undoes the global search.
        """
        f = self.field
        x0, y0, t0 = start.x, start.y, start.theta
        x, y, t = x0, y0, t0
        cov = None
        trunc = self.inlier_distance
        best_cost = math.inf
        best = (x, y, t)
        best_h = None
        best_sigma2 = 0.0
        for it in range(self.refine_iterations + 1):
            c, s = math.cos(t), math.sin(t)
            wx = c * pts[:, 0] - s * pts[:, 1]
            wy = s * pts[:, 0] + c * pts[:, 1]
            d, gx, gy = f.distance_at(wx + x, wy + y)
            inl = np.abs(d) < trunc
            n = int(inl.sum())
            if n < 3:
                break
            d, gx, gy = d[inl], gx[inl], gy[inl]
            # d(point)/d(theta) = (-wy, wx); Jacobian rows [gx, gy, gx * -wy + gy * wx].
            jt = -gx * wy[inl] + gy * wx[inl]
            cost = float(np.dot(d, d)) / n
            if cost < best_cost:
                best_cost = cost
                best = (x, y, t)
                J = np.stack([gx, gy, jt], axis=1)
                best_h = J.T @ J
                best_sigma2 = float(np.dot(d, d)) / max(n - 3, 1)
            elif it > 0:
                break
            if it == self.refine_iterations:
                break
            J = np.stack([gx, gy, jt], axis=1)
            H = J.T @ J + np.eye(3) * 1e-9
            g = J.T @ d
            try:
                delta = -np.linalg.solve(H, g)
            except np.linalg.LinAlgError:
                break
            nx, ny, nt = x + delta[0], y + delta[1], t + delta[2]
            if abs(nx - x0) > max_shift or abs(ny - y0) > max_shift or abs(nt - t0) > max_turn:
                break
            x, y, t = nx, ny, nt
            if abs(delta[0]) + abs(delta[1]) < 1e-4 and abs(delta[2]) < 1e-4:
                # Converged (0.1 mm): one more evaluation would only confirm it.
                best = (x, y, t)
                break
        if best_h is not None:
            try:
                cov = best_sigma2 * np.linalg.inv(best_h + np.eye(3) * 1e-9)
            except np.linalg.LinAlgError:
                cov = None
        bx, by, bt = best
        return Pose2D(float(bx), float(by), float(wrap_angle(bt))), cov


def _transform(pts: np.ndarray, x: float, y: float, theta: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = math.cos(theta), math.sin(theta)
    return c * pts[:, 0] - s * pts[:, 1] + x, s * pts[:, 0] + c * pts[:, 1] + y


def _decimate(pts: np.ndarray, n: int) -> np.ndarray:
    """At most ``n`` points, evenly spread along the scan order."""
    if pts.shape[0] <= n:
        return pts
    idx = np.linspace(0, pts.shape[0] - 1, n).round().astype(np.int64)
    return pts[idx]


def scan_points(ranges: np.ndarray, angles: np.ndarray, valid: np.ndarray, max_range: float | None = None) -> np.ndarray:
    """(M, 2) robot-frame end points of the valid beams (optionally only those <= max_range)."""
    ok = valid if max_range is None else valid & (ranges <= max_range)
    r = ranges[ok]
    a = angles[ok]
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
