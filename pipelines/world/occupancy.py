"""OccupancyMap: a 2D building grid with dilated obstacles, signed and geodesic distances."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import skfmm
from scipy import ndimage

from pipelines.dynamics import ROBOT_RADIUS
from pipelines.errors import ReachnavError

GEODESIC_CACHE = 8  # goals whose distance fields a map keeps (a worker visits many tasks)


class MapError(ReachnavError, ValueError):
    """A building that cannot be used: bad file, no free space, and the like."""


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """A building floor as a grid: `occupied[iy, ix]`, cell centres at
    origin + (ix + 0.5, iy + 0.5) * res.

    `unknown` cells (never observed) are not traversable. Obstacles are dilated by `robot_radius`,
    so the robot centre may go wherever `free` is True.
    """

    occupied: np.ndarray
    resolution: float
    origin: tuple[float, float] = (0.0, 0.0)
    robot_radius: float = ROBOT_RADIUS
    unknown: np.ndarray | None = None
    name: str = "building"
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.occupied.ndim != 2 or self.occupied.dtype != bool:
            raise MapError(
                f"{self.name}: occupancy must be a 2D boolean grid, "
                f"got {self.occupied.dtype} {self.occupied.shape}"
            )
        if not self.free.any():
            raise MapError(
                f"{self.name}: the map has no free space once obstacles are dilated "
                f"by {self.robot_radius} m"
            )

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape (rows = y, columns = x)."""
        return self.occupied.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the grid in metres."""
        ny, nx = self.shape
        x0, y0 = self.origin
        return x0, x0 + nx * self.resolution, y0, y0 + ny * self.resolution

    @cached_property
    def blocked(self) -> np.ndarray:
        """Cells the robot body may not overlap: obstacles and unknown space (undilated)."""
        return self.occupied if self.unknown is None else self.occupied | self.unknown

    @cached_property
    def clearance(self) -> np.ndarray:
        """Signed distance (m) from each cell centre to the nearest blocked cell's face;
        negative inside.

        Beyond the grid counts as blocked, so an open map edge is a wall.
        """
        blocked = np.pad(self.blocked, 1, constant_values=True)
        half = 0.5 * self.resolution
        outside = ndimage.distance_transform_edt(~blocked) * self.resolution - half
        inside = ndimage.distance_transform_edt(blocked) * self.resolution - half
        return np.where(blocked, -inside, outside)[1:-1, 1:-1].astype(np.float64)

    @cached_property
    def signed_distance(self) -> np.ndarray:
        """Signed distance (m) to the dilated obstacles: positive where the robot centre is free."""
        return self.clearance - self.robot_radius

    @cached_property
    def free(self) -> np.ndarray:
        """True where the robot centre may be."""
        return self.signed_distance > 0.0

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """x coordinates of the columns and y coordinates of the rows."""
        ny, nx = self.shape
        x0, y0 = self.origin
        return x0 + (np.arange(nx) + 0.5) * self.resolution, y0 + (
            np.arange(ny) + 0.5
        ) * self.resolution

    def to_cell(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integer (iy, ix) of the cells holding points (N x 2); may lie outside the grid."""
        xy = np.asarray(xy, float)
        ix = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        iy = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return iy, ix

    def inside(self, xy: np.ndarray) -> np.ndarray:
        """True for points within the grid."""
        iy, ix = self.to_cell(xy)
        return (iy >= 0) & (iy < self.shape[0]) & (ix >= 0) & (ix < self.shape[1])

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """True for points whose cell is free (points outside the grid are not)."""
        iy, ix = self.to_cell(xy)
        ok = self.inside(xy)
        out = np.zeros(ok.shape, bool)
        out[ok] = self.free[iy[ok], ix[ok]]
        return out

    def sample(self, grid: np.ndarray, xy: np.ndarray, outside: float) -> np.ndarray:
        """Bilinear interpolation of a cell-centred grid at points (N x 2); `outside` beyond it."""
        xy = np.asarray(xy, float)
        fx = (xy[..., 0] - self.origin[0]) / self.resolution - 0.5
        fy = (xy[..., 1] - self.origin[1]) / self.resolution - 0.5
        values = ndimage.map_coordinates(grid, [fy.ravel(), fx.ravel()], order=1, mode="nearest")
        values = values.reshape(fx.shape)
        return np.where(self.inside(xy), values, outside)

    def distance_to_obstacles(self, xy: np.ndarray) -> np.ndarray:
        """Signed distance (m) from points to the dilated obstacles (negative in collision)."""
        return self.sample(self.signed_distance, xy, outside=-self.robot_radius)

    def geodesic_distance(self, goal_xy) -> np.ndarray:
        """Shortest-path distance (m) through free space from every cell to the goal;
        inf if cut off.

        Solved by fast marching (scikit-fmm) on the cell grid, with the dilated obstacles masked.
        """
        key = (round(float(goal_xy[0]), 6), round(float(goal_xy[1]), 6))
        cache = self._cache
        if key in cache:
            cache[key] = cache.pop(key)  # most recently used last
        else:
            cache[key] = self._fast_march(goal_xy)
            while len(cache) > GEODESIC_CACHE:
                cache.pop(next(iter(cache)))
        return cache[key]

    def _fast_march(self, goal_xy) -> np.ndarray:
        xs, ys = self.cell_centers()
        gx, gy = float(goal_xy[0]), float(goal_xy[1])
        phi = np.hypot(xs[None, :] - gx, ys[:, None] - gy) - 0.75 * self.resolution
        if not (phi < 0).any() or not self.is_free(np.array([gx, gy])):
            raise MapError(f"{self.name}: goal ({gx:.2f}, {gy:.2f}) is not in free space")
        phi = np.ma.MaskedArray(phi, mask=~self.free)
        dist = skfmm.distance(phi, dx=self.resolution)
        out = np.where(np.ma.getmaskarray(dist), np.inf, np.ma.filled(dist, np.inf))
        out = np.maximum(out + 0.75 * self.resolution, 0.0)
        out[np.hypot(xs[None, :] - gx, ys[:, None] - gy) <= 0.75 * self.resolution] = 0.0
        out[~self.free] = np.inf
        return out

    def geodesic_at(self, goal_xy, xy: np.ndarray) -> np.ndarray:
        """Geodesic distance to the goal from points (nearest cell); inf in obstacles or outside."""
        dist = self.geodesic_distance(goal_xy)
        iy, ix = self.to_cell(xy)
        ok = self.inside(xy)
        out = np.full(ok.shape, np.inf)
        out[ok] = dist[iy[ok], ix[ok]]
        return out
