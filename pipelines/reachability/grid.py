"""StateGrid: the node grid over (x, y, v, phi) on which the value functions live."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, init=False)
class StateGrid:
    """Nodes over (x, y, v, phi): x, y, v include both end points; phi has shape[3] periodic cells.

    The phi axis starts at lo[3] (normally -pi) and spans exactly 2 pi, its end excluded.
    """

    lo: tuple[float, float, float, float]
    hi: tuple[float, float, float, float]
    shape: tuple[int, int, int, int]

    def __init__(self, lo, hi, shape):
        lo = tuple(float(a) for a in lo)
        hi = tuple(float(a) for a in hi)
        shape = tuple(int(n) for n in shape)
        if len(lo) != 4 or len(hi) != 4 or len(shape) != 4:
            raise ValueError(
                "StateGrid: lo, hi and shape need 4 entries (x, y, v, phi), "
                f"got {lo}, {hi}, {shape}"
            )
        if min(shape[:2]) < 2 or shape[2] < 3 or shape[3] < 3:
            raise ValueError(
                f"StateGrid: need >= 2 x and y nodes, >= 3 v nodes and >= 3 phi cells, got {shape}"
            )
        if any(b <= a for a, b in zip(lo[:3], hi[:3])):
            raise ValueError(
                f"StateGrid: hi must exceed lo on x, y, v; got lo={lo[:3]}, hi={hi[:3]}"
            )
        if abs(hi[3] - lo[3] - 2 * np.pi) > 1e-6:
            raise ValueError(
                f"StateGrid: the phi axis must span 2 pi (lo=-pi, hi=pi), got [{lo[3]}, {hi[3]})"
            )
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "shape", shape)

    @classmethod
    def window(
        cls, x_range, y_range, resolution, v_range=(-0.1, 0.7), n_v=9, n_phi=30
    ) -> StateGrid:
        """Grid covering a box at about `resolution` metres (nodes on both box edges)."""
        nx = max(round((x_range[1] - x_range[0]) / resolution) + 1, 2)
        ny = max(round((y_range[1] - y_range[0]) / resolution) + 1, 2)
        return cls(
            (x_range[0], y_range[0], v_range[0], -np.pi),
            (x_range[1], y_range[1], v_range[1], np.pi),
            (nx, ny, n_v, n_phi),
        )

    @property
    def spacing(self) -> np.ndarray:
        """Node spacing (4,): x, y, v between end points; phi = 2 pi / cells."""
        n = np.array(self.shape, float)
        span = np.array(self.hi) - np.array(self.lo)
        return np.array(
            [span[0] / (n[0] - 1), span[1] / (n[1] - 1), span[2] / (n[2] - 1), span[3] / n[3]]
        )

    @property
    def lo_array(self) -> np.ndarray:
        """Lower corner (4,) as float64."""
        return np.array(self.lo, float)

    @property
    def axes(self) -> list[np.ndarray]:
        """Node coordinates along each axis."""
        return [self.lo[d] + self.spacing[d] * np.arange(self.shape[d]) for d in range(4)]

    @property
    def n_nodes(self) -> int:
        """Total number of nodes."""
        return int(np.prod(self.shape))

    def xy_nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """(X, Y) node coordinates, each (nx, ny), indexed [ix, iy]."""
        xs, ys = self.axes[:2]
        return np.meshgrid(xs, ys, indexing="ij")

    def contains_xy(self, xy) -> bool:
        """True if the point lies within the x, y extent."""
        return self.lo[0] <= xy[0] <= self.hi[0] and self.lo[1] <= xy[1] <= self.hi[1]
