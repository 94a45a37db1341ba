"""Candidate waypoints (x, y, theta) in the robot frame, restricted to what the camera sees."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from pipelines.world.camera_model import CameraSpec

DEFAULT_CAMERA = CameraSpec()
HEADING_WEIGHT_M_PER_RAD = 0.5  # in `nearest`, 0.1 rad of heading error counts as 5 cm


@dataclass(frozen=True, eq=False)
class WaypointGrid:
    """A fixed set of robot-frame waypoints `points` (N x 3: x forward, y left, theta)."""

    points: np.ndarray
    name: str = "waypoints"

    def __post_init__(self):
        pts = np.ascontiguousarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
            raise ValueError(
                f"{self.name}: points must be a non-empty N x 3 array, got {pts.shape}"
            )
        pts.setflags(write=False)
        object.__setattr__(self, "points", pts)

    def __len__(self) -> int:
        return len(self.points)

    @classmethod
    def default(cls) -> WaypointGrid:
        """The paper's grid: 33 x 31 image positions x 21 headings (21,483), shared instance."""
        return _default_grid()

    @classmethod
    def image_plane(
        cls,
        camera: CameraSpec = DEFAULT_CAMERA,
        n_u: int = 33,
        n_v: int = 31,
        n_theta: int = 21,
        reach_m: float = 2.5,
        theta_range: tuple[float, float] = (-np.pi / 2, np.pi / 2),
    ) -> WaypointGrid:
        """A grid uniform in pixels over the image rows that see the floor up to reach_m ahead.

        Pixel positions are the centres of n_u x n_v equal bins spanning all columns and the rows
        from the one seeing reach_m straight ahead down to the bottom edge, then projected to the
        floor; each position takes every heading of linspace(theta_range, n_theta).
        """
        v_far = float(camera.floor_to_pixel(np.array([[reach_m, 0.0]]))[0, 1])
        if not np.isfinite(v_far) or v_far >= camera.height:
            raise ValueError(f"image_plane: the floor {reach_m} m ahead is not in the image")
        v_far = max(v_far, 0.0)
        us = (np.arange(n_u) + 0.5) * camera.width / n_u
        vs = v_far + (np.arange(n_v) + 0.5) * (camera.height - v_far) / n_v
        uu, vv = np.meshgrid(us, vs, indexing="ij")
        xy = camera.pixel_to_floor(uu.ravel(), vv.ravel())
        return cls._with_headings(xy, n_theta, theta_range, camera, "image-plane grid")

    @classmethod
    def box(
        cls,
        x_range: tuple[float, float] = (0.05, 2.5),
        y_range: tuple[float, float] = (-2.5, 2.5),
        n_x: int = 33,
        n_y: int = 31,
        n_theta: int = 21,
        theta_range: tuple[float, float] = (-np.pi / 2, np.pi / 2),
        camera: CameraSpec = DEFAULT_CAMERA,
    ) -> WaypointGrid:
        """A plain (x, y, theta) box grid, keeping the positions the camera sees."""
        xx, yy = np.meshgrid(np.linspace(*x_range, n_x), np.linspace(*y_range, n_y), indexing="ij")
        xy = np.column_stack([xx.ravel(), yy.ravel()])
        return cls._with_headings(xy, n_theta, theta_range, camera, "box grid")

    @classmethod
    def _with_headings(cls, xy, n_theta, theta_range, camera, name) -> WaypointGrid:
        xy = xy[np.all(np.isfinite(xy), axis=1) & (np.hypot(xy[:, 0], xy[:, 1]) > 1e-6)]
        xy = xy[camera.sees(xy)]
        thetas = np.linspace(*theta_range, n_theta)
        pts = np.column_stack([np.repeat(xy, len(thetas), axis=0), np.tile(thetas, len(xy))])
        return cls(pts, name)

    def nearest(
        self,
        waypoint,
        mask: np.ndarray | None = None,
        heading_weight: float = HEADING_WEIGHT_M_PER_RAD,
    ) -> np.ndarray:
        """The candidate (of those where mask is True) closest to waypoint (x, y, theta).

        Distance is sqrt(dx^2 + dy^2 + (heading_weight * wrapped dtheta)^2), heading_weight
        in m/rad.
        """
        w = np.asarray(waypoint, dtype=float)
        if w.shape != (3,):
            raise ValueError(f"nearest: waypoint must be (x, y, theta), got shape {w.shape}")
        idx = np.arange(len(self.points)) if mask is None else np.flatnonzero(mask)
        if len(idx) == 0:
            raise ValueError(f"{self.name}: no candidate is allowed by the mask")
        pts = self.points[idx]
        dth = (pts[:, 2] - w[2] + np.pi) % (2 * np.pi) - np.pi
        d2 = (pts[:, 0] - w[0]) ** 2 + (pts[:, 1] - w[1]) ** 2 + (heading_weight * dth) ** 2
        return pts[int(np.argmin(d2))].copy()


@lru_cache(maxsize=1)
def _default_grid() -> WaypointGrid:
    return WaypointGrid.image_plane()
