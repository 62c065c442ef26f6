"""`sim.*`: the world simulator's own settings (never read by the robot's runtime).

``sim.odometry.*`` corrupts the simulated wheel encoders before the runtime sees them (wheel
slip and odometry noise, issue 8), so that pose drift of odometry-only navigation can be
reproduced and the map-based localizer measured against the true pose. A scenario file's
``odometry:`` block sets the same keys. Units: metres, fractions, events per metre.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class SimOdometryConfig:
    """`sim.odometry.*`: what the simulated encoders report instead of the true wheel travel."""

    scale_std: float = spec(0.0, ge=0.0, doc="per-wheel scale error (fraction, 1 sigma), drawn once per run, as a wrong wheel radius")
    track_bias: float = spec(0.0, ge=-0.5, le=0.5, doc="right minus left wheel scale error (fraction): odometry curves")
    noise_std: float = spec(0.0, ge=0.0, doc="random-walk travel noise per wheel (m per sqrt(m) of travel)")
    slip_rate: float = spec(0.0, ge=0.0, doc="wheel slip events per metre of travel")
    slip_length: float = spec(0.3, gt=0.0, doc="wheel travel one slip event lasts (m)")
    slip_gain: float = spec(0.3, ge=0.0, doc="extra travel the slipping wheel reports (fraction of its true travel)")


@dataclass(frozen=True)
class SimConfig:
    seed: int = spec(0, ge=0, doc="seed of the simulated LiDAR range noise and odometry corruption")
    odometry: SimOdometryConfig = field(default_factory=SimOdometryConfig)
