"""Load ROS map_server maps (YAML + PGM/PNG) into a :class:`GridMap`, and save them.

YAML keys (as nav2_map_server reads them): ``image`` (absolute or relative to the YAML file),
``resolution`` (m/pixel, > 0), ``origin: [x, y, yaw]`` (m, m, rad: pose of the lower-left
pixel, exactly 3 numbers), ``occupied_thresh`` and ``free_thresh`` (0 <= free < occupied <= 1),
``negate`` (0/1 or bool, default 0), ``mode`` (``trinary`` default, ``scale``, ``raw``).

Pixel rule: ``shade = mean(channels) / max`` (in ``trinary`` mode an alpha channel is averaged in
as one more channel); ``p = 1 - shade`` unless ``negate`` (then ``p = shade``).
- trinary: ``p >= occupied_thresh`` -> 100, ``p <= free_thresh`` -> 0, else -1 (unknown).
- scale: alpha < max -> -1; ``p >= occupied_thresh`` -> 100; ``p <= free_thresh`` -> 0; in
  between linearly to 0..100 (rounded). Only 100 is an obstacle for the planner.
- raw: the gray value itself (0..255 scale, rounded) if it is in 0..100, else -1; values
  ``>= round(occupied_thresh * 100)`` are obstacles for the planner. ``negate`` does not apply.
The image is flipped vertically so that grid row 0 is the image's bottom row, at the origin.
Thresholds at equality follow the project's reading of Nav2 (ecosystem.md §1.3).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agv_runtime.planning.grid_map import OCCUPIED, UNKNOWN, GridMap
from agv_runtime.textfile import TextFileError, read_text, yaml_error_line

MODES = ("trinary", "scale", "raw")


class MapError(ValueError):
    """A bad map file; the message names the file and, where it applies, the key."""

    def __init__(self, path: str | Path, message: str, key: str | None = None):
        self.path = str(path)
        self.key = key
        super().__init__(f"{path}: {key}: {message}" if key else f"{path}: {message}")


def load_map(yaml_path: str | Path) -> GridMap:
    """Read a map_server YAML file and its image; raises :class:`MapError` on any problem."""
    path = Path(yaml_path)
    meta = _read_yaml(path)
    image_rel = _required(meta, "image", path)
    if not isinstance(image_rel, str) or not image_rel:
        raise MapError(path, f"expected a file name, got {image_rel!r}", "image")
    image_path = Path(image_rel)
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    resolution = _number(meta, "resolution", path)
    if not resolution > 0:
        raise MapError(path, f"expected a number > 0, got {resolution!r}", "resolution")
    origin = _required(meta, "origin", path)
    if not isinstance(origin, (list, tuple)) or len(origin) != 3:
        raise MapError(path, f"expected a list of exactly 3 numbers [x, y, yaw], got {origin!r}", "origin")
    if not all(_is_number(v) and math.isfinite(float(v)) for v in origin):
        raise MapError(path, f"expected 3 finite numbers [x, y, yaw], got {origin!r}", "origin")
    occ_t = _number(meta, "occupied_thresh", path)
    free_t = _number(meta, "free_thresh", path)
    if not 0.0 <= occ_t <= 1.0:
        raise MapError(path, f"expected a number in [0, 1], got {occ_t!r}", "occupied_thresh")
    if not 0.0 <= free_t <= 1.0:
        raise MapError(path, f"expected a number in [0, 1], got {free_t!r}", "free_thresh")
    if not free_t < occ_t:
        raise MapError(path, f"free_thresh {free_t} must be below occupied_thresh {occ_t}", "free_thresh")
    negate = meta.get("negate", 0)
    if isinstance(negate, bool):
        negate = int(negate)
    if negate not in (0, 1) or isinstance(negate, float):
        raise MapError(path, f"expected 0, 1, true or false, got {negate!r}", "negate")
    mode = meta.get("mode", "trinary")
    if mode not in MODES:
        raise MapError(path, f"expected one of {', '.join(MODES)}, got {mode!r}", "mode")
    shade, alpha_ok, gray = _read_image(image_path, path, mode)
    occupancy = pixels_to_occupancy(shade, alpha_ok, gray, mode, bool(negate), occ_t, free_t)
    occupancy = np.ascontiguousarray(np.flipud(occupancy))  # image row 0 is the top; grid row 0 at the origin
    if mode == "raw":
        occupied_level = int(round(occ_t * 100))
    else:
        occupied_level = OCCUPIED
    return GridMap(occupancy=occupancy, resolution=float(resolution), origin_x=float(origin[0]),
                   origin_y=float(origin[1]), origin_yaw=float(origin[2]), name=path.stem,
                   occupied_thresh=occupied_level)


def pixels_to_occupancy(shade: np.ndarray, alpha_ok: np.ndarray, gray: np.ndarray, mode: str,
                        negate: bool, occupied_thresh: float, free_thresh: float) -> np.ndarray:
    """Image-order pixel values -> int8 occupancy (not flipped). See the module docstring.

    ``shade`` float [h, w] in 0..1 (trinary: alpha already averaged in); ``alpha_ok`` bool
    (pixel fully opaque); ``gray`` float [h, w] the colour mean on a 0..255 scale (raw mode).
    """
    if mode == "raw":
        v = np.rint(gray)
        return np.where((v >= 0) & (v <= 100), v, UNKNOWN).astype(np.int8)
    p = shade if negate else 1.0 - shade
    occupied = p >= occupied_thresh
    free = p <= free_thresh
    if mode == "trinary":
        out = np.full(p.shape, UNKNOWN, dtype=np.int8)
    else:
        scaled = np.rint((p - free_thresh) / (occupied_thresh - free_thresh) * 100.0)
        out = np.clip(scaled, 0, 100).astype(np.int8)
    out[occupied] = OCCUPIED
    out[free] = 0
    if mode == "scale":
        out[~alpha_ok] = UNKNOWN
    return out


def save_map(grid: GridMap, yaml_path: str | Path, image_name: str | None = None, occupied_thresh: float = 0.65,
             free_thresh: float = 0.196) -> Path:
    """Write ``grid`` as a trinary map_server map (PGM + YAML); returns the YAML path.

    Occupied -> black (0), free -> white (254), unknown -> grey (205), as map_saver writes.
    """
    from PIL import Image

    yaml_path = Path(yaml_path)
    image_name = image_name or yaml_path.with_suffix(".pgm").name
    occ = grid.occupancy
    img = np.full(occ.shape, 205, dtype=np.uint8)
    img[occ == 0] = 254
    img[occ >= grid.occupied_thresh] = 0
    Image.fromarray(np.flipud(img), mode="L").save(yaml_path.parent / image_name)
    meta = {
        "image": image_name,
        "mode": "trinary",
        "resolution": float(grid.resolution),
        "origin": [float(grid.origin_x), float(grid.origin_y), float(grid.origin_yaw)],
        "negate": 0,
        "occupied_thresh": occupied_thresh,
        "free_thresh": free_thresh,
    }
    yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False, default_flow_style=None))
    return yaml_path


# --------------------------------------------------------------------------- helpers


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = read_text(path, "map file")
    except TextFileError as exc:  # e.g. the PGM given instead of its YAML
        raise MapError(path, f"{exc}; a map_server YAML is expected") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise MapError(path, yaml_error_line(exc)) from None
    if not isinstance(data, dict):
        raise MapError(path, "the top level must be a mapping of map_server keys")
    return data


def _required(meta: dict[str, Any], key: str, path: Path) -> Any:
    if key not in meta or meta[key] is None:
        raise MapError(path, "required key is missing", key)
    return meta[key]


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(meta: dict[str, Any], key: str, path: Path) -> float:
    v = _required(meta, key, path)
    if not _is_number(v) or not math.isfinite(float(v)):
        raise MapError(path, f"expected a finite number, got {v!r}", key)
    return float(v)


def _read_image(image_path: Path, yaml_path: Path, mode: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """-> (shade 0..1, alpha_ok bool, gray 0..255) arrays in image row order."""
    try:
        from PIL import Image, UnidentifiedImageError
    except ImportError:  # pragma: no cover - pillow is a dependency
        raise MapError(yaml_path, "reading map images needs pillow (pip install pillow)", "image") from None
    if not image_path.is_file():
        raise MapError(yaml_path, f"image file {str(image_path)!r} not found", "image")
    try:
        with Image.open(image_path) as opened:
            opened.load()
            img: Image.Image = opened
            pil_mode = img.mode
            if pil_mode == "P":
                img = img.convert("RGBA" if "transparency" in img.info else "RGB")
                pil_mode = img.mode
            elif pil_mode == "1":
                img = img.convert("L")
                pil_mode = "L"
            arr = np.asarray(img)
    except (OSError, UnidentifiedImageError, ValueError) as exc:
        raise MapError(yaml_path, f"cannot read image {str(image_path)!r}: {exc}", "image") from None
    if pil_mode in ("I;16", "I;16B", "I;16L", "I"):
        maxval = 65535.0
        arr = arr.astype(np.float64)
        color = arr
        alpha = None
    elif arr.dtype == np.uint8:
        maxval = 255.0
        arr = arr.astype(np.float64)
        if arr.ndim == 2:
            color, alpha = arr, None
        elif pil_mode == "LA":
            color, alpha = arr[..., 0], arr[..., 1]
        elif pil_mode == "RGBA":
            color, alpha = arr[..., :3].mean(axis=2), arr[..., 3]
        elif pil_mode == "RGB":
            color, alpha = arr.mean(axis=2), None
        else:
            raise MapError(yaml_path, f"unsupported image mode {pil_mode!r} in {str(image_path)!r}", "image")
    else:
        raise MapError(yaml_path, f"unsupported image mode {pil_mode!r} in {str(image_path)!r}", "image")
    if color.ndim != 2 or color.size == 0:
        raise MapError(yaml_path, f"image {str(image_path)!r} is empty or not 2-D", "image")
    gray = color * (255.0 / maxval)
    if alpha is None:
        shade = color / maxval
        alpha_ok = np.ones(color.shape, dtype=bool)
    else:
        alpha_ok = alpha >= maxval
        if mode == "trinary":
            # Nav2 averages alpha in as a fourth channel with the three colour channels.
            shade = (3.0 * color + alpha) / (4.0 * maxval)
        else:
            shade = color / maxval
    return shade, alpha_ok, gray
