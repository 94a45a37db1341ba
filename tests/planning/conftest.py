"""Planner test fixtures: hand-built value maps (anything with .values, .grid.lo/.spacing)."""

from types import SimpleNamespace

import numpy as np
import pytest

N_PHI = 30


def value_map(fn, nx, ny, res=0.1, x0=0.0, y0=0.0, nv=9, v0=-0.1, dv=0.1):
    """A ValueFunction-like object with values fn(x, y, v, phi) at the nodes [ix, iy, iv, iphi]."""
    lo = np.array([x0, y0, v0, -np.pi])
    spacing = np.array([res, res, dv, 2 * np.pi / N_PHI])
    axes = [lo[i] + np.arange(n) * spacing[i] for i, n in enumerate((nx, ny, nv, N_PHI))]
    grids = np.meshgrid(*axes, indexing="ij")
    values = np.broadcast_to(fn(*grids), (nx, ny, nv, N_PHI)).astype(np.float32)
    return SimpleNamespace(
        values=values, grid=SimpleNamespace(lo=lo, spacing=spacing, shape=values.shape)
    )


def box_distance(x, y, box):
    """Euclidean distance from points to an axis-aligned box (x0, x1, y0, y1); 0 inside."""
    dx = np.maximum(np.maximum(box[0] - x, x - box[1]), 0.0)
    dy = np.maximum(np.maximum(box[2] - y, y - box[3]), 0.0)
    return np.hypot(dx, dy)


@pytest.fixture
def make_value_map():
    """value_map(fn, nx, ny, res=0.1, x0=0, y0=0): values fn(x, y, v, phi) at the grid nodes."""
    return value_map


@pytest.fixture
def distance_to_box():
    """box_distance(x, y, (x0, x1, y0, y1))."""
    return box_distance
