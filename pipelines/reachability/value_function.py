"""ValueFunction: a solved time map on a StateGrid with quadrilinear lookup."""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from pipelines.config import ValuesConfig
from pipelines.interpolation import quadrilinear
from pipelines.reachability.grid import StateGrid


@numba.njit(cache=True, parallel=True)
def _lookup(values, lo, step, states, cap):
    """Quadrilinear values at states (N x 4: x, y, v, phi)."""
    out = np.empty(states.shape[0])
    for i in numba.prange(states.shape[0]):
        s = states[i]
        out[i] = quadrilinear(values, lo, step, s[0], s[1], s[2], s[3], cap)
    return out


@dataclass(frozen=True, eq=False)
class ValueFunction:
    """Times (s) at the grid nodes, `values[ix, iy, iv, iphi]` float32, `cap` where unreachable."""

    grid: StateGrid
    values: np.ndarray
    cap: float = ValuesConfig.cap
    stats: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.values.shape != self.grid.shape:
            raise ValueError(
                f"ValueFunction: values shape {self.values.shape} != grid shape {self.grid.shape}"
            )

    def interpolate(self, states) -> np.ndarray:
        """Values at states (N x 4 in order x, y, v, phi); periodic phi; cap outside the grid."""
        states = np.ascontiguousarray(np.atleast_2d(np.asarray(states, np.float64)))
        if states.shape[-1] != 4:
            raise ValueError(
                "ValueFunction.interpolate: states must be N x 4 (x, y, v, phi), "
                f"got {states.shape}"
            )
        return _lookup(self.values, self.grid.lo_array, self.grid.spacing, states, float(self.cap))
