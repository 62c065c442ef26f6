"""Helpers for the simulator tests.

``read_map``: agv_runtime.planning.map_io.load_map once it is on main; until then a minimal
private reader for the trinary P5 PGM maps that tools/sim/make_scenario_maps.py writes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from agv_runtime.planning.grid_map import GridMap

try:  # the real loader (issue 2)
    from agv_runtime.planning.map_io import load_map as _load_map
except ImportError:  # pragma: no cover - until issue 2 is merged
    _load_map = None


def _read_pgm_p5(path: Path) -> np.ndarray:
    data = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        while data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            pos = data.index(b"\n", pos) + 1
            continue
        start = pos
        while not data[pos:pos + 1].isspace():
            pos += 1
        tokens.append(data[start:pos])
    assert tokens[0] == b"P5" and int(tokens[3]) == 255
    w, h = int(tokens[1]), int(tokens[2])
    return np.frombuffer(data[pos + 1:pos + 1 + w * h], dtype=np.uint8).reshape(h, w)


def read_map(yaml_path: str | Path) -> GridMap:
    yaml_path = Path(yaml_path)
    if _load_map is not None:
        return _load_map(yaml_path)
    meta = yaml.safe_load(yaml_path.read_text())
    img = _read_pgm_p5(yaml_path.parent / meta["image"])
    p = 1.0 - img.astype(float) / 255.0
    occ = np.where(p >= meta["occupied_thresh"], 100, np.where(p <= meta["free_thresh"], 0, -1))
    ox, oy, oyaw = meta["origin"]
    return GridMap(occ[::-1].astype(np.int8), float(meta["resolution"]), ox, oy, oyaw, name=yaml_path.stem)
