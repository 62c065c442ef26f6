"""Moving direction of the adaptive-window local planner (paper §3.3, eq. 9-15).

Pure functions on a :class:`~agv_runtime.planning.window.WindowView`. Robot frame, REP-103,
radians; the heading beam angle Phi_rob is 0. Beam k has angle ``angle_min + k * inc``.
Because beams are evenly spaced, the arg-min / arg-max of eq. 12-14 are taken in beam-index
space (exact integers: ties always go to the lower index, i.e. the clockwise side).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agv_runtime.planning.window import WindowView, travelable_runs

# Kinds of choice (also the local planner's status words).
REGIONS = "regions"  # eq. 12-15
DIRECT = "direct"  # the subgoal is in plain sight inside the window: Phi* = Phi_t
NO_REGION = "no_region"  # Psi_path is empty: stop and turn toward the widest opening
OUTSIDE_FOV = "turn_to_subgoal"  # the subgoal's bearing is outside the scan: turn in place
# **[decision]** A turn in place toward a subgoal outside the field of view goes on until the
# subgoal is this far (rad) inside it: right at the edge, eq. 12-15 can turn the robot back out
# (the region nearest the subgoal lies at the edge, its safest and smoothest beams nearer the
# heading) and the robot turns to and fro at the edge for good.
TURN_HYSTERESIS = 0.35


@dataclass(frozen=True)
class DirectionChoice:
    """The chosen direction Phi* (rad, robot frame) and the intermediate angles of eq. 12-14.

    ``phi_gt``, ``phi_saf``, ``phi_smo`` are NaN unless ``kind == "regions"``; ``region`` is the
    index of Psi(Phi*) in the window's runs (-1 if none); ``beam_t`` the beam l_t nearest the
    subgoal bearing (-1 outside the field of view); ``subgoal_in_region`` says whether G_t lies
    in Psi(Phi*) (the v <= |RG_t| / T limit applies); ``turn_in_place`` forces v = 0.
    """

    kind: str
    phi_star: float
    phi_gt: float = math.nan
    phi_saf: float = math.nan
    phi_smo: float = math.nan
    phi_t: float = math.nan
    beam_t: int = -1
    region: int = -1
    subgoal_in_region: bool = False
    turn_in_place: bool = False


def beam_index(angle: float, angle_min: float, angle_increment: float, count: int) -> int:
    """Index of the beam nearest ``angle`` (clipped to the scan)."""
    k = int(round((angle - angle_min) / angle_increment))
    return min(max(k, 0), count - 1)


def in_field_of_view(angle: float, angle_min: float, angle_increment: float, count: int) -> bool:
    """True if ``angle`` lies within half a beam of the scanned sector."""
    half = 0.5 * angle_increment
    return angle_min - half <= angle <= angle_min + (count - 1) * angle_increment + half


def region_of(beam: int, starts: np.ndarray, ends: np.ndarray) -> int:
    """Index of the run containing ``beam``, or -1."""
    r = int(np.searchsorted(starts, beam, side="right")) - 1
    return r if r >= 0 and beam <= int(ends[r]) else -1


def nearest_free_beam(t: int, starts: np.ndarray, ends: np.ndarray) -> tuple[int, int]:
    """Eq. 12: ``argmin_{i in Psi_path} |Phi_i - Phi_t|`` -> (beam, run index); needs a run."""
    cand = np.clip(t, starts, ends)  # nearest beam of each run
    r = int(np.argmin(np.abs(cand - t)))  # first minimum: the lower-angle run on a tie
    return int(cand[r]), r


def safest_beam(start: int, end: int) -> int:
    """Eq. 13: ``argmax_{i in run} min(|Phi_i - Phi_left|, |Phi_i - Phi_right|)`` (the middle)."""
    return start + (end - start) // 2


def smoothest_beam(rob: int, start: int, end: int) -> int:
    """Eq. 14: ``argmin_{i in run} |Phi_i - Phi_rob|`` (the run's beam nearest the heading)."""
    return min(max(rob, start), end)


def widest_opening(dw: np.ndarray, r_rob: float) -> int:
    """**[decision]** Open case "no travelable region": the beam to turn toward.

    The opening is the longest contiguous run of beams whose window distance is within r_rob of
    the deepest one (``dw >= max(dw) - r_rob``); its middle beam is returned. Returns -1 when
    nothing is open (``max(dw) <= r_rob``: every direction is blocked within the robot radius),
    in which case the caller turns toward the subgoal.
    """
    deepest = float(dw.max())
    if deepest <= r_rob:
        return -1
    starts, ends = travelable_runs(dw >= deepest - r_rob)
    lengths = ends - starts
    r = int(np.argmax(lengths))
    return safest_beam(int(starts[r]), int(ends[r]))


def choose_direction(
    view: WindowView,
    angles: np.ndarray,
    angle_min: float,
    angle_increment: float,
    dist: float,
    theta_gr: float,
    k_gt: float,
    k_saf: float,
    k_smo: float,
    r_rob: float,
    turning: bool = False,
) -> DirectionChoice:
    """Eq. 12-15 and the cases around them, in this order.

    1. **[decision]** subgoal bearing ``theta_gr`` outside the field of view: turn in place
       toward it (``phi_star = theta_gr``).
    2. ``|RG_t| < r_win`` and ``|RG_t| < dw_t``: the subgoal is in plain sight, Phi* = Phi_t
       (unless the near-field disk check blocks beam t, beyond the paper).
    3. **[decision]** Psi_path empty: turn in place toward :func:`widest_opening`, or toward
       the subgoal when nothing is open.
    4. Eq. 12-15: Phi* = k_Gt Phi*_Gt + k_saf Phi*_saf + k_smo Phi*_smo inside Psi(Phi*).

    ``dist`` = |RG_t| (m); ``theta_gr`` = wrap(theta_Gt - theta_R) (rad). ``turning``: the last
    period turned in place toward this subgoal (case 1); the turn goes on until the subgoal is
    TURN_HYSTERESIS inside the field of view.
    """
    n = view.dw.size
    inside = in_field_of_view(theta_gr, angle_min, angle_increment, n)
    if inside and turning:
        lo = angle_min + TURN_HYSTERESIS
        hi = angle_min + (n - 1) * angle_increment - TURN_HYSTERESIS
        inside = lo <= theta_gr <= hi
    if not inside:
        return DirectionChoice(OUTSIDE_FOV, float(theta_gr), turn_in_place=True)
    t = beam_index(theta_gr, angle_min, angle_increment, n)
    phi_t = float(angles[t])
    near_blocked = view.blocked is not None and bool(view.blocked[t])
    if dist < view.r_win and dist < float(view.dw[t]) and not near_blocked:
        return DirectionChoice(DIRECT, phi_t, phi_t=phi_t, beam_t=t,
                               region=region_of(t, view.starts, view.ends), subgoal_in_region=True)
    if view.starts.size == 0:
        k = widest_opening(view.dw, r_rob)
        target = float(theta_gr) if k < 0 else float(angles[k])
        return DirectionChoice(NO_REGION, target, phi_t=phi_t, beam_t=t, turn_in_place=True)
    gt, r = nearest_free_beam(t, view.starts, view.ends)
    s, e = int(view.starts[r]), int(view.ends[r])
    saf = safest_beam(s, e)
    rob = beam_index(0.0, angle_min, angle_increment, n)
    smo = smoothest_beam(rob, s, e)
    phi_gt, phi_saf, phi_smo = float(angles[gt]), float(angles[saf]), float(angles[smo])
    phi_star = k_gt * phi_gt + k_saf * phi_saf + k_smo * phi_smo
    in_region = s <= t <= e and dist < view.r_win
    return DirectionChoice(REGIONS, phi_star, phi_gt, phi_saf, phi_smo, phi_t, t, r, in_region)
