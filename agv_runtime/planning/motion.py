"""Candidate motions after the adaptive window (robust profile): which arc to drive this period.

The paper's local planner (§3) proposes one command from the travelable regions of the scan.
This layer checks it, and a fan of alternatives, against everything the robot knows: the scan's
returns, the obstacle memory and the map (static points), and where tracked people will be
(predicted, constant velocity). Candidates are arcs of constant curvature kappa = omega / v at
several speeds, forward and a slow reverse, plus stopping and turning in place. For each:

* **static**: the exact arc length after which the robot disk, widened by a margin that grows
  with speed (``margin_min + margin_per_speed * v``), first touches a point (circle-arc geometry,
  no sampling). A point the robot is already closer to than that margin only counts when the
  motion brings the disk closer still, so a robot squeezing through a gap can always leave it.
  The motion is admissible when the robot could still stop before that contact after keeping the
  command for ``reaction_time`` (braking at ``brake_decel``); its progress is scored only up to
  where it would have to brake.
* **people**: the rollout (``dt`` steps over ``horizon``, with the acceleration limits) against
  the predicted disks of moving tracks, grown with lookahead time. A predicted contact sooner
  than ``people_hard_time`` rules the motion out (standing still included: the robot does not
  wait where someone will walk into it); later closeness costs.
* **cost**: distance of the rollout's end to a carrot on the global path (the adaptive window's
  r_win ahead, clipped), mean distance to the path, heading against the carrot's bearing,
  clearance below ``clearance_soft``, speed below v_max, predicted closeness to people, distance
  to the paper's command, reversing.

If nothing is admissible the robot takes the motion whose first predicted contact is latest (it
backs off from someone walking at it when there is room, or stops).

Pure and deterministic. Frames: points and the path are given in the map frame (metres), the
pose is the map-frame robot pose; internally the static check works in the robot frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from agv_runtime.config.sections.planner_robust import MotionConfig
from agv_runtime.types import Pose2D, VelocityCommand

_EPS_KAPPA = 1e-6
# Speed (m/s) always allowed where the contact test passes, however tight the spot.
CREEP_SPEED = 0.05
# The speed limit looks this far (m) past the stretch the robot cannot avoid driving.
NEAR_EXTRA = 0.3


@njit(nogil=True, cache=True)
def _static_checks(px, py, reaches, kappas, directions, lengths, cap, lengths_near):
    """Per candidate k, for the robot disk on the arc of curvature ``kappas[k]`` (forward when
    ``directions[k]`` > 0, backward otherwise), robot-frame points (px, py):

    * the arc length (m) after which the disk of radius ``reaches[k]`` first contains a point (inf:
      never within one turn); a point nearer than that already only counts when the disk comes
      5 mm closer to it than now (a robot in a tight spot can always leave it);
    * the smallest distance (m) from the centre's path over ``lengths[k]`` to a point, capped at
      ``cap`` (only closeness below the cap is scored), and the same over ``lengths_near[k]``
      (<= lengths[k]: the stretch the robot drives before it can change its speed).

    Exact circle-arc geometry; points that cannot matter are rejected before any trigonometry."""
    c = kappas.shape[0]
    n = px.shape[0]
    contact = np.empty(c, dtype=np.float64)
    clear = np.empty(c, dtype=np.float64)
    clear_near = np.empty(c, dtype=np.float64)
    d_now = np.empty(n, dtype=np.float64)
    for p in range(n):
        d_now[p] = math.sqrt(px[p] * px[p] + py[p] * py[p])
    for k in range(c):
        length = lengths[k]
        reach = reaches[k]
        lim = length + max(reach, cap)
        fwd = directions[k] > 0.0
        kk = kappas[k]
        flip = kk < 0.0
        if flip:
            kk = -kk
        straight = kk < 1e-6
        r = 1.0 / kk if not straight else 0.0
        span = length * kk
        ex = r * math.sin(span) if not straight else length
        ey = r * (1.0 - math.cos(span)) if not straight else 0.0
        near_len = lengths_near[k]
        span_n = near_len * kk
        nx_ = r * math.sin(span_n) if not straight else near_len
        ny_ = r * (1.0 - math.cos(span_n)) if not straight else 0.0
        best_s = math.inf
        best_d2 = cap * cap
        best_n2 = cap * cap
        for p in range(n):
            dn = d_now[p]
            if dn > lim:
                continue
            x = px[p] if fwd else -px[p]
            y = -py[p] if flip else py[p]
            d = min(reach, max(dn - 0.005, 0.0))
            if straight:
                ay = abs(y)
                if ay < d:
                    half = math.sqrt(d * d - y * y)
                    if x + half > 0.0:
                        s = x - half
                        if s < 0.0:
                            s = 0.0
                        if s < best_s:
                            best_s = s
                if ay * ay < best_d2:
                    if x <= 0.0:
                        d2 = x * x + y * y
                    elif x >= length:
                        d2 = (x - length) ** 2 + y * y
                    else:
                        d2 = y * y
                    if d2 < best_d2:
                        best_d2 = d2
                if ay * ay < best_n2:
                    if x <= 0.0:
                        d2 = x * x + y * y
                    elif x >= near_len:
                        d2 = (x - near_len) ** 2 + y * y
                    else:
                        d2 = y * y
                    if d2 < best_n2:
                        best_n2 = d2
                continue
            cy = y - r
            rho = math.sqrt(x * x + cy * cy)
            band = abs(rho - r)
            if band < d and rho > 1e-12:
                q = (r * r + rho * rho - d * d) / (2.0 * r * rho)
                if q <= -1.0:
                    s = 0.0
                elif q < 1.0:
                    beta = math.acos(q)
                    phi = math.atan2(cy, x)
                    a0 = (phi - beta + 0.5 * math.pi) % (2.0 * math.pi)
                    a1 = (phi + beta + 0.5 * math.pi) % (2.0 * math.pi)
                    s = 0.0 if a0 > a1 else r * a0
                else:
                    s = math.inf
                if s < best_s:
                    best_s = s
            elif rho <= 1e-12 and r < d:
                best_s = 0.0
            if band * band < best_d2 or band * band < best_n2:
                ang = (math.atan2(cy, x) + 0.5 * math.pi) % (2.0 * math.pi)
                start2 = x * x + y * y
                if ang <= span:
                    d2 = band * band
                else:
                    d2 = min(start2, (x - ex) ** 2 + (y - ey) ** 2)
                if d2 < best_d2:
                    best_d2 = d2
                if ang <= span_n:
                    d2 = band * band
                else:
                    d2 = min(start2, (x - nx_) ** 2 + (y - ny_) ** 2)
                if d2 < best_n2:
                    best_n2 = d2
        contact[k] = best_s
        clear[k] = math.sqrt(best_d2)
        clear_near[k] = math.sqrt(best_n2)
    return contact, clear, clear_near


def speed_profile(u0: float, u1: float, acc: float, dec: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Speed (m/s) and distance (m) at times ``t`` (s) ramping from ``u0`` to ``u1`` (both >= 0)
    at ``acc`` (speeding up) or ``dec`` (slowing down), then constant. Shapes broadcast."""
    u0 = np.asarray(u0, dtype=np.float64)
    u1 = np.asarray(u1, dtype=np.float64)
    rate = np.where(u1 >= u0, acc, dec)
    tr = np.abs(u1 - u0) / rate
    tt = np.minimum(t, tr)
    sign = np.where(u1 >= u0, 1.0, -1.0)
    u = u0 + sign * rate * tt
    s = u0 * tt + 0.5 * sign * rate * tt * tt + u1 * np.maximum(t - tr, 0.0)
    return np.where(t >= tr, u1, u), s


def arc_poses(x: float, y: float, theta: float, kappa: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, ...]:
    """Map-frame poses after signed arc length ``s`` (m) on curvature ``kappa`` (1/m) from (x, y,
    theta); ``kappa`` (C, 1) or (C,), ``s`` (C, K). Returns (x, y, heading) arrays like ``s``."""
    dth = kappa * s
    small = np.abs(kappa) < _EPS_KAPPA
    safe_k = np.where(small, 1.0, kappa)
    fx = np.where(small, s, np.sin(dth) / safe_k)
    fy = np.where(small, 0.5 * kappa * s * s, (1.0 - np.cos(dth)) / safe_k)
    c, sn = math.cos(theta), math.sin(theta)
    return x + c * fx - sn * fy, y + sn * fx + c * fy, theta + dth


@dataclass(frozen=True)
class MotionChoice:
    """The chosen motion and why. ``command``: (v, omega) to command; ``kind``: "nominal",
    "candidate", "stop", "turn", "reverse", "escape" (nothing admissible) ; ``admissible``: how many
    candidates were; ``static_free`` (m): free arc length of the chosen one (inf: none in the
    way); ``people_ttc`` (s): first predicted contact with a person on the chosen motion (inf:
    none within the horizon); ``cost``: its total cost."""

    command: VelocityCommand
    kind: str
    admissible: int
    candidates: int
    static_free: float
    people_ttc: float
    cost: float


@dataclass(frozen=True, eq=False)
class _Evaluation:
    """Per-candidate arrays of one evaluation (see MotionSelector._evaluate)."""

    ok: np.ndarray
    cost: np.ndarray
    static_ok: np.ndarray
    static_t: np.ndarray
    contact: np.ndarray
    people_ttc: np.ndarray


@dataclass(frozen=True, eq=False)
class MotionInputs:
    """One period's view for :meth:`MotionSelector.select`.

    ``pose``: map-frame pose; ``v0``, ``omega0``: the current (last commanded) velocity;
    ``points_xy`` (P, 2): static obstacle points, map frame; ``people`` (K, 5): moving tracks as
    [x, y, vx, vy, radius] (map frame, m, m/s); ``path_xy`` (N, 2): the global path ahead of the
    robot (first point near it), ``carrot_distance``: how far along it the carrot lies (m);
    ``nominal``: the paper's command; ``v_cap``: a speed limit (goal braking, safety fields).
    """

    pose: Pose2D
    v0: float
    omega0: float
    points_xy: np.ndarray
    people: np.ndarray
    path_xy: np.ndarray
    carrot_distance: float
    nominal: VelocityCommand
    v_cap: float = math.inf
    allow_reverse: bool = True
    nominal_weight: float = 1.0


class MotionSelector:
    """Scores candidate arcs (see module docstring). ``radius``: robot disk (m); limits: v_max
    (m/s), omega_max (rad/s), acc_max (m/s^2), alpha_max (rad/s^2)."""

    def __init__(self, cfg: MotionConfig, radius: float, v_max: float, omega_max: float, acc_max: float,
                 alpha_max: float):
        self.cfg = cfg
        self.radius = float(radius)
        self.v_max = float(v_max)
        self.omega_max = float(omega_max)
        self.acc_max = float(acc_max)
        self.alpha_max = float(alpha_max)
        k = max(1, int(round(cfg.horizon / cfg.dt)))
        self.times = cfg.dt * np.arange(1, k + 1, dtype=np.float64)
        speeds = self.v_max * np.arange(1, cfg.speeds + 1, dtype=np.float64) / cfg.speeds
        rates = np.linspace(-self.omega_max, self.omega_max, cfg.turn_rates)
        vv, ww = np.meshgrid(speeds, rates, indexing="ij")
        fwd_v, fwd_w = vv.ravel(), ww.ravel()
        turn_w = rates[rates != 0.0]
        v_list = [fwd_v, np.zeros(turn_w.size + 1)]
        w_list = [fwd_w, np.concatenate([[0.0], turn_w])]
        if cfg.reverse_speed > 0.0:
            rev_rates = np.linspace(-0.5 * self.omega_max, 0.5 * self.omega_max, 5)
            v_list.append(np.full(rev_rates.size, -min(cfg.reverse_speed, self.v_max)))
            w_list.append(rev_rates)
        self.cand_v = np.concatenate(v_list)
        self.cand_w = np.concatenate(w_list)

    def margin(self, speed: np.ndarray | float) -> np.ndarray | float:
        """Static clearance kept beyond the robot radius at ``speed`` (m/s)."""
        return self.cfg.margin_min + self.cfg.margin_per_speed * np.abs(speed)

    def select(self, inp: MotionInputs) -> MotionChoice:
        """The best admissible candidate (the paper's command among them), or the escape."""
        cap = min(self.v_max, inp.v_cap)
        nom_v = float(np.clip(inp.nominal.v, 0.0, cap))
        nom_w = float(np.clip(inp.nominal.omega, -self.omega_max, self.omega_max))
        cand_v = np.concatenate([[nom_v], np.where(self.cand_v > 0.0, np.minimum(self.cand_v, cap), self.cand_v)])
        cand_w = np.concatenate([[nom_w], self.cand_w])
        if not inp.allow_reverse:
            keep = cand_v >= 0.0
            cand_v, cand_w = cand_v[keep], cand_w[keep]
        ev = self._evaluate(inp, cand_v, cand_w, nom_v, nom_w)
        ok, cost = ev.ok, ev.cost
        n = cand_v.size
        if ok.any():
            idx = int(np.flatnonzero(ok)[np.argmin(cost[ok])])
            if idx == 0:
                kind = "nominal"
            elif cand_v[idx] < 0.0:
                kind = "reverse"
            elif cand_v[idx] == 0.0:
                kind = "stop" if cand_w[idx] == 0.0 else "turn"
            else:
                kind = "candidate"
        else:
            # Nothing admissible: the motion whose first trouble is latest, then the cheapest.
            trouble = np.minimum(np.where(ev.static_ok, math.inf, ev.static_t), ev.people_ttc)
            pool = np.flatnonzero(trouble >= trouble.max() - 1e-9)
            idx = int(pool[np.argmin(cost[pool])])
            kind = "escape"
        return MotionChoice(VelocityCommand(float(cand_v[idx]), float(cand_w[idx])), kind, int(ok.sum()), n,
                            float(ev.contact[idx]), float(ev.people_ttc[idx]), float(cost[idx]))

    def evaluate(self, inp: MotionInputs, command: VelocityCommand) -> MotionChoice:
        """The checks for one given command (e.g. a recovery behaviour); admissible is 1 or 0."""
        v = np.array([float(command.v)])
        w = np.array([float(command.omega)])
        ev = self._evaluate(inp, v, w, float(inp.nominal.v), float(inp.nominal.omega))
        return MotionChoice(command, "check", int(ev.ok[0]), 1, float(ev.contact[0]), float(ev.people_ttc[0]),
                            float(ev.cost[0]))

    def _evaluate(self, inp: MotionInputs, cand_v: np.ndarray, cand_w: np.ndarray, nom_v: float,
                  nom_w: float) -> "_Evaluation":
        cfg = self.cfg
        pose = inp.pose
        n = cand_v.size
        moving = cand_v != 0.0
        reverse = cand_v < 0.0
        # Curvature of the path; standing candidates keep the current arc while they brake.
        v0 = float(inp.v0)
        k0 = inp.omega0 / v0 if abs(v0) > 1e-3 else 0.0
        kappa = np.where(moving, cand_w / np.where(moving, cand_v, 1.0), k0)
        direction = np.where(reverse, -1.0, np.where(moving, 1.0, 1.0 if v0 >= 0.0 else -1.0))
        u_target = np.abs(cand_v)
        u0 = np.where(direction * v0 > 0.0, abs(v0), 0.0)

        # Speed profile along the horizon.
        t = self.times[None, :]
        u_t, s_t = speed_profile(u0[:, None], u_target[:, None], self.acc_max, cfg.brake_decel, t)
        # Braking need: keep the command for the reaction time, then brake.
        u_r, s_r = speed_profile(u0, u_target, self.acc_max, cfg.brake_decel, np.full(n, cfg.reaction_time))
        need = s_r + u_r * u_r / (2.0 * cfg.brake_decel)
        # Static points in the robot frame.
        c, sn = math.cos(pose.theta), math.sin(pose.theta)
        pts = np.asarray(inp.points_xy, dtype=np.float64).reshape(-1, 2)
        dx, dy = pts[:, 0] - pose.x, pts[:, 1] - pose.y
        px = np.ascontiguousarray(c * dx + sn * dy)
        py = np.ascontiguousarray(-sn * dx + c * dy)
        horizon_s = s_t[:, -1]
        contact = np.full(n, math.inf)
        clear = np.full(n, math.inf)
        clear_near = np.full(n, math.inf)
        if px.size:
            # Contact: the disk plus the standstill margin. Standing candidates brake along the
            # current arc. The stretch driven before the speed can change (reaction, braking)
            # must leave the margin of the candidate's own speed (see speed_limit below).
            reaches = np.full(n, self.radius + cfg.margin_min)
            lengths = np.where(moving, horizon_s, u0 * u0 / (2.0 * cfg.brake_decel))
            near = np.minimum(lengths, need + NEAR_EXTRA)
            active = moving | (u0 > 0.0)
            if active.any():
                cs, cl, cn = _static_checks(px, py, reaches[active], np.ascontiguousarray(kappa[active]),
                                            np.ascontiguousarray(direction[active]), np.ascontiguousarray(lengths[active]),
                                            self.radius + cfg.clearance_soft, np.ascontiguousarray(near[active]))
                contact[active] = cs
                clear[active] = cl - self.radius
                clear_near[active] = cn - self.radius
            now = float(np.sqrt(px * px + py * py).min()) - self.radius
            clear[~active] = now
            clear_near[~active] = now
        # The margin grows with speed: v may be at most (clearance - margin_min) / margin_per_speed
        # where the robot is about to drive, but a creep is always allowed (a robot in a tight
        # spot must be able to leave it; the contact test still keeps it off the obstacles).
        limit = np.maximum(CREEP_SPEED, (clear_near - cfg.margin_min) / max(cfg.margin_per_speed, 1e-9))
        static_ok = (contact >= need) & (u_target <= limit + 1e-9)
        # Where the robot would have to brake: progress is scored up to there.
        free_s = np.maximum(contact - u_target * u_target / (2.0 * cfg.brake_decel), 0.0)
        s_eff = np.minimum(s_t, free_s[:, None])
        signed = direction[:, None] * s_eff
        xs, ys, ths = arc_poses(pose.x, pose.y, pose.theta, kappa[:, None], signed)
        turn = ~moving & (cand_w != 0.0)
        if turn.any():
            # Turning in place: the heading follows the turn rate (ramped at alpha_max).
            _, a_t = speed_profile(np.zeros(int(turn.sum()))[:, None], np.abs(cand_w[turn])[:, None], self.alpha_max,
                                   self.alpha_max, t)
            ths[turn] = pose.theta + np.sign(cand_w[turn])[:, None] * a_t + kappa[turn][:, None] * signed[turn]

        # People.
        ppl = np.asarray(inp.people, dtype=np.float64).reshape(-1, 5)
        people_ttc = np.full(n, math.inf)
        people_cost = np.zeros(n)
        if ppl.shape[0]:
            # Robot positions at the true (unbraked) rollout times.
            rx, ry, _ = arc_poses(pose.x, pose.y, pose.theta, kappa[:, None], direction[:, None] * s_t)
            tt = self.times
            qx = ppl[:, 0][None, :] + ppl[:, 2][None, :] * tt[:, None]  # (K, J)
            qy = ppl[:, 1][None, :] + ppl[:, 3][None, :] * tt[:, None]
            rad = ppl[:, 4][None, :] + cfg.people_growth * tt[:, None]
            gap = np.hypot(rx[:, :, None] - qx[None], ry[:, :, None] - qy[None]) - self.radius - rad[None]
            hit_any = (gap < cfg.people_margin).any(axis=2)  # (C, K)
            people_ttc = np.where(hit_any.any(axis=1), tt[np.argmax(hit_any, axis=1)], math.inf)
            weight = np.exp(-tt / max(cfg.horizon, 1e-6))[None, :, None]
            people_cost = (np.clip(1.0 - gap, 0.0, None) * weight).sum(axis=(1, 2)) / tt.size
        ok = static_ok & (people_ttc > cfg.people_hard_time)
        cost = self._cost(inp, xs, ys, ths, clear, u_target, reverse, cand_v, cand_w, nom_v, nom_w) \
            + cfg.w_people * people_cost
        static_t = np.where(np.isfinite(contact), contact / np.maximum(u_target, 1e-3), math.inf)
        return _Evaluation(ok, cost, static_ok, static_t, contact, people_ttc)

    # ------------------------------------------------------------------ cost
    def _cost(self, inp, xs, ys, ths, clear, u_target, reverse, cand_v, cand_w, nom_v, nom_w) -> np.ndarray:
        cfg = self.cfg
        path = np.asarray(inp.path_xy, dtype=np.float64).reshape(-1, 2)
        n = xs.shape[0]
        if path.shape[0] == 0:
            return np.zeros(n)
        seg = np.diff(path, axis=0)
        seg_len = np.hypot(seg[:, 0], seg[:, 1]) if path.shape[0] > 1 else np.zeros(0)
        cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        carrot = _point_at(path, cum, inp.carrot_distance)
        ex, ey, eth = xs[:, -1], ys[:, -1], ths[:, -1]
        L = max(inp.carrot_distance, 1e-3)
        final = inp.carrot_distance >= cum[-1]
        if final:
            # The carrot is the goal: how near the rollout comes to it (it stops there, it does
            # not drive through it), and no reward for speed or for a heading at the end.
            d_carrot = np.hypot(carrot[0] - xs, carrot[1] - ys).min(axis=1) / L
            head = np.zeros(n)
        else:
            d_carrot = np.hypot(carrot[0] - ex, carrot[1] - ey) / L
            bearing = np.arctan2(carrot[1] - ey, carrot[0] - ex)
            head = np.abs((bearing - eth + math.pi) % (2.0 * math.pi) - math.pi) / math.pi
        # Mean distance of the rollout to the path (points of the path within reach).
        d_path = _mean_path_distance(path, xs, ys) / 0.5
        # Closeness costs more the faster the motion: at creep speed a narrow passage is fine.
        soft = cfg.margin_min + (cfg.clearance_soft - cfg.margin_min) * np.clip(u_target / self.v_max, 0.0, 1.0)
        clear_pen = np.clip(soft - clear, 0.0, None) / cfg.clearance_soft
        speed = 1.0 - np.clip(u_target * np.where(reverse, 0.0, 1.0), 0.0, self.v_max) / self.v_max
        if final:
            speed = np.zeros(n)
        nominal = np.abs(cand_v - nom_v) / self.v_max + 0.3 * np.abs(cand_w - nom_w) / self.omega_max
        return (cfg.w_carrot * d_carrot + cfg.w_path * np.minimum(d_path, 2.0) + cfg.w_heading * head
                + cfg.w_clearance * clear_pen + cfg.w_speed * speed + cfg.w_nominal * inp.nominal_weight * nominal
                + cfg.w_reverse * reverse.astype(np.float64))


def _point_at(path: np.ndarray, cum: np.ndarray, s: float) -> tuple[float, float]:
    """The point at arc length ``s`` (m) along ``path`` (clipped to its ends)."""
    if path.shape[0] == 1 or s >= cum[-1]:
        return float(path[-1, 0]), float(path[-1, 1])
    k = int(np.searchsorted(cum, s, side="right")) - 1
    k = min(max(k, 0), path.shape[0] - 2)
    span = cum[k + 1] - cum[k]
    f = (s - cum[k]) / span if span > 0 else 0.0
    return float(path[k, 0] + f * (path[k + 1, 0] - path[k, 0])), float(path[k, 1] + f * (path[k + 1, 1] - path[k, 1]))


@njit(nogil=True, cache=True)
def _path_distance_kernel(px, py, sx, sy):
    """Mean over each row of (px, py) of the distance to the nearest of the points (sx, sy)."""
    c, k = px.shape
    out = np.empty(c, dtype=np.float64)
    m = sx.shape[0]
    for a in range(c):
        total = 0.0
        for b in range(k):
            x = px[a, b]
            y = py[a, b]
            best = math.inf
            for q in range(m):
                d = (x - sx[q]) ** 2 + (y - sy[q]) ** 2
                if d < best:
                    best = d
            total += math.sqrt(best)
        out[a] = total / k
    return out


def _mean_path_distance(path: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Mean over a rollout's poses (every few steps) of the distance to the path, per candidate.
    The path (cells a few cm apart) is thinned to ~0.1 m vertices that stand for the polyline."""
    seg = np.hypot(*np.diff(path, axis=0).T) if path.shape[0] > 1 else np.zeros(0)
    step = max(1, int(round(0.1 / max(float(np.median(seg)) if seg.size else 0.1, 1e-3))))
    sub = path[::step]
    k = max(1, xs.shape[1] // 6)
    return _path_distance_kernel(np.ascontiguousarray(xs[:, k - 1::k]), np.ascontiguousarray(ys[:, k - 1::k]),
                                 np.ascontiguousarray(sub[:, 0]), np.ascontiguousarray(sub[:, 1]))
