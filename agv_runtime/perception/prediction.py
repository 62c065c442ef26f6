"""Where tracked obstacles will be: constant-velocity centres and growing radii, for the planner.

Pure and vectorised over tracks and time steps. Frames and units: map frame, metres, seconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Optional

import numpy as np

from agv_runtime.perception.tracker import Track


@dataclass(frozen=True, eq=False)
class Prediction:
    """``times`` (S,) s after ``t0`` (0 first); ``centres`` (S, N, 2) m and ``radii`` (S, N) m of
    the N tracks ``ids`` (N,) at ``t0 + times[k]``; ``moving`` (N,) bool."""

    t0: float
    times: np.ndarray
    ids: np.ndarray
    centres: np.ndarray
    radii: np.ndarray
    moving: np.ndarray


def predict(tracks: Sequence[Track], horizon: float, dt: float, *, t0: Optional[float] = None,
            n_sigma: float = 2.0, static_hold: bool = True) -> Prediction:
    """Centres and radii of ``tracks`` at ``t0 + k dt`` for k = 0 .. floor(horizon / dt).

    ``t0`` (s): the instant of step 0 (default: the newest track stamp); each track is first
    carried from its own ``stamp`` to ``t0``. A moving track keeps its velocity; with
    ``static_hold`` a track that is not ``moving`` stays put (its velocity is noise by the
    tracker's verdict). The radius is the track's radius plus ``n_sigma`` times its position
    standard deviation, which grows on moving tracks with the velocity's:
    sqrt(pos_std^2 + (tau vel_std)^2) at lead time tau.
    """
    if not dt > 0.0 or not horizon >= 0.0:
        raise ValueError(f"predict needs dt > 0 and horizon >= 0, got dt={dt!r}, horizon={horizon!r}")
    steps = int(math.floor(horizon / dt + 1e-9)) + 1
    times = dt * np.arange(steps, dtype=np.float64)
    n = len(tracks)
    if n == 0:
        return Prediction(0.0 if t0 is None else float(t0), times, np.zeros(0, dtype=np.int64),
                          np.zeros((steps, 0, 2)), np.zeros((steps, 0)), np.zeros(0, dtype=bool))
    a = np.array([(tr.x, tr.y, tr.vx, tr.vy, tr.radius, tr.pos_std, tr.vel_std, tr.stamp) for tr in tracks],
                 dtype=np.float64)
    moving = np.array([tr.moving for tr in tracks], dtype=bool)
    ids = np.array([tr.id for tr in tracks], dtype=np.int64)
    start = float(a[:, 7].max()) if t0 is None else float(t0)
    lead = np.maximum(start - a[:, 7], 0.0)  # (N,)
    tau = times[:, None] + lead[None, :]  # (S, N)
    v = a[:, 2:4].copy()
    if static_hold:
        v[~moving] = 0.0
    centres = a[None, :, 0:2] + tau[..., None] * v[None, :, :]
    grow = np.where(moving | (not static_hold), 1.0, 0.0)[None, :] * tau * a[None, :, 6]
    radii = a[None, :, 4] + n_sigma * np.sqrt(a[None, :, 5] ** 2 + grow ** 2)
    return Prediction(start, times, ids, centres, radii, moving)
