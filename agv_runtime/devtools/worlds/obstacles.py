"""Placing unknown boxes and disks across a corridor at a point of the planned path.

A placement works in the cross-section at path point ``p``: ``n`` is the left normal of the
path, the free space spans [-right, +left] along it (to the first map obstacle). Boxes are
aligned with the path (yaw = path direction plus an optional tilt); a span wider than a pallet
(1.2 m) becomes a row of boxes with 1 cm gaps. Passage widths are measured along ``n`` between
the box's projected extent and the corridor's side. Units: metres, radians, map frame.
"""

from __future__ import annotations

import math

import numpy as np

from agv_runtime.devtools.sim.world import BoxObstacle, CircleObstacle

PALLET = (0.4, 1.2)  # m, smallest and largest box side
ROW_GAP = 0.01  # m between the boxes of a row (no robot fits)
WALL_GAP = 0.01  # m kept between a box and the map


def narrowest(radius: float) -> float:
    """The narrowest passage the families leave: 2 (radius + 0.05) m."""
    return 2.0 * (radius + 0.05)


def boxes_across(p, t, n, lo: float, hi: float, along: float, tilt: float = 0.0) -> list[BoxObstacle]:
    """Boxes covering [lo, hi] along ``n`` from ``p`` (m), ``along`` m deep along the path
    direction ``t``; one tilted box when the span is at most a pallet, else a row."""
    span = hi - lo
    if span <= 0.0:
        return []
    yaw = math.atan2(t[1], t[0]) + tilt
    count = max(1, math.ceil((span + ROW_GAP) / (PALLET[1] + ROW_GAP) - 1e-9))
    width = (span - (count - 1) * ROW_GAP) / count
    out = []
    for k in range(count):
        c = lo + k * (width + ROW_GAP) + 0.5 * width
        cx, cy = p[0] + n[0] * c, p[1] + n[1] * c
        # Box x is the path direction, y across it.
        out.append(BoxObstacle((round(float(cx), 4), round(float(cy), 4)),
                               (round(float(along), 4), round(float(width), 4)), round(float(yaw), 5)))
    return out


def projected_half(across: float, along: float, tilt: float) -> float:
    """Half extent (m) along the normal of a box ``across`` x ``along`` tilted by ``tilt``."""
    return 0.5 * (abs(math.cos(tilt)) * across + abs(math.sin(tilt)) * along)


def place(rng: np.random.Generator, mode: str, p, t, n, left: float, right: float, radius: float
          ) -> tuple[list[BoxObstacle], dict]:
    """Boxes for ``mode`` at path point ``p`` (see the module docstring):

    - ``beside``: one box against a side, the rest open (>= the narrowest passage + 0-0.6 m);
    - ``on``: one box about the path, open on at least one side by >= the narrowest passage;
    - ``narrow``: boxes from one side leaving exactly one passage 2 (r + 0.05)..2 (r + 0.15) m;
    - ``block``: a row from side to side: no robot passes (a detour must exist elsewhere).

    Returns the boxes and a description (mode, passage width) or ([], {}) when the corridor
    is too narrow for the mode.
    """
    w = left + right
    gmin = narrowest(radius)
    along = float(rng.uniform(*PALLET))
    side = 1.0 if rng.random() < 0.5 else -1.0  # the side the boxes stand against
    if mode == "block":
        lo, hi = -right + WALL_GAP, left - WALL_GAP
        return boxes_across(p, t, n, lo, hi, along), {"mode": mode, "passage": 0.0}
    if mode == "narrow":
        g = float(rng.uniform(gmin, narrowest(radius + 0.10)))
        e = float(rng.uniform(WALL_GAP, 0.15))
        span = w - e - g
        if span < PALLET[0]:
            return [], {}
        lo, hi = (left - e - span, left - e) if side > 0 else (-right + e, -right + e + span)
        return boxes_across(p, t, n, lo, hi, along), {"mode": mode, "passage": round(g, 3)}
    tilt = float(rng.uniform(-0.15, 0.15))
    across = float(rng.uniform(*PALLET))
    half = projected_half(across, along, tilt)
    if mode == "beside":
        e = float(rng.uniform(WALL_GAP, 0.3))
        g = w - e - 2 * half
        want = gmin + float(rng.uniform(0.0, 0.6))
        if g < want:
            half = 0.5 * (w - e - want)
            across = (2 * half - abs(math.sin(tilt)) * along) / abs(math.cos(tilt))
            if across < PALLET[0]:
                return [], {}
            g = want
        c = (left - e - half) if side > 0 else (-right + e + half)
    else:  # "on"
        c = float(rng.uniform(-0.25, 0.25))
        up, down = left - (c + half), right + (c - half)
        if max(up, down) < gmin:
            want = gmin + float(rng.uniform(0.0, 0.2))
            c = left - want - half if up >= down else -right + want + half
            up, down = left - (c + half), right + (c - half)
            if min(up, down) < WALL_GAP or max(up, down) < gmin - 1e-9:
                return [], {}
        g = max(up, down)
    boxes = boxes_across(p, t, n, c - 0.5 * across, c + 0.5 * across, along, tilt)
    return boxes, {"mode": mode, "passage": round(float(g), 3)}


def disk_on_path(rng: np.random.Generator, p, n, left: float, right: float, radius: float) -> CircleObstacle | None:
    """A small unknown disk (radius 0.1-0.2 m) near the path point ``p``, leaving at least the
    narrowest passage on one side; None when the corridor is too narrow."""
    rc = float(rng.uniform(0.1, 0.2))
    gmin = narrowest(radius)
    off = float(rng.uniform(-0.3, 0.3))
    up, down = left - off - rc, right + off - rc
    if max(up, down) < gmin + 0.02:
        off = left - rc - gmin - 0.05 if up >= down else -(right - rc - gmin - 0.05)
        up, down = left - off - rc, right + off - rc
    if min(up, down) < WALL_GAP or max(up, down) < gmin:
        return None
    return CircleObstacle((round(float(p[0] + n[0] * off), 4), round(float(p[1] + n[1] * off), 4)), round(rc, 4))
