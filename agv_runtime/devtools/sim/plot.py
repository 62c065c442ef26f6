"""PNG of a run, in the style of the paper's Fig. 15-16: the map, the planned path and its key
points, the driven track, the unknown and moving obstacles, start and goals. Metres, map frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Optional

import numpy as np

from agv_runtime.planning.grid_map import GridMap


def plot_run(
    out_png: str | Path,
    grid: GridMap,
    *,
    world=None,
    planned_path_xy: Optional[np.ndarray] = None,
    key_points_xy: Optional[np.ndarray] = None,
    track_xy: Optional[np.ndarray] = None,
    start: Optional[Sequence[float]] = None,
    goals: Sequence[Sequence[float]] = (),
    contact_xy: Optional[Sequence[float]] = None,
    robot_radius: float = 0.25,
    t_end: Optional[float] = None,
    title: str = "",
    dpi: int = 110,
) -> Path:
    """Draw and save ``out_png``; returns its path. ``world`` (a agv_runtime.devtools.sim.world.World) adds
    its boxes and circles and the routes of its dynamic obstacles (their disks drawn at
    ``t_end``). All optional layers are skipped when None."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Patch, Polygon

    x0, x1, y0, y1 = grid.extent
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    fig, ax = plt.subplots(figsize=(9.0, max(3.0, 9.0 * aspect) + 0.6))
    occ = grid.occupancy
    shade = np.where(occ < 0, 0.75, np.where(occ >= grid.occupied_thresh, 0.0, 1.0))
    ax.imshow(shade, cmap="gray", vmin=0.0, vmax=1.0, origin="lower", extent=(x0, x1, y0, y1),
              interpolation="nearest")
    if world is not None:
        unknown = "unknown obstacle (not on the map)"
        shapes: list[Patch] = [Polygon(b.corners(), closed=True) for b in world.boxes]
        shapes += [Circle(c.center, c.radius) for c in world.circles]
        for n, patch in enumerate(shapes):
            patch.set(color="tab:red", alpha=0.8, label=unknown if n == 0 else None)
            ax.add_patch(patch)
        for n, d in enumerate(world.dynamic):
            route = d._pts
            ax.plot(route[:, 0], route[:, 1], ":", color="tab:purple", lw=1.2,
                    label="person's route (moving obstacle)" if n == 0 else None)
            if t_end is not None:
                p = d.position(t_end)
                ax.add_patch(Circle((p[0], p[1]), d.radius, color="tab:purple", alpha=0.7,
                                    label=f"person at t = {t_end:.1f} s" if n == 0 else None))
    if planned_path_xy is not None and len(planned_path_xy):
        p = np.asarray(planned_path_xy)
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1.5, label="planned path (safe A*)")
    if key_points_xy is not None and len(key_points_xy):
        k = np.asarray(key_points_xy)
        ax.plot(k[:, 0], k[:, 1], "o", color="tab:orange", ms=6, mec="k", label="key points")
    if track_xy is not None and len(track_xy):
        tr = np.asarray(track_xy)
        ax.plot(tr[:, 0], tr[:, 1], "-", color="tab:green", lw=2.0, label="driven track")
        ax.add_patch(Circle((tr[-1, 0], tr[-1, 1]), robot_radius, fill=False, color="tab:green", lw=1.5))
    if start is not None:
        ax.plot([start[0]], [start[1]], "s", color="tab:green", ms=9, mec="k", label="start")
    for n, g in enumerate(goals):
        ax.plot([g[0]], [g[1]], "*", color="gold", ms=15, mec="k", label="goal" if n == 0 else None)
    if contact_xy is not None:
        ax.plot([contact_xy[0]], [contact_xy[1]], "X", color="red", ms=14, mec="k", label="collision")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=4, fontsize=8, frameon=False)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    # The legend's entries as PNG text too, so a test (or a script) can see what the figure names.
    fig.savefig(out, dpi=dpi, metadata={"Legend": "; ".join(labels)})
    plt.close(fig)
    return out
