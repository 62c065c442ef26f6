"""Write a generated world as a standard scenario: ``DIR/<name>.yaml`` and its map
``DIR/maps/<name>.{yaml,pgm}`` (ROS map_server, trinary). `agv sim --fast --scenario
DIR/<name>.yaml` then runs exactly what bench-nav ran: floats are written with their shortest
round-tripping representation (PyYAML uses repr), the map's cells are 0 or 100 only, so they
come back identical, and the robot radius travels in the scenario's ``set:``."""

from __future__ import annotations

from pathlib import Path

import yaml

from agv_runtime.planning.map_io import save_map


def scenario_document(world, map_rel: str) -> dict:
    """The scenario YAML of ``world`` as a mapping (format: agv_runtime.devtools.sim.scenario)."""
    doc: dict = {
        "description": world.description,
        "map": map_rel,
        "start": [world.start.x, world.start.y, world.start.theta],
        "goal": list(world.goals[0]) if len(world.goals) == 1 else None,
        "time_limit": world.time_limit,
    }
    if len(world.goals) != 1:
        del doc["goal"]
        doc["goals"] = [list(g) for g in world.goals]
    if world.boxes or world.circles:
        doc["unknown_obstacles"] = (
            [{"type": "box", "center": list(b.center), "size": list(b.size), "yaw": b.yaw} for b in world.boxes]
            + [{"type": "circle", "center": list(c.center), "radius": c.radius} for c in world.circles])
    if world.dynamic:
        doc["dynamic_obstacles"] = [
            {"type": "circle", "radius": d.radius, "waypoints": [list(w) for w in d.waypoints], "speed": d.speed,
             "loop": d.loop, "start_time": d.start_time} for d in world.dynamic]
    doc["lidar"] = {"frequency": 50, "resolution": 0.5, "noise_std": 0.01}
    doc["set"] = {k: v for k, v in world.overrides}
    return doc


def export_world(world, out_dir: Path) -> Path:
    """Write ``world`` into ``out_dir``; returns the scenario file's path."""
    out_dir = Path(out_dir)
    maps = out_dir / "maps"
    maps.mkdir(parents=True, exist_ok=True)
    save_map(world.grid, maps / f"{world.name}.yaml")
    path = out_dir / f"{world.name}.yaml"
    text = yaml.safe_dump(scenario_document(world, f"maps/{world.name}.yaml"), sort_keys=False,
                          default_flow_style=None, width=100)
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path
