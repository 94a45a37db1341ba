"""The value maps' lattices over a building: the whole floor for TTC, a task's window for TTR."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipelines.config import ValuesConfig
from pipelines.errors import ReachnavError
from pipelines.reachability.grid import StateGrid
from pipelines.reachability.value_function import ValueFunction


class WindowError(ReachnavError, ValueError):
    """A value grid that cannot be laid over its building."""


@dataclass(frozen=True)
class GridSpec:
    """x, y spacing (m), the speed axis (v_lo, v_hi, v_cells), heading cells, TTR window margin."""

    xy_spacing: float = ValuesConfig.xy_spacing
    v_lo: float = ValuesConfig.v_lo
    v_hi: float = ValuesConfig.v_hi
    v_cells: int = ValuesConfig.v_cells
    phi_cells: int = ValuesConfig.phi_cells
    window_margin: float = ValuesConfig.window_margin

    @classmethod
    def of(cls, values, xy_spacing: float | None = None) -> GridSpec:
        """From the values section of a config (at another x, y spacing if given)."""
        return cls(
            values.xy_spacing if xy_spacing is None else xy_spacing,
            values.v_lo,
            values.v_hi,
            values.v_cells,
            values.phi_cells,
            values.window_margin,
        )


def state_grid(occ, spec: GridSpec, starts=None, goal=None) -> StateGrid:
    """The whole building; with starts and a goal, the box around the shortest paths from every
    start to the goal plus the margin, on the building's lattice (a reachable goal is never cut
    off)."""
    from pipelines.simulation.tasks import path_box

    x0, x1, y0, y1 = occ.extent
    h = spec.xy_spacing
    if goal is not None:
        boxes = np.array([path_box(occ, s, goal) for s in starts])
        m = spec.window_margin
        x0 += np.floor(max(0.0, boxes[:, 0].min() - m - x0) / h) * h
        y0 += np.floor(max(0.0, boxes[:, 2].min() - m - y0) / h) * h
        x1, y1 = min(x1, boxes[:, 1].max() + m), min(y1, boxes[:, 3].max() + m)
    nx, ny = int(np.floor((x1 - x0) / h + 1e-9)) + 1, int(np.floor((y1 - y0) / h + 1e-9)) + 1
    if nx < 4 or ny < 4:
        raise WindowError(
            f"{occ.name}: the value grid ({nx} x {ny}) is too small for the window; "
            "lower values.xy_spacing"
        )
    lo = [x0, y0, spec.v_lo, -np.pi]
    hi = [x0 + (nx - 1) * h, y0 + (ny - 1) * h, spec.v_hi, np.pi]
    return StateGrid(lo, hi, (nx, ny, spec.v_cells, spec.phi_cells))


def obstacle_field(occ, grid: StateGrid) -> tuple[np.ndarray, np.ndarray]:
    """Free (x, y) nodes of a grid (positive clearance) and their signed distance to the dilated
    obstacles.

    From the clearance, not from the map cell a node falls in: that cell lies to the node's upper
    right, which shifted every wall by half a cell toward -x, -y.
    """
    clearance = occ.distance_to_obstacles(np.stack(grid.xy_nodes(), axis=-1))
    return clearance > 0.0, clearance


def subsample(vf: ValueFunction, factor: int, grid: StateGrid) -> ValueFunction:
    """A value function on every factor-th x, y node (same origin, speed and heading axes)."""
    nx, ny = grid.shape[:2]
    values = np.ascontiguousarray(vf.values[::factor, ::factor][:nx, :ny])
    return ValueFunction(grid, values, vf.cap, {**vf.stats, "solved_shape": list(vf.values.shape)})
