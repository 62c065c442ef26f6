"""Velocity of the adaptive-window local planner (paper §3.4, eq. 16-17) and its limits.

Units: m/s, rad/s, seconds; robot frame, Phi_rob = 0.
"""

from __future__ import annotations

import math

from agv_runtime.types import VelocityCommand


def paper_velocity(
    phi_star: float,
    dw_rob: float,
    dist: float,
    subgoal_in_region: bool,
    k_v: float,
    k_omega: float,
    period: float,
    v_max: float,
    omega_max: float,
    turn_in_place: bool = False,
) -> VelocityCommand:
    """Eq. 16-17 with the paper's limits.

    ``v = k_v * dw_rob * max(cos(Phi* - Phi_rob), 0)``, ``omega = k_omega * (Phi* - Phi_rob)``;
    then ``v <= |RG_t| / T`` when G_t lies in Psi(Phi*), ``|omega| <= |Phi* - Phi_rob| / T``,
    ``v <= v_max``, ``|omega| <= omega_max``. ``turn_in_place`` (the open cases) forces v = 0.
    """
    if turn_in_place:
        v = 0.0
    else:
        v = k_v * dw_rob * max(math.cos(phi_star), 0.0)
        if subgoal_in_region:
            v = min(v, dist / period)
        v = min(v, v_max)
    cap = min(abs(phi_star) / period, omega_max)
    omega = min(max(k_omega * phi_star, -cap), cap)
    return VelocityCommand(float(v), float(omega))


def goal_braking_speed(dist: float, goal_tolerance: float, acc_max: float) -> float:
    """Beyond the paper: a braking profile that ends at the goal's tolerance circle.

    ``sqrt(acc_max * max(|RG| - goal_tolerance, 0))`` (m/s): constant deceleration acc_max / 2,
    half of what the acceleration limit allows, so the sampled command can follow it and the
    robot crosses the circle at no more than about acc_max * T (the final stop is then within
    one acceleration step). Applied on the final goal only.
    """
    return math.sqrt(acc_max * max(dist - goal_tolerance, 0.0))


def limit_acceleration(cmd: VelocityCommand, previous: VelocityCommand, acc_max: float,
                       alpha_max: float, period: float) -> VelocityCommand:
    """Beyond the paper: ``|v - v_prev| <= acc_max T`` and ``|omega - omega_prev| <= alpha_max T``."""
    dv = acc_max * period
    dw = alpha_max * period
    v = min(max(cmd.v, previous.v - dv), previous.v + dv)
    omega = min(max(cmd.omega, previous.omega - dw), previous.omega + dw)
    return VelocityCommand(float(v), float(omega))

