"""Planners ready to drive: the waypoint grid and spline tables built once per process."""

from __future__ import annotations

import functools

from pipelines.dynamics import DT, CarLimits
from pipelines.planning.expert import DEFAULT_COST_STRIDE, Expert
from pipelines.planning.splines import SplineLibrary
from pipelines.planning.waypoints import WaypointGrid
from pipelines.world.camera_model import CameraSpec


@functools.lru_cache(maxsize=4)
def planner_tables(camera: CameraSpec, limits: CarLimits, horizon_s: float):
    """The camera's waypoint grid and its spline library, shared by every planner of a process."""
    grid = WaypointGrid.image_plane(camera)
    n_steps = int(round(horizon_s / DT))
    return grid, SplineLibrary(grid.points, limits, horizon_s, n_steps, DEFAULT_COST_STRIDE, 0.02)


def waypoint_tracker(camera: CameraSpec, limits: CarLimits, horizon_s: float, cost=None) -> Expert:
    """The MPC expert for a cost; with none it only snaps waypoints to the grid and tracks them."""
    grid, library = planner_tables(camera, limits, horizon_s)
    return Expert(cost, limits=limits, grid=grid, horizon_s=horizon_s, dt=DT, library=library)


def replan_steps(period_s: float) -> int:
    """Simulation steps between replans."""
    return max(1, int(round(period_s / DT)))
