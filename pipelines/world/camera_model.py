"""The robot's camera: one source for its pose on the robot, field of view and image size."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera mounted on the robot, looking forward and tilted down.

    Robot frame: x forward, y left, z up. Image: u to the right (columns), v down (rows), pixel
    centres at integer + 0.5.
    """

    height_m: float = 0.8
    tilt_deg: float = 45.0
    fov_deg: float = 90.0  # vertical and horizontal (square images)
    width: int = 224
    height: int = 224

    @property
    def focal_px(self) -> float:
        """Focal length in pixels for the vertical field of view."""
        return 0.5 * self.height / np.tan(np.radians(self.fov_deg) / 2.0)

    def pixel_rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Unit rays (N x 3, robot frame) through pixel coordinates u (column) and v (row)."""
        f = self.focal_px
        right = (np.asarray(u, float) - self.width / 2.0) / f
        down = (np.asarray(v, float) - self.height / 2.0) / f
        t = np.radians(self.tilt_deg)
        forward_axis = np.array([np.cos(t), 0.0, -np.sin(t)])
        down_axis = np.array([-np.sin(t), 0.0, -np.cos(t)])
        right_axis = np.array([0.0, -1.0, 0.0])
        rays = forward_axis + right[..., None] * right_axis + down[..., None] * down_axis
        return rays / np.linalg.norm(rays, axis=-1, keepdims=True)

    def pixel_to_floor(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Floor points (N x 2, robot frame) at pixels (u, v); NaN where a ray misses the floor."""
        rays = self.pixel_rays(u, v)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(rays[..., 2] < -1e-9, self.height_m / -rays[..., 2], np.nan)
        return rays[..., :2] * s[..., None]

    def floor_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """Pixels (N x 2: u, v) of floor points (N x 2, robot frame); NaN behind the camera."""
        p = np.column_stack(
            [xy[..., 0].ravel(), xy[..., 1].ravel(), np.full(xy[..., 0].size, -self.height_m)]
        )
        t = np.radians(self.tilt_deg)
        depth = p @ np.array([np.cos(t), 0.0, -np.sin(t)])
        down = p @ np.array([-np.sin(t), 0.0, -np.cos(t)])
        right = -p[:, 1]
        f = self.focal_px
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(depth > 1e-9, self.width / 2.0 + f * right / depth, np.nan)
            v = np.where(depth > 1e-9, self.height / 2.0 + f * down / depth, np.nan)
        return np.column_stack([u, v]).reshape(xy.shape[:-1] + (2,))

    def sees(self, xy: np.ndarray) -> np.ndarray:
        """True for floor points (robot frame) that fall inside the image."""
        uv = self.floor_to_pixel(xy)
        return (
            (uv[..., 0] >= 0)
            & (uv[..., 0] <= self.width)
            & (uv[..., 1] >= 0)
            & (uv[..., 1] <= self.height)
        )
