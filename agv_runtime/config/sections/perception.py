"""`perception.*`: moving-obstacle tracking from the LiDAR (metres, seconds, radians).

Defaults were tuned with ``python -m agv_runtime.devtools.track_eval`` on generated worlds (seeds
< 10000; see the README's perception section for the held-out figures).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from agv_runtime.config.loader import ConfigError, spec


@dataclass(frozen=True)
class TrackingConfig:
    """`perception.tracking.*`: clustering, constant-velocity Kalman tracks, the moving flag."""

    enabled: bool = spec(True, doc="track the returns the map does not explain (tracks on TickOutput, MCAP, Zenoh)")
    max_range: float = spec(
        10.0, gt=0.0,
        doc="obstacles whose centre is farther than this from the robot are not tracked (returns up to "
            "max_range + max_extent are clustered, so one at the limit is seen whole) (m)",
    )
    explain_tolerance: float = spec(
        0.15, ge=0.0,
        doc="a return within this distance of a map obstacle cell is static structure, never tracked (m)",
    )
    jump_distance: float = spec(
        0.10, gt=0.0, doc="segmentation: consecutive returns farther apart than this + jump_ratio x range split (m)"
    )
    jump_ratio: float = spec(0.05, ge=0.0, doc="range-adaptive part of the split threshold (m per m of range)")
    max_gap_beams: int = spec(
        6, ge=0, doc="a cluster continues across at most this many skipped beams (explained, invalid or nearer)"
    )
    min_points: int = spec(3, ge=1, doc="clusters with fewer returns are dropped")
    max_extent: float = spec(
        1.2, gt=0.0, doc="clusters whose bounding box diagonal exceeds this are static structure, not tracked (m)"
    )
    min_radius: float = spec(0.1, gt=0.0, doc="smallest obstacle radius a cluster is given (m)")
    max_radius: float = spec(0.6, gt=0.0, doc="largest obstacle radius a cluster is given (m)")
    measurement_std: float = spec(
        0.08, gt=0.0, doc="1-sigma error of a cluster centre, per axis, pose error included (m)"
    )
    accel_noise: float = spec(
        0.5, gt=0.0, doc="process noise: spectral density q of the white-noise acceleration (m^2/s^3)"
    )
    init_speed_std: float = spec(1.0, gt=0.0, doc="1-sigma of a new track's velocity, per axis (m/s)")
    gate_chi2: float = spec(
        9.21, gt=0.0, doc="association gate on the squared Mahalanobis distance (9.21 = 99 % for 2 dof)"
    )
    gate_distance: float = spec(1.0, gt=0.0, doc="association gate on the centre distance (m)")
    confirm_hits: int = spec(3, ge=1, doc="a tentative track is confirmed after this many associated scans")
    tentative_misses: int = spec(
        2, ge=1,
        doc="a tentative track, or one the LiDAR sees through (every beam across its middle returns from beyond its centre), is deleted "
            "after this many consecutive misses",
    )
    max_misses: int = spec(
        15, ge=1, doc="a confirmed, occluded track coasts through at most this many consecutive missed scans"
    )
    max_coast: float = spec(1.2, gt=0.0, doc="a track is deleted after this long without an update (s)")
    blind_coast: float = spec(
        4.0, gt=0.0, doc="a confirmed track outside the scanner's field of view (behind the robot) is carried on, "
        "predicted, this long without an update (s)"
    )
    moving_speed: float = spec(
        0.15, gt=0.0, doc="a track becomes moving once its speed stays above this for moving_time (m/s)"
    )
    moving_time: float = spec(0.3, ge=0.0, doc="time the speed must stay above moving_speed (s)")
    moving_distance: float = spec(
        0.25, ge=0.0, doc="...and it must have moved this far meanwhile (pose jitter and view changes do not) (m)"
    )
    still_speed: float = spec(0.08, ge=0.0, doc="a moving track stops being moving below this speed... (m/s)")
    still_time: float = spec(1.0, ge=0.0, doc="...held for this long (s)")
    radius_smoothing: float = spec(
        0.3, gt=0.0, le=1.0, doc="weight of a new cluster radius in a track's radius (exponential average)"
    )
    max_tracks: int = spec(64, ge=1, doc="at most this many tracks; further clusters start none")
    predict_horizon: float = spec(2.5, gt=0.0, doc="Tracker.predict: how far ahead (s)")
    predict_dt: float = spec(0.25, gt=0.0, doc="Tracker.predict: time step of the predicted centres (s)")
    predict_sigma: float = spec(
        2.0, ge=0.0, doc="Tracker.predict: the radius grows by this many sigma of the position uncertainty"
    )

    def validate(self) -> None:
        if self.max_radius < self.min_radius:
            raise ConfigError("max_radius", f"must be >= min_radius ({self.min_radius:g})")
        if self.still_speed >= self.moving_speed:
            raise ConfigError("still_speed", f"must be below moving_speed ({self.moving_speed:g}) for hysteresis")
        if self.predict_dt > self.predict_horizon:
            raise ConfigError("predict_dt", f"must be <= predict_horizon ({self.predict_horizon:g})")
        if self.max_misses < self.tentative_misses:
            raise ConfigError("max_misses", f"must be >= tentative_misses ({self.tentative_misses})")


@dataclass(frozen=True)
class PerceptionConfig:
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
