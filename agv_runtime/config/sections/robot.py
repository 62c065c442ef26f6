"""`robot.*`: the vehicle's body and motion limits (metres, seconds, radians)."""

from __future__ import annotations

from dataclasses import dataclass

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class RobotConfig:
    """Defaults are the paper's simulated robot (diameter 0.5 m, 0.5 m/s, 0.8 rad/s)."""

    radius: float = spec(
        0.25, gt=0.0,
        doc="robot disk radius (m); C-space: a cell is an obstacle iff its centre is within this distance of "
            "an obstacle cell centre (Euclidean); also the clearance disk",
    )
    v_max: float = spec(0.5, gt=0.0, doc="maximum forward speed (m/s)")
    omega_max: float = spec(0.8, gt=0.0, doc="maximum turn rate (rad/s)")
    acc_max: float = spec(1.0, gt=0.0, doc="maximum linear acceleration (m/s^2); beyond the paper")
    alpha_max: float = spec(2.0, gt=0.0, doc="maximum angular acceleration (rad/s^2); beyond the paper")
