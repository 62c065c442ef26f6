"""The occupancy grid every component shares.

Indexing: cell (i, j) has i along x (column) and j along y (row); the array is stored
``occupancy[j, i]`` (row-major, y-major from the origin, i.e. after the map_server image flip).
Cell (0, 0) is the one at the origin; the centre of cell (i, j) is
``origin + ((i + 0.5) * resolution, (j + 0.5) * resolution)``. The origin's yaw is kept but, as
in most of ROS, only zero yaw is supported by the planners.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, overload

import numpy as np
import numpy.typing as npt

FREE = 0
OCCUPIED = 100
UNKNOWN = -1


@dataclass(frozen=True, eq=False)
class GridMap:
    occupancy: np.ndarray  # int8 [ny, nx]: 0 free, 100 occupied, -1 unknown (scale mode: 0..100)
    resolution: float  # metres per cell
    origin_x: float  # metres, map frame: lower-left corner of cell (0, 0)
    origin_y: float
    origin_yaw: float = 0.0
    name: str = "map"
    occupied_thresh: int = 65  # occupancy values >= this are obstacles (for scale-mode maps)

    def __post_init__(self) -> None:
        occ = np.ascontiguousarray(self.occupancy, dtype=np.int8)
        if occ.ndim != 2:
            raise ValueError("GridMap.occupancy must be 2-D [rows=y, cols=x]")
        object.__setattr__(self, "occupancy", occ)

    @property
    def width(self) -> int:
        """Cells along x (columns)."""
        return int(self.occupancy.shape[1])

    @property
    def height(self) -> int:
        """Cells along y (rows)."""
        return int(self.occupancy.shape[0])

    def obstacle_mask(self, unknown_is_obstacle: bool = True) -> np.ndarray:
        """bool [ny, nx]: True where the cell is an obstacle."""
        occ = self.occupancy
        mask = occ >= self.occupied_thresh
        if unknown_is_obstacle:
            mask |= occ < 0
        return mask

    # Arrays in, arrays out; plain numbers in, numpy scalars out (array-likes: arrays).
    @overload
    def world_to_cell(self, x: np.ndarray, y: np.ndarray) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]: ...
    @overload
    def world_to_cell(self, x: float, y: float) -> tuple[np.int64, np.int64]: ...
    @overload
    def world_to_cell(self, x: npt.ArrayLike, y: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]: ...
    def world_to_cell(self, x: npt.ArrayLike, y: npt.ArrayLike) -> tuple[Any, Any]:
        """Metres (map frame) -> integer cell indices (i, j); may be out of bounds."""
        i = np.floor((np.asarray(x, dtype=float) - self.origin_x) / self.resolution).astype(np.int64)
        j = np.floor((np.asarray(y, dtype=float) - self.origin_y) / self.resolution).astype(np.int64)
        return i, j

    @overload
    def cell_to_world(
        self, i: np.ndarray, j: np.ndarray
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    @overload
    def cell_to_world(self, i: float, j: float) -> tuple[np.float64, np.float64]: ...
    @overload
    def cell_to_world(
        self, i: npt.ArrayLike, j: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    def cell_to_world(self, i: npt.ArrayLike, j: npt.ArrayLike) -> tuple[Any, Any]:
        """Cell indices -> centre of the cell in metres (map frame)."""
        x = self.origin_x + (np.asarray(i, dtype=float) + 0.5) * self.resolution
        y = self.origin_y + (np.asarray(j, dtype=float) + 0.5) * self.resolution
        return x, y

    @overload
    def in_bounds(self, i: np.ndarray, j: np.ndarray) -> npt.NDArray[np.bool_]: ...
    @overload
    def in_bounds(self, i: float, j: float) -> np.bool_: ...
    @overload
    def in_bounds(self, i: npt.ArrayLike, j: npt.ArrayLike) -> npt.NDArray[np.bool_]: ...
    def in_bounds(self, i: npt.ArrayLike, j: npt.ArrayLike) -> Any:
        """bool, shaped like the indices: (i, j) lies on the grid."""
        ci = np.asarray(i)
        cj = np.asarray(j)
        return (ci >= 0) & (ci < self.width) & (cj >= 0) & (cj < self.height)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in metres."""
        return (
            self.origin_x,
            self.origin_x + self.width * self.resolution,
            self.origin_y,
            self.origin_y + self.height * self.resolution,
        )
