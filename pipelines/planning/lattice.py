"""The union lattice of two value maps' x, y nodes, where their sum is one multilinear table.

On each cell of the union of two grids' node lines both maps' multilinear interpolants are
multilinear (the cell lies within one cell of each grid), so their weighted sum, tabulated at
the union's nodes, is interpolated exactly by one quadrilinear lookup. ReachabilityCost reads
TTR + alpha (TTC_max - TTC) from such a table: one lookup a state instead of two, whatever the
grids' offsets and spacings (their v and phi axes equal). The union's nodes need not be evenly
spaced; a lookup finds a point's union cell from its cells in both grids (union_cell), no search.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

MERGE_CELLS = 1e-6  # nodes of the two grids closer than this (in the first's cells) are one
TABLE_BUDGET_BYTES = 256 << 20  # above it, ReachabilityCost looks both maps up instead


class UnionAxis(NamedTuple):
    """One axis of the union lattice, in units of the first grid's cells along it.

    nodes (n,), inverse (n,): node positions and 1 / width of the cell above each (0 at the end);
    cells (m, 3): per first-grid cell a, the union index offset (added to the second grid's
    cell index) and the first and last union cells inside a; ratio, shift map a position u to
    the second grid's fractional node index u * ratio + shift; even: 1 / the nodes' spacing
    when it is even (aligned grids, or one's spacing a whole fraction of the other's), else 0;
    first, last: the end nodes (scalars, so a kernel's loop need not reload them).
    """

    nodes: np.ndarray
    inverse: np.ndarray
    cells: np.ndarray
    ratio: float
    shift: float
    even: float
    first: float
    last: float


def union_axis(lo_a, step_a, n_a, lo_b, step_b, n_b) -> UnionAxis | None:
    """The union of two axes' nodes over their overlap, or None where they overlap in no cell."""
    b_nodes = (lo_b + np.arange(n_b) * step_b - lo_a) / step_a
    first, last = max(0.0, b_nodes[0]), min(n_a - 1.0, b_nodes[-1])
    if last - first < MERGE_CELLS:
        return None
    nodes = np.sort(np.concatenate([np.arange(n_a, dtype=np.float64), b_nodes]))
    nodes = nodes[(nodes >= first - MERGE_CELLS) & (nodes <= last + MERGE_CELLS)]
    nodes = nodes[np.append(True, np.diff(nodes) > MERGE_CELLS)]
    ratio, shift = step_a / step_b, (lo_a - lo_b) / step_b
    a = np.arange(n_a - 1)
    up_to_a = np.searchsorted(nodes, a + MERGE_CELLS, "right")  # union nodes at or below a
    top = len(nodes) - 2
    cells = np.column_stack(
        [
            up_to_a - 1 - np.floor(a * ratio + shift + MERGE_CELLS).astype(np.int64),
            np.clip(up_to_a - 1, 0, top),
            np.clip(np.searchsorted(nodes, a + 1 - MERGE_CELLS, "left") - 1, 0, top),
        ]
    )
    widths = np.diff(nodes)
    even = 1.0 / widths[0] if np.allclose(widths, widths[0], rtol=0, atol=MERGE_CELLS) else 0.0
    inverse = np.append(1.0 / widths, 0.0)
    cells = np.ascontiguousarray(cells, np.int64)
    return UnionAxis(nodes, inverse, cells, ratio, shift, even, nodes[0], nodes[-1])


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def union_cell(axis, u):
    """A position u's cell on a UnionAxis and its fraction, from u's cells in both grids."""
    nodes, inverse, cells, ratio, shift, even, first, _ = axis
    if even > 0.0:  # the same for every point of a lookup: predicted
        f = (u - first) * even
        k = min(int(max(f, 0.0)), nodes.size - 2)
        return k, min(max(f - k, 0.0), 1.0)
    a = np.uint64(min(max(int(u), 0), cells.shape[0] - 1))  # unsigned: no wraparound checks
    j = int(np.floor(u * ratio + shift))
    k = min(max(cells[a, 0] + j, cells[a, 1]), cells[a, 2])
    uk = np.uint64(k)
    return k, min(max((u - nodes[uk]) * inverse[uk], 0.0), 1.0)


def _at_nodes(values: np.ndarray, axes) -> np.ndarray:
    """Linear interpolation of a table's x, y at positions (in its own cells); a view where
    the positions are a run of its nodes."""
    out = values
    for axis, u in enumerate(axes):
        whole = np.round(u).astype(int)
        if np.allclose(u, whole, rtol=0, atol=1e-9) and np.all(np.diff(whole) == 1):
            out = out[(slice(None),) * axis + (slice(whole[0], whole[-1] + 1),)]
            continue
        i = np.clip(np.floor(u + MERGE_CELLS).astype(int), 0, values.shape[axis] - 2)
        along = [1] * values.ndim
        along[axis] = -1
        w = np.clip(u - i, 0.0, 1.0).reshape(along)
        out = np.take(out, i, axis) * (1 - w) + np.take(out, i + 1, axis) * w
    return out


def summed_table(a, b, weight_a: float, weight_b: float, offset: float):
    """offset + weight_a A + weight_b B at the union lattice's nodes with the first phi column
    repeated after the last (float64, so a lookup converts no values), and its two UnionAxis,
    for maps (values, lo, spacing) with equal v and phi axes; None when the axes differ, the
    grids do not overlap or the table would pass TABLE_BUDGET_BYTES."""
    (va, lo_a, st_a), (vb, lo_b, st_b) = a, b
    if not (
        va.shape[2:] == vb.shape[2:]
        and np.allclose(st_a[2:], st_b[2:], rtol=0, atol=1e-9)
        and np.allclose(lo_a[2:], lo_b[2:], atol=1e-9)
    ):
        return None
    axes = [
        union_axis(lo_a[i], st_a[i], va.shape[i], lo_b[i], st_b[i], vb.shape[i]) for i in (0, 1)
    ]
    if None in axes:
        return None
    shape = (len(axes[0].nodes), len(axes[1].nodes), va.shape[2], va.shape[3] + 1)
    if np.prod(shape) * 8 > TABLE_BUDGET_BYTES:
        return None
    table = np.empty(shape)
    body = table[..., :-1]
    np.multiply(_at_nodes(va, [ax.nodes for ax in axes]), weight_a, out=body, dtype=np.float64)
    in_b = [ax.nodes * ax.ratio + ax.shift for ax in axes]  # the same nodes in b's cells
    body += np.multiply(_at_nodes(vb, in_b), weight_b, dtype=np.float64)
    body += offset
    table[..., -1] = table[..., 0]
    return table, axes[0], axes[1]
