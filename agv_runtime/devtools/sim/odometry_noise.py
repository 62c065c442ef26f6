"""Wheel slip and odometry noise for the simulator (pure given its seed; self-contained).

The simulator knows each wheel's true ground travel; the encoders report something else. This
module turns cumulative true wheel travel (m) into cumulative measured travel (m):

- calibration error: each wheel's travel is scaled by ``1 + scale_error`` (fixed per wheel, drawn
  once from N(0, scale_std)), as with a wrong wheel radius, plus an optional fixed
  ``track_bias`` difference (right minus left scale), which makes odometry curve;
- noise: a random walk whose variance grows with travel, ``noise_std`` per sqrt(m) per wheel;
- slip: at a rate of ``slip_rate`` events per metre of travel, one wheel spins beyond its
  ground travel for ``slip_length`` m of travel, reporting ``1 + slip_gain`` times it (the
  encoder counts wheel turns the ground did not take).

Same seed and same sequence of inputs -> the same outputs (the simulator stays deterministic).
Units: metres; ``update`` takes cumulative values, like :class:`WheelOdometry`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass(frozen=True)
class OdometryNoiseParams:
    scale_std: float = 0.0  # per-wheel scale error standard deviation (fraction)
    track_bias: float = 0.0  # right scale minus left scale (fraction), deterministic
    noise_std: float = 0.0  # random-walk noise, m per sqrt(m) of wheel travel
    slip_rate: float = 0.0  # slip events per metre of (mean) wheel travel
    slip_length: float = 0.3  # wheel travel (m) one slip event lasts
    slip_gain: float = 0.3  # extra measured travel during a slip (fraction of true travel)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("scale_std", "noise_std", "slip_rate", "slip_length", "slip_gain"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"odometry noise {name} must be a finite number >= 0, got {v!r}")

    @property
    def enabled(self) -> bool:
        return any((self.scale_std, self.track_bias, self.noise_std, self.slip_rate))


class OdometryCorruptor:
    """Stateful, seeded: feed true cumulative wheel travel, get measured cumulative travel."""

    def __init__(self, params: OdometryNoiseParams):
        self.params = params
        self._rng = np.random.default_rng(params.seed)
        s = self._rng.normal(0.0, params.scale_std, 2) if params.scale_std > 0 else np.zeros(2)
        self.scale = np.array([1.0 + s[0] - 0.5 * params.track_bias, 1.0 + s[1] + 0.5 * params.track_bias])
        self._true: Optional[np.ndarray] = None  # last true cumulative (left, right)
        self._meas = np.zeros(2)
        self._slip_left = 0.0  # remaining travel (m) of the current slip event
        self._slip_wheel = 0
        self.slip_events = 0

    def update(self, true_left_m: float, true_right_m: float) -> tuple[float, float]:
        """Measured cumulative travel (left, right) in metres for this true cumulative travel."""
        true = np.array([true_left_m, true_right_m], dtype=np.float64)
        if self._true is None:
            self._true = true
            self._meas = true.copy()
            return float(true[0]), float(true[1])
        d = true - self._true
        self._true = true
        p = self.params
        meas = d * self.scale
        if p.noise_std > 0:
            meas = meas + self._rng.normal(0.0, 1.0, 2) * p.noise_std * np.sqrt(np.abs(d))
        travel = float(np.mean(np.abs(d)))
        if p.slip_rate > 0 and travel > 0:
            if self._slip_left <= 0.0 and self._rng.random() < 1.0 - np.exp(-p.slip_rate * travel):
                self._slip_left = p.slip_length
                self._slip_wheel = int(self._rng.integers(0, 2))
                self.slip_events += 1
            if self._slip_left > 0.0:
                w = self._slip_wheel
                meas[w] += p.slip_gain * d[w]
                self._slip_left -= travel
        self._meas = self._meas + meas
        return float(self._meas[0]), float(self._meas[1])
