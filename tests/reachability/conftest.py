"""Small synthetic grids shared by the reachability tests."""

import numpy as np
import pytest

from pipelines.dynamics import Disturbance
from pipelines.reachability import StateGrid, solve_ttr

GOAL = (0.8, 1.5)
RADIUS = 0.3


@pytest.fixture(scope="session")
def open_grid():
    """5 m x 3 m open box at 0.1 m, speeds [0, 0.6] in 7 nodes, 24 headings."""
    return StateGrid((0.0, 0.0, 0.0, -np.pi), (5.0, 3.0, 0.6, np.pi), (51, 31, 7, 24))


@pytest.fixture(scope="session")
def open_ttr(open_grid):
    """TTR to a disc at GOAL, with the default disturbance and with none."""
    free = np.ones(open_grid.shape[:2], bool)
    return {
        name: solve_ttr(open_grid, free, GOAL, RADIUS, disturbance=dist)
        for name, dist in (("dist", Disturbance()), ("none", Disturbance.none()))
    }
