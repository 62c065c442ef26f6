"""PNG of a replay: the map with the logged and replayed plans and dead-reckoned tracks, and the
commands over time (logged vs replayed, first divergence marked). Metres, radians, seconds."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from agv_runtime.devtools.replay.engine import ReplayResult
from agv_runtime.devtools.replay.report import tracks
from agv_runtime.planning.grid_map import GridMap


def plot_replay(out_png: str | Path, grid: GridMap, res: ReplayResult,
                logged_plans: Sequence[tuple[float, np.ndarray]] = (), title: str = "", dpi: int = 110) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_png = Path(out_png)
    fig = plt.figure(figsize=(13, 6))
    ax = fig.add_subplot(1, 2, 1)
    x0, x1, y0, y1 = grid.extent
    occ = grid.occupancy.astype(float)
    img = np.where(occ < 0, 0.75, 1.0 - np.clip(occ, 0, 100) / 100.0)
    ax.imshow(img, cmap="gray", vmin=0, vmax=1, origin="lower", extent=(x0, x1, y0, y1), interpolation="nearest")
    for k, (_, path) in enumerate(logged_plans):
        ax.plot(path[:, 0], path[:, 1], "-", color="tab:green", lw=1.2, alpha=0.8,
                label="logged plan" if k == 0 else None)
    for k, (_, path) in enumerate(res.plans):
        ax.plot(path[:, 0], path[:, 1], "--", color="tab:orange", lw=1.2, alpha=0.9,
                label="replayed plan" if k == 0 else None)
    n = res.replayed
    est = res.poses[:n]
    ok = np.all(np.isfinite(est), axis=1)
    if ok.any():
        ax.plot(est[ok, 0], est[ok, 1], "-", color="0.3", lw=1.0, label="pose estimate (logged inputs)")
    logged, replayed = tracks(res)
    if len(logged):
        ax.plot(logged[:, 0], logged[:, 1], "-", color="tab:blue", lw=1.6, label="logged commands (dead reckoning)")
        ax.plot(replayed[:, 0], replayed[:, 1], ":", color="tab:red", lw=1.8, label="replayed commands (dead reckoning)")
    if res.first is not None and ok.any():
        i = min(res.first.index, n - 1)
        if np.all(np.isfinite(res.poses[i])):
            ax.plot(res.poses[i, 0], res.poses[i, 1], "kx", ms=9, mew=2, label=f"first divergence (tick {res.first.tick})")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.legend(loc="best", fontsize=7)
    ax.set_title(title or "replay", fontsize=9)

    t = res.times[:n] - (res.times[0] if n else 0.0)
    for row, (col, name, unit) in enumerate(((0, "v", "m/s"), (1, "omega", "rad/s"))):
        a = fig.add_subplot(2, 2, 2 + 2 * row)
        a.plot(t, res.logged_commands[:n, col], "-", color="tab:blue", lw=1.2, label="logged")
        a.plot(t, res.replayed_commands[:n, col], ":", color="tab:red", lw=1.6, label="replayed")
        if res.first is not None:
            a.axvline(res.first.now - (res.times[0] if n else 0.0), color="k", lw=0.8, ls="--")
        a.set_ylabel(f"{name} ({unit})")
        if row == 1:
            a.set_xlabel("time since the first tick (s)")
        a.legend(loc="best", fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=dpi)
    plt.close(fig)
    return out_png
