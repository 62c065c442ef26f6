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
from typing import Any, Optional

import numpy as np
from numba import njit

from agv_runtime.config.sections.planner_robust import MotionConfig
from agv_runtime.types import Pose2D, VelocityCommand

_EPS_KAPPA = 1e-6
# Speed (m/s) always allowed where the contact test passes, however tight the spot.
CREEP_SPEED = 0.05
# The speed limit looks this far (m) past the stretch the robot cannot avoid driving.
NEAR_EXTRA = 0.3
# A person faster than this (m/s) along their walkway goes that way; slower, either way.
WALK_DIRECTION_SPEED = 0.2
# A walker turning round at the end of their walkway stops about this long (s).
WALK_TURN_TIME = 0.5
# A carrot pulled in to stay in sight is never nearer than this along the path (m).
MIN_CARROT = 0.3


@njit(nogil=True, cache=True)
def _visible_index(px: np.ndarray, py: np.ndarray, sx: np.ndarray, sy: np.ndarray, last: int, reach: float) -> int:
    """The farthest path point ``q <= last`` (robot frame ``sx, sy``) the disk of ``reach`` can
    drive to in a straight line without touching a point (``px, py`` sorted by distance; a point
    already nearer than ``reach`` only blocks when the line comes closer to it); 0 if none."""
    n = px.shape[0]
    for q in range(last, 0, -1):
        L = math.sqrt(sx[q] * sx[q] + sy[q] * sy[q])
        if L < 1e-9:
            return q
        ux = sx[q] / L
        uy = sy[q] / L
        clear = True
        for p in range(n):
            dn = math.sqrt(px[p] * px[p] + py[p] * py[p])
            if dn > L + reach:
                break
            d = min(reach, max(dn - 0.005, 0.0))
            t = px[p] * ux + py[p] * uy
            if t < 0.0:
                t = 0.0
            elif t > L:
                t = L
            ex = px[p] - t * ux
            ey = py[p] - t * uy
            if ex * ex + ey * ey < d * d:
                clear = False
                break
        if clear:
            return q
    return 0


@njit(nogil=True, cache=True)
def _speed_at(u0: float, u1: float, acc: float, dec: float, t: float) -> tuple[float, float]:
    """(speed, distance) at time t of a ramp from u0 to u1 (>= 0) at acc / dec, then constant."""
    rate = acc if u1 >= u0 else dec
    tr = abs(u1 - u0) / rate
    sign = 1.0 if u1 >= u0 else -1.0
    if t >= tr:
        return u1, u0 * tr + 0.5 * sign * rate * tr * tr + u1 * (t - tr)
    return u0 + sign * rate * t, u0 * t + 0.5 * sign * rate * t * t


@njit(nogil=True, cache=True)
def _arc_at(kappa: float, s: float) -> tuple[float, float, float]:
    """Robot-frame pose (x, y, heading) after signed arc length s on curvature kappa."""
    th = kappa * s
    if abs(kappa) < _EPS_KAPPA:
        return s, 0.5 * kappa * s * s, th
    return math.sin(th) / kappa, (1.0 - math.cos(th)) / kappa, th



@njit(nogil=True, cache=True)
def _walkway_gap(ppl: np.ndarray, j: int, x: float, y: float, t: float) -> float:  # pragma: no cover - compiled
    """Distance (m) from (x, y) to where on person j's walkway the person can be at time t (s),
    less the person's radius and the band's half-width (robot frame, see _evaluate_kernel).

    Walking the way they go (direction +1/-1 along the axis) at up to the walkway's speed, they
    are between here and here + speed x t, turning back at the walkway's end; standing or
    stepping about (direction 0) they may go either way."""
    ax, ay, ux, uy, length, sp = ppl[j, 5], ppl[j, 6], ppl[j, 7], ppl[j, 8], ppl[j, 9], ppl[j, 10]
    reach = ppl[j, 12] * t
    d = ppl[j, 13]
    turn = ppl[j, 12] * WALK_TURN_TIME  # what a turn at the end costs, as distance
    if d > 0.0:
        to_end = length - sp
        if reach <= to_end:
            lo, hi = sp, sp + reach
        else:
            back = max(reach - to_end - turn, 0.0)
            lo, hi = max(0.0, min(sp, length - back)), length
    elif d < 0.0:
        if reach <= sp:
            lo, hi = sp - reach, sp
        else:
            back = max(reach - sp - turn, 0.0)
            lo, hi = 0.0, min(length, max(sp, back))
    else:
        lo, hi = max(0.0, sp - reach), min(length, sp + reach)
    s = (x - ax) * ux + (y - ay) * uy
    sc = min(max(s, lo), hi)
    gap: float = math.sqrt((x - ax - ux * sc) ** 2 + (y - ay - uy * sc) ** 2) - ppl[j, 4] - ppl[j, 11]
    return gap


@njit(nogil=True, cache=True)
def _evaluate_kernel(px: np.ndarray, py: np.ndarray, cand_v: np.ndarray, cand_w: np.ndarray, kappas: np.ndarray,
                     directions: np.ndarray, groups: np.ndarray, v0: float, times: np.ndarray, prm: np.ndarray,
                     path_x: np.ndarray, path_y: np.ndarray, carrot_x: float, carrot_y: float, final: bool,
                     ppl: np.ndarray, weights: np.ndarray, nom_v: float,
                     nom_w: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Everything :meth:`MotionSelector._evaluate` computes, per candidate, in one pass.

    Robot frame throughout (the robot at the origin, heading +x). ``px, py``: static points sorted
    by distance from the robot. Candidate a moves on the arc ``kappas[a]`` (forward when
    ``directions[a]`` > 0) at ``cand_v[a]``, turning at ``cand_w[a]`` in place when it does not
    move; candidates are sorted by arc: ``groups`` holds the first candidate of every arc and a
    final sentinel, so each point's geometry is worked out once per arc, not once per speed.
    ``prm``: [radius, margin_min, margin_per_speed, acc, dec, alpha, reaction_time,
    clearance_soft, creep, near_extra, people_margin, people_growth, v_max, omega_max, horizon,
    carrot_distance, contact_margin, stop_margin, walkway_stop_time]. ``ppl`` (J, 14): people
    [x, y, vx, vy, r, ax, ay, ux, uy, L, sp, hw, vl, d]: position, velocity and radius, and the
    walkway (start a, unit axis u, length L, the person's place sp along it, half-width hw, speed
    vl, direction d = +1/-1/0; vl = 0: none). ``weights``: [carrot, path, heading, clearance, speed, people, nominal
    (already scaled), reverse].
    Returns (static_ok, static_t, contact, people_ttc, walk_stop, cost); walk_stop (s): for a
    motion that ends standing, the first time a person's walkway reach covers where it stands
    (inf: never within walkway_stop_time)."""
    radius, m0, mk, acc, dec, alpha, react, soft_max, creep, near_extra = (
        prm[0], prm[1], prm[2], prm[3], prm[4], prm[5], prm[6], prm[7], prm[8], prm[9])
    p_margin, p_growth, v_max, w_max, horizon, carrot_d = prm[10], prm[11], prm[12], prm[13], prm[14], prm[15]
    c = cand_v.shape[0]
    k = times.shape[0]
    n = px.shape[0]
    jn = ppl.shape[0]
    m = path_x.shape[0]
    d_now = np.empty(n, dtype=np.float64)
    for p in range(n):
        d_now[p] = math.sqrt(px[p] * px[p] + py[p] * py[p])
    now_clear = (d_now[0] - radius) if n > 0 else math.inf
    static_ok = np.empty(c, dtype=np.bool_)
    static_t = np.empty(c, dtype=np.float64)
    contact = np.empty(c, dtype=np.float64)
    people_ttc = np.empty(c, dtype=np.float64)
    walk_stop = np.full(c, math.inf)
    cost = np.empty(c, dtype=np.float64)
    walk_t = prm[18]
    reach0 = radius + prm[16]
    cap = radius + soft_max
    cap2 = cap * cap
    step = max(1, k // 6)
    # Per-candidate speed profile quantities.
    u0s = np.empty(c)
    needs = np.empty(c)
    lengths = np.empty(c)
    nears = np.empty(c)
    best_d2 = np.full(c, cap2)
    best_n2 = np.full(c, cap2)
    clear = np.empty(c)
    clear_near = np.empty(c)
    span_l = np.empty(c)
    span_n = np.empty(c)
    end_x = np.empty(c)
    end_y = np.empty(c)
    near_x = np.empty(c)
    near_y = np.empty(c)
    for a in range(c):
        u1 = abs(cand_v[a])
        u0 = abs(v0) if directions[a] * v0 > 0.0 else 0.0
        u0s[a] = u0
        u_r, s_r = _speed_at(u0, u1, acc, dec, react)
        needs[a] = s_r + u_r * u_r / (2.0 * dec) + (prm[17] if cand_v[a] != 0.0 else 0.0)
        _, s_h = _speed_at(u0, u1, acc, dec, times[k - 1])
        lengths[a] = s_h if cand_v[a] != 0.0 else u0 * u0 / (2.0 * dec)
        nears[a] = min(lengths[a], needs[a] + near_extra)
    ng = groups.shape[0] - 1
    for g in range(ng):
        g0 = groups[g]
        g1 = groups[g + 1]
        kk = kappas[g0]
        fwd = directions[g0] > 0.0
        flip = kk < 0.0
        if flip:
            kk = -kk
        straight = kk < _EPS_KAPPA
        r = 1.0 / kk if not straight else 0.0
        maxlen = 0.0
        active = False
        for a in range(g0, g1):
            if cand_v[a] != 0.0 or u0s[a] > 0.0:
                active = True
                if lengths[a] > maxlen:
                    maxlen = lengths[a]
        if not straight:
            # The arc's end points per candidate, once per arc rather than once per point.
            for a in range(g0, g1):
                span = lengths[a] * kk
                span_l[a] = span
                end_x[a] = r * math.sin(span)
                end_y[a] = r * (1.0 - math.cos(span))
                span = nears[a] * kk
                span_n[a] = span
                near_x[a] = r * math.sin(span)
                near_y[a] = r * (1.0 - math.cos(span))
        best_s = math.inf
        if active and n > 0:
            lim = maxlen + cap
            for p in range(n):
                dn = d_now[p]
                if dn > lim:
                    break
                x = px[p] if fwd else -px[p]
                y = -py[p] if flip else py[p]
                d = min(reach0, max(dn - 0.005, 0.0))
                start2 = x * x + y * y
                if straight:
                    ay = abs(y)
                    if ay < d:
                        half = math.sqrt(d * d - y * y)
                        if x + half > 0.0:
                            sc = x - half
                            if sc < 0.0:
                                sc = 0.0
                            if sc < best_s:
                                best_s = sc
                    if ay < cap:
                        y2 = y * y
                        for a in range(g0, g1):
                            ln = lengths[a]
                            d2 = start2 if x <= 0.0 else ((x - ln) ** 2 + y2 if x >= ln else y2)
                            if d2 < best_d2[a]:
                                best_d2[a] = d2
                            ln = nears[a]
                            d2 = start2 if x <= 0.0 else ((x - ln) ** 2 + y2 if x >= ln else y2)
                            if d2 < best_n2[a]:
                                best_n2[a] = d2
                    continue
                cy = y - r
                rho = math.sqrt(x * x + cy * cy)
                band = abs(rho - r)
                if band < d and rho > 1e-12:
                    q = (r * r + rho * rho - d * d) / (2.0 * r * rho)
                    if q <= -1.0:
                        sc = 0.0
                    elif q < 1.0:
                        beta = math.acos(q)
                        phi = math.atan2(cy, x)
                        a0 = (phi - beta + 0.5 * math.pi) % (2.0 * math.pi)
                        a1 = (phi + beta + 0.5 * math.pi) % (2.0 * math.pi)
                        sc = 0.0 if a0 > a1 else r * a0
                    else:
                        sc = math.inf
                    if sc < best_s:
                        best_s = sc
                elif rho <= 1e-12 and r < d:
                    best_s = 0.0
                b2 = band * band
                need = False
                if band < cap:
                    # Whether the point is on the swept arc or past its end (the angle below)
                    # matters only when one of the two distances could improve a candidate.
                    for a in range(g0, g1):
                        if b2 < best_d2[a] or b2 < best_n2[a]:
                            need = True
                            break
                        if min(start2, (x - end_x[a]) ** 2 + (y - end_y[a]) ** 2) < best_d2[a]:
                            need = True
                            break
                        if min(start2, (x - near_x[a]) ** 2 + (y - near_y[a]) ** 2) < best_n2[a]:
                            need = True
                            break
                if need:
                    ang = (math.atan2(cy, x) + 0.5 * math.pi) % (2.0 * math.pi)
                    for a in range(g0, g1):
                        if ang <= span_l[a]:
                            d2 = b2
                        else:
                            d2 = min(start2, (x - end_x[a]) ** 2 + (y - end_y[a]) ** 2)
                        if d2 < best_d2[a]:
                            best_d2[a] = d2
                        if ang <= span_n[a]:
                            d2 = b2
                        else:
                            d2 = min(start2, (x - near_x[a]) ** 2 + (y - near_y[a]) ** 2)
                        if d2 < best_n2[a]:
                            best_n2[a] = d2
        for a in range(g0, g1):
            contact[a] = best_s
            if cand_v[a] != 0.0 or u0s[a] > 0.0:
                clear[a] = math.sqrt(best_d2[a]) - radius
                clear_near[a] = math.sqrt(best_n2[a]) - radius
            else:
                clear[a] = now_clear
                clear_near[a] = now_clear
    # The people term's weight per rollout step (the same for every candidate).
    weights_t = np.empty(k)
    for b in range(k):
        weights_t[b] = math.exp(-times[b] / max(horizon, 1e-6))
    for a in range(c):
        v = cand_v[a]
        w = cand_w[a]
        moving = v != 0.0
        reverse = v < 0.0
        kappa = kappas[a]
        direction = directions[a]
        u1 = abs(v)
        u0 = u0s[a]
        best_s = contact[a]
        limit = max(creep, (clear_near[a] - m0) / max(mk, 1e-9))
        static_ok[a] = best_s >= needs[a] and u1 <= limit + 1e-9
        static_t[a] = best_s / max(u1, 1e-3) if best_s < math.inf else math.inf
        free_s = max(best_s - u1 * u1 / (2.0 * dec), 0.0)
        # ---- rollout: poses (braked at free_s for the path terms), people on the unbraked one
        ttc = math.inf
        ppl_cost = 0.0
        path_sum = 0.0
        path_cnt = 0
        best_c2 = math.inf
        ex_ = 0.0
        ey_ = 0.0
        eth = 0.0
        x = y = th = 0.0
        rx = ry = rth = 0.0
        for b in range(k):
            t = times[b]
            _, s_t = _speed_at(u0, u1, acc, dec, t)
            if jn > 0:
                rx, ry, rth = _arc_at(kappa, direction * s_t)
            sampled = (b + 1) % step == 0 and m > 0
            if final or sampled or b == k - 1:
                # The braked pose only feeds the goal distance (final), the path samples and the
                # end pose: elsewhere its trigonometry is skipped (the results are the same).
                s_e = min(s_t, free_s)
                if jn > 0 and s_t < free_s:
                    x, y, th = rx, ry, rth  # not braked yet: the people's pose is the same call
                else:
                    x, y, th = _arc_at(kappa, direction * s_e)
                if not moving and w != 0.0:
                    _, turned = _speed_at(0.0, abs(w), alpha, alpha, t)
                    th = th + (turned if w > 0.0 else -turned)
            passed = False
            if final:
                dc = (x - carrot_x) ** 2 + (y - carrot_y) ** 2
                if dc < best_c2:
                    best_c2 = dc
                else:
                    # Past the goal the robot will have stopped: the rest of the rollout is no
                    # distance from a path that ends there.
                    passed = dc > best_c2 + 1e-12
            if sampled and not passed:
                bd = math.inf
                for q in range(m):
                    dq = (x - path_x[q]) ** 2 + (y - path_y[q]) ** 2
                    if dq < bd:
                        bd = dq
                path_sum += math.sqrt(bd)
                path_cnt += 1
            ex_, ey_, eth = x, y, th
            if jn > 0:
                wt = weights_t[b]
                for j in range(jn):
                    qx = ppl[j, 0] + ppl[j, 2] * t
                    qy = ppl[j, 1] + ppl[j, 3] * t
                    gap = math.sqrt((rx - qx) ** 2 + (ry - qy) ** 2) - radius - ppl[j, 4] - p_growth * t
                    if ppl[j, 12] > 0.0:
                        gw = _walkway_gap(ppl, j, rx, ry, t) - radius - p_growth * t
                        if gw < gap:
                            gap = gw
                    if gap < p_margin and t < ttc:
                        ttc = t
                    if gap < 1.0:
                        ppl_cost += (1.0 - gap) * wt
        people_ttc[a] = ttc
        ppl_cost /= k
        # A motion that ends standing must not stand where a person walks (within walk_t).
        ends_standing = u1 <= creep + 1e-9 or free_s < lengths[a] - 1e-9
        if ends_standing and jn > 0:
            for j in range(jn):
                if ppl[j, 12] <= 0.0:
                    continue
                te = 0.0
                while te <= walk_t + 1e-9:
                    if _walkway_gap(ppl, j, ex_, ey_, te) - radius < p_margin:
                        if te < walk_stop[a]:
                            walk_stop[a] = te
                        break
                    te += 0.25
        # ---- cost
        L = max(carrot_d, 1e-3)
        if final:
            d_carrot = math.sqrt(best_c2) / L
            head = 0.0
        else:
            d_carrot = math.sqrt((ex_ - carrot_x) ** 2 + (ey_ - carrot_y) ** 2) / L
            bearing = math.atan2(carrot_y - ey_, carrot_x - ex_)
            head = abs((bearing - eth + math.pi) % (2.0 * math.pi) - math.pi) / math.pi
        d_path = min((path_sum / path_cnt) / 0.5, 2.0) if path_cnt > 0 else 0.0
        soft = m0 + (soft_max - m0) * min(max(u1 / v_max, 0.0), 1.0)
        # Clearance over the stretch the motion commits to (reaction, braking, NEAR_EXTRA): over
        # the whole horizon, a fast arc runs into the wall where the path turns and is scored
        # as if it would keep going, so the robot slows far from any narrow place.
        clear_pen = max(soft - clear_near[a], 0.0) / soft_max
        # Speed: backwards is never "fast". Near the goal too (the carrot is the path's end),
        # faster is cheaper: the speeds are already capped by the goal braking profile (v_cap).
        if reverse:
            speed = 1.0
        else:
            speed = 1.0 - min(u1, v_max) / v_max
        nominal = abs(v - nom_v) / v_max + 0.3 * abs(w - nom_w) / w_max
        cost[a] = (weights[0] * d_carrot + weights[1] * d_path + weights[2] * head + weights[3] * clear_pen
                   + weights[4] * speed + weights[5] * ppl_cost + weights[6] * nominal
                   + (weights[7] if reverse else 0.0))
    return static_ok, static_t, contact, people_ttc, walk_stop, cost


def speed_profile(u0: float | np.ndarray, u1: float | np.ndarray, acc: float, dec: float,
                  t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
    walk_stop: np.ndarray


@dataclass(frozen=True, eq=False)
class MotionInputs:
    """One period's view for :meth:`MotionSelector.select`.

    ``pose``: map-frame pose; ``v0``, ``omega0``: the current (last commanded) velocity;
    ``points_xy`` (P, 2): static obstacle points, map frame; ``people`` (K, 11): tracked people as
    [x, y, vx, vy, radius, ax, ay, bx, by, half_width, walk_speed] (map frame, m, m/s): position,
    velocity, radius and their walkway a -> b (walk_speed 0: none; see
    :mod:`agv_runtime.perception.walkways`; K x 5 rows are people without one); ``path_xy`` (N, 2): the global path ahead of the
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
                 alpha_max: float, contact_margin: Optional[float] = None):
        self.cfg = cfg
        # The contact margin the kernel keeps: at least the config's, and more where the safety
        # fields are wider at creep speed (a motion the protective field would stop is no motion).
        self.contact_margin = float(cfg.contact_margin if contact_margin is None else contact_margin)
        self.radius = float(radius)
        self.v_max = float(v_max)
        self.omega_max = float(omega_max)
        self.acc_max = float(acc_max)
        self.alpha_max = float(alpha_max)
        k = max(1, int(round(cfg.horizon / cfg.dt)))
        self.times = cfg.dt * np.arange(1, k + 1, dtype=np.float64)
        # The creep speed is always a sample: in a tight spot it is the only one allowed.
        speeds = np.unique(np.concatenate([[min(CREEP_SPEED, self.v_max)],
                                           self.v_max * np.arange(1, cfg.speeds + 1, dtype=np.float64) / cfg.speeds]))
        kap, vel = [], []
        for kappa in cfg.curvatures:
            for v in speeds:
                if abs(kappa) * v <= self.omega_max + 1e-9:
                    kap.append(float(kappa))
                    vel.append(float(v))
        # Forward arcs (curvature, speed); then standing: stop and turns in place; then reverse.
        self.fwd_kappa = np.array(kap)
        self.fwd_v = np.array(vel)
        rates = np.linspace(-self.omega_max, self.omega_max, cfg.turn_rates)
        self.turn_w = np.concatenate([[0.0], rates[rates != 0.0]])
        if cfg.reverse_speed > 0.0:
            rv = min(cfg.reverse_speed, self.v_max)
            self.rev_kappa = np.linspace(-0.5 * self.omega_max, 0.5 * self.omega_max, 5) / rv
            self.rev_v = np.full(5, -rv)
        else:
            self.rev_kappa = np.zeros(0)
            self.rev_v = np.zeros(0)
        # The kernel's parameters and weights (see _evaluate_kernel); the carrot distance and the
        # nominal weight's scale are set per evaluation.
        self._prm = np.array([self.radius, cfg.margin_min, cfg.margin_per_speed, self.acc_max, cfg.brake_decel,
                              self.alpha_max, cfg.reaction_time, cfg.clearance_soft, CREEP_SPEED, NEAR_EXTRA,
                              cfg.people_margin, cfg.people_growth, self.v_max, self.omega_max, cfg.horizon,
                              0.0, self.contact_margin, cfg.stop_margin, cfg.walkway_stop_time], dtype=np.float64)
        self._weights = np.array([cfg.w_carrot, cfg.w_path, cfg.w_heading, cfg.w_clearance, cfg.w_speed,
                                  cfg.w_people, cfg.w_nominal, cfg.w_reverse], dtype=np.float64)

    def margin(self, speed: np.ndarray | float) -> np.ndarray | float:
        """Static clearance kept beyond the robot radius at ``speed`` (m/s)."""
        return self.cfg.margin_min + self.cfg.margin_per_speed * np.abs(speed)

    def select(self, inp: MotionInputs) -> MotionChoice:
        """The best admissible candidate (the paper's command among them), or the escape."""
        cap = min(self.v_max, inp.v_cap)
        nom_v = _clip(float(inp.nominal.v), 0.0, cap)
        nom_w = _clip(float(inp.nominal.omega), -self.omega_max, self.omega_max)
        # In arc order (the kernel's groups): forward arcs, the paper's command, standing (stop
        # and turns in place, braking on the current arc), reverse arcs.
        cand_v, cand_w = _candidates(self.fwd_v, self.fwd_kappa, self.turn_w, self.rev_v, self.rev_kappa,
                                     bool(inp.allow_reverse), float(cap), nom_v, nom_w)
        nominal = self.fwd_v.size
        ev = self._evaluate(inp, cand_v, cand_w, nom_v, nom_w)
        idx, admissible = _choose(ev.ok, ev.cost, ev.static_ok, ev.static_t, ev.people_ttc, ev.walk_stop)
        n = cand_v.size
        if admissible:
            if idx == nominal:
                kind = "nominal"
            elif cand_v[idx] < 0.0:
                kind = "reverse"
            elif cand_v[idx] == 0.0:
                kind = "stop" if cand_w[idx] == 0.0 else "turn"
            else:
                kind = "candidate"
        else:
            kind = "escape"
        return MotionChoice(VelocityCommand(float(cand_v[idx]), float(cand_w[idx])), kind, admissible, n,
                            float(ev.contact[idx]), float(ev.people_ttc[idx]), float(ev.cost[idx]))

    def evaluate(self, inp: MotionInputs, command: VelocityCommand) -> MotionChoice:
        """The checks for one given command (e.g. a recovery behaviour); admissible is 1 or 0."""
        v = np.array([float(command.v)])
        w = np.array([float(command.omega)])
        ev = self._evaluate(inp, v, w, float(inp.nominal.v), float(inp.nominal.omega))
        return MotionChoice(command, "check", int(ev.ok[0]), 1, float(ev.contact[0]), float(ev.people_ttc[0]),
                            float(ev.cost[0]))

    def _evaluate(self, inp: MotionInputs, cand_v: np.ndarray, cand_w: np.ndarray, nom_v: float,
                  nom_w: float) -> _Evaluation:
        cfg = self.cfg
        pose = inp.pose
        c, sn = math.cos(pose.theta), math.sin(pose.theta)
        rows = people_rows(inp.people)
        ppl = _people_frame(rows, pose, c, sn) if rows.shape[0] else _NO_PEOPLE
        ok, cost, static_ok, static_t, contact, people_ttc, walk_stop = _evaluate_fused(
            _xy_array(inp.points_xy), float(pose.x), float(pose.y), c, sn, _xy_array(inp.path_xy),
            float(inp.carrot_distance), np.ascontiguousarray(cand_v, dtype=np.float64),
            np.ascontiguousarray(cand_w, dtype=np.float64), float(inp.v0), float(inp.omega0), self.times, self._prm,
            self.radius + self.contact_margin, ppl, self._weights, float(inp.nominal_weight), float(nom_v),
            float(nom_w), float(cfg.people_hard_time))
        return _Evaluation(ok, cost, static_ok, static_t, contact, people_ttc, walk_stop)


_NO_PEOPLE = np.zeros((0, 14), dtype=np.float64)


def _clip(v: float, lo: float, hi: float) -> float:
    """``float(np.clip(v, lo, hi))`` for one float without numpy's call overhead, with its
    scalar rules: NaN stays NaN, a bound replaces v only when v is strictly beyond it."""
    return lo if v < lo else (hi if v > hi else v)


@njit(nogil=True, cache=True)
def _candidates(fwd_v: np.ndarray, fwd_kappa: np.ndarray, turn_w: np.ndarray, rev_v: np.ndarray,
                rev_kappa: np.ndarray, allow_reverse: bool, cap: float, nom_v: float,
                nom_w: float) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """(v, omega) of every candidate, in arc order: the forward arcs at their speeds capped at
    ``cap`` (m/s), the paper's command, standing (stop and turns in place), then the reverse
    arcs when allowed."""
    nf = fwd_v.shape[0]
    nt = turn_w.shape[0]
    nr = rev_v.shape[0] if allow_reverse else 0
    n = nf + 1 + nt + nr
    v = np.empty(n)
    w = np.empty(n)
    for a in range(nf):
        u = min(fwd_v[a], cap)
        v[a] = u
        w[a] = fwd_kappa[a] * u
    v[nf] = nom_v
    w[nf] = nom_w
    for a in range(nt):
        v[nf + 1 + a] = 0.0
        w[nf + 1 + a] = turn_w[a]
    for a in range(nr):
        v[nf + 1 + nt + a] = rev_v[a]
        w[nf + 1 + nt + a] = rev_kappa[a] * rev_v[a]
    return v, w


@njit(nogil=True, cache=True)
def _first_min(cost: np.ndarray, pick: np.ndarray) -> int:  # pragma: no cover - compiled
    """The index with the least cost among ``pick`` (bool per candidate), the first of equals
    (and the first NaN, as numpy's argmin); -1 when nothing is picked."""
    best = -1
    bv = 0.0
    for a in range(cost.shape[0]):
        if not pick[a]:
            continue
        v = cost[a]
        if best < 0 or v < bv:
            best = a
            bv = v
        if math.isnan(v):
            return a
    return best


@njit(nogil=True, cache=True)
def _choose(ok: np.ndarray, cost: np.ndarray, static_ok: np.ndarray, static_t: np.ndarray, people_ttc: np.ndarray,
            walk_stop: np.ndarray) -> tuple[int, int]:  # pragma: no cover - compiled
    """(chosen candidate, how many are admissible): the cheapest admissible one; with none, the
    motion whose first trouble (static contact, a person, a walkway where it stops) is latest,
    then the cheapest of those."""
    n = ok.shape[0]
    count = 0
    for a in range(n):
        count += ok[a]
    if count:
        return _first_min(cost, ok), count
    trouble = np.empty(n)
    for a in range(n):
        t = math.inf if static_ok[a] else static_t[a]
        trouble[a] = min(min(t, people_ttc[a]), walk_stop[a])
    top = trouble.max()
    return _first_min(cost, trouble >= top - 1e-9), 0


def _xy_array(xy: Any) -> np.ndarray:
    """``xy`` as a C-contiguous (N, 2) float64 array (no copy when it already is one)."""
    return np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))


def _people_frame(rows: np.ndarray, pose: Pose2D, c: float, sn: float) -> np.ndarray:
    """The kernel's (J, 14) people rows (see :func:`_evaluate_kernel`) in the robot frame at
    ``pose`` (``c``, ``sn``: cos and sin of its heading) from (J, 11) map-frame rows."""
    return _people_rows_robot(np.ascontiguousarray(rows, dtype=np.float64), float(pose.x), float(pose.y), c, sn)


@njit(nogil=True, cache=True)
def _people_rows_robot(rows: np.ndarray, x0: float, y0: float, c: float,
                       sn: float) -> np.ndarray:  # pragma: no cover - compiled
    """See :func:`_people_frame`. When any row has a walkway, the walkway columns are filled
    for every row (a row without one keeps walkway speed 0), as the numpy version did."""
    n = rows.shape[0]
    ppl = np.zeros((n, 14))
    walk_any = False
    for p in range(n):
        dx = rows[p, 0] - x0
        dy = rows[p, 1] - y0
        ppl[p, 0] = c * dx + sn * dy
        ppl[p, 1] = -sn * dx + c * dy
        ppl[p, 2] = c * rows[p, 2] + sn * rows[p, 3]
        ppl[p, 3] = -sn * rows[p, 2] + c * rows[p, 3]
        ppl[p, 4] = rows[p, 4]
        if rows[p, 10] > 0.0:
            walk_any = True
    if not walk_any:
        return ppl
    for p in range(n):
        dx = rows[p, 5] - x0
        dy = rows[p, 6] - y0
        ax = c * dx + sn * dy
        ay = -sn * dx + c * dy
        dx = rows[p, 7] - x0
        dy = rows[p, 8] - y0
        bx = c * dx + sn * dy
        by = -sn * dx + c * dy
        length = math.hypot(bx - ax, by - ay)
        ok_len = rows[p, 10] > 0.0 and length > 1e-6
        safe = length if ok_len else 1.0
        ux = (bx - ax) / safe
        uy = (by - ay) / safe
        # np.clip's order and ties (numpy's maximum / minimum return the second of equals, so
        # a -0.0 becomes 0.0 as before).
        sp = (ppl[p, 0] - ax) * ux + (ppl[p, 1] - ay) * uy
        sp = sp if sp > 0.0 else 0.0
        sp = sp if sp < length else length
        ppl[p, 5] = ax
        ppl[p, 6] = ay
        ppl[p, 7] = ux
        ppl[p, 8] = uy
        ppl[p, 9] = length
        ppl[p, 10] = sp
        ppl[p, 11] = rows[p, 9]
        ppl[p, 12] = rows[p, 10] if ok_len else 0.0
        along = ppl[p, 2] * ux + ppl[p, 3] * uy
        ppl[p, 13] = (1.0 if along > 0.0 else -1.0) if abs(along) >= WALK_DIRECTION_SPEED else 0.0
    return ppl


@njit(nogil=True, cache=True)
def _evaluate_fused(pts: np.ndarray, x0: float, y0: float, c: float, sn: float, path: np.ndarray, carrot_d: float,
                    cand_v: np.ndarray, cand_w: np.ndarray, v0: float, omega0: float, times: np.ndarray,
                    prm_base: np.ndarray, reach: float, ppl: np.ndarray, weights_base: np.ndarray,
                    nominal_weight: float, nom_v: float, nom_w: float,
                    hard_time: float) -> tuple[np.ndarray, ...]:  # pragma: no cover - compiled
    """:meth:`MotionSelector._evaluate` in one compiled call: the robot-frame points (sorted by
    distance, stably), the thinned path and its carrot, the candidates' arcs and groups, then
    :func:`_evaluate_kernel`. ``pts``, ``path``: map frame (N, 2); (x0, y0) the robot, (c, sn)
    cos and sin of its heading; ``prm_base``: the kernel's parameters with any carrot distance
    (set here); ``weights_base``: its weights with the unscaled nominal weight; ``reach`` (m):
    the disk :func:`_visible_index` drives. The arithmetic is the numpy version's, operation
    for operation (a command must not change in its last bit). Returns (ok, cost, static_ok,
    static_t, contact, people_ttc, walk_stop)."""
    n = pts.shape[0]
    px = np.empty(n)
    py = np.empty(n)
    key = np.empty(n)
    for p in range(n):
        dx = pts[p, 0] - x0
        dy = pts[p, 1] - y0
        rx = c * dx + sn * dy
        ry = -sn * dx + c * dy
        px[p] = rx
        py[p] = ry
        key[p] = rx * rx + ry * ry
    order = np.argsort(key, kind="mergesort")
    px = px[order]
    py = py[order]
    m = path.shape[0]
    if m:
        cum = np.empty(m)
        cum[0] = 0.0
        for i in range(m - 1):
            cum[i + 1] = cum[i] + math.hypot(path[i + 1, 0] - path[i, 0], path[i + 1, 1] - path[i, 1])
        final = carrot_d >= cum[m - 1]
        spacing = cum[m - 1] / (m - 1) if m > 1 else 0.1
        step = max(1, int(np.rint(0.1 / max(spacing, 1e-3))))
        ns = (m + step - 1) // step
        extra = (not final) and cum[(ns - 1) * step] < cum[m - 1]
        cnt = ns + 1 if extra else ns
        sub_x = np.empty(cnt)
        sub_y = np.empty(cnt)
        sub_cum = np.empty(cnt)
        for i in range(ns):
            sub_x[i] = path[i * step, 0]
            sub_y[i] = path[i * step, 1]
            sub_cum[i] = cum[i * step]
        if extra:
            sub_x[ns] = path[m - 1, 0]
            sub_y[ns] = path[m - 1, 1]
            sub_cum[ns] = cum[m - 1]
    else:
        cum = np.zeros(1)
        final = True
        cnt = 1
        sub_x = np.full(1, x0)
        sub_y = np.full(1, y0)
        sub_cum = np.zeros(1)
    sx = np.empty(cnt)
    sy = np.empty(cnt)
    for i in range(cnt):
        dx = sub_x[i] - x0
        dy = sub_y[i] - y0
        sx[i] = c * dx + sn * dy
        sy[i] = -sn * dx + c * dy
    last = int(np.searchsorted(sub_cum, carrot_d, side="right")) - 1
    last = min(max(last, 0), cnt - 1)
    q = _visible_index(px, py, sx, sy, last, reach)
    if q < last:
        q = max(q, min(int(np.searchsorted(sub_cum, MIN_CARROT, side="left")), last))
        final = False
        carrot_d = max(sub_cum[q], MIN_CARROT)
        cx, cy = sx[q], sy[q]
    elif m:
        if m == 1 or carrot_d >= cum[m - 1]:
            tx, ty = path[m - 1, 0], path[m - 1, 1]
        else:
            k = int(np.searchsorted(cum, carrot_d, side="right")) - 1
            k = min(max(k, 0), m - 2)
            span = cum[k + 1] - cum[k]
            f = (carrot_d - cum[k]) / span if span > 0 else 0.0
            tx = path[k, 0] + f * (path[k + 1, 0] - path[k, 0])
            ty = path[k, 1] + f * (path[k + 1, 1] - path[k, 1])
        dx = tx - x0
        dy = ty - y0
        cx = c * dx + sn * dy
        cy = -sn * dx + c * dy
    else:
        cx, cy = 0.0, 0.0
    prm = prm_base.copy()
    prm[15] = carrot_d
    weights = weights_base.copy()
    weights[6] = weights_base[6] * nominal_weight
    # Arc of every candidate; standing ones brake along the current arc. Neighbours on the
    # same arc form one group (the kernel works out each point's geometry once per arc).
    na = cand_v.shape[0]
    k0 = omega0 / v0 if abs(v0) > 1e-3 else 0.0
    kappas = np.empty(na)
    directions = np.empty(na)
    for a in range(na):
        moving = cand_v[a] != 0.0
        kappas[a] = cand_w[a] / cand_v[a] if moving else k0
        if cand_v[a] < 0.0:
            directions[a] = -1.0
        elif moving:
            directions[a] = 1.0
        else:
            directions[a] = 1.0 if v0 >= 0.0 else -1.0
    groups_l = [0]
    for a in range(1, na):
        if kappas[a] != kappas[a - 1] or directions[a] != directions[a - 1]:
            groups_l.append(a)
    groups_l.append(na)
    groups = np.array(groups_l, dtype=np.int64)
    static_ok, static_t, contact, people_ttc, walk_stop, cost = _evaluate_kernel(
        px, py, cand_v, cand_w, kappas, directions, groups, v0, times, prm, sx, sy, cx, cy, final, ppl, weights,
        nom_v, nom_w)
    ok = np.empty(na, dtype=np.bool_)
    for a in range(na):
        ok[a] = static_ok[a] and people_ttc[a] > hard_time and not math.isfinite(walk_stop[a])
    return ok, cost, static_ok, static_t, contact, people_ttc, walk_stop


PEOPLE_COLUMNS = 11


def people_rows(people: Any) -> np.ndarray:
    """``people`` as (K, 11) rows (see :class:`MotionInputs`); K x 5 rows get no walkway."""
    arr = np.asarray(people, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, PEOPLE_COLUMNS), dtype=np.float64)
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.shape[1] == PEOPLE_COLUMNS:
        return arr
    out = np.zeros((arr.shape[0], PEOPLE_COLUMNS), dtype=np.float64)
    out[:, :5] = arr[:, :5]
    return out
