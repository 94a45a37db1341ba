"""numba lookups shared by the value maps, the planner's costs and the map distances."""

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _axis(q, lo, step, n):
    """Cell index and fraction of coordinate q on an axis of n nodes; index -1 when outside."""
    f = (q - lo) / step
    if f < -1e-9 or f > n - 1 + 1e-9:
        return -1, 0.0
    i = min(max(int(np.floor(f)), 0), n - 2)
    return i, min(max(f - i, 0.0), 1.0)


@numba.njit(cache=True)
def quadrilinear(values, lo, step, x, y, v, phi, cap):
    """Value at (x, y, v, phi) on a node grid values[ix, iy, iv, iphi]; periodic phi; cap outside.

    lo and step are length-4 arrays; the phi axis has n cells of step 2 pi / n starting at lo[3].
    """
    nx, ny, nv, nphi = values.shape
    ix, fx = _axis(x, lo[0], step[0], nx)
    iy, fy = _axis(y, lo[1], step[1], ny)
    iv, fv = _axis(v, lo[2], step[2], nv)
    if ix < 0 or iy < 0 or iv < 0:
        return cap
    fp = (phi - lo[3]) / step[3]
    fp0 = np.floor(fp)
    ff = fp - fp0
    ip0 = int(fp0) % nphi
    ip1 = (ip0 + 1) % nphi
    acc = 0.0
    for dx in range(2):
        wx = fx if dx else 1.0 - fx
        for dy in range(2):
            wy = fy if dy else 1.0 - fy
            for dv in range(2):
                w = wx * wy * (fv if dv else 1.0 - fv)
                row = values[ix + dx, iy + dy, iv + dv]
                acc += w * ((1.0 - ff) * row[ip0] + ff * row[ip1])
    return acc


@numba.njit(cache=True)
def bilinear(grid, x0, y0, res, x, y, outside):
    """Value of a cell-centred map grid[iy, ix] (origin x0, y0, cell size res) at (x, y)."""
    ny, nx = grid.shape
    fx = (x - x0) / res - 0.5
    fy = (y - y0) / res - 0.5
    if fx < -0.5 or fy < -0.5 or fx > nx - 0.5 or fy > ny - 0.5:
        return outside
    ix = min(max(int(np.floor(fx)), 0), nx - 2)
    iy = min(max(int(np.floor(fy)), 0), ny - 2)
    tx = min(max(fx - ix, 0.0), 1.0)
    ty = min(max(fy - iy, 0.0), 1.0)
    return (1 - ty) * ((1 - tx) * grid[iy, ix] + tx * grid[iy, ix + 1]) + ty * (
        (1 - tx) * grid[iy + 1, ix] + tx * grid[iy + 1, ix + 1]
    )
