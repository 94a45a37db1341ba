"""numba kernels: one semi-Lagrangian Gauss-Seidel update per node and the quadrant sweeps.

Each node's value is tau + V(foot of a short characteristic) (tau moves the foot at most one cell
per axis), with the foot interpolated over the free corners of its cell only (obstacle nodes never
enter a stencil) and bang-bang controls (the heading disturbance only takes turn authority away,
so the net turn rate is at most w_max - d_phi).

The xy disturbance moves each control's foot by r = tau d_xy its own worst way: toward the
nearest wall in the wall checks (clearance is 1-Lipschitz, so that takes r off the clearance),
away from the goal (its disc shrinks by r), and along the steepest rise (TTR) or fall (TTC) of
the interpolated value, exact for its linear part, with the neighbour cell's slope where the
disc crosses a cell edge. Where the robot cannot keep off the wall (_doomed: it cannot brake,
or is pushed in before it can turn away), TTC's interpolation and slopes see the wall through
ghost values that reach zero at the sub-cell wall, so it is pushed into it; TTR's wall band
(nodes whose own step is blocked, at the cap) is left out of its neighbours' interpolation,
where it would spread a band thinner than a cell over the whole cell. Each candidate is solved
for the node's own value (its weight in the interpolation and in the slopes), which makes slow
states converge in one pass and lets a robot at rest be pushed.

TTR also offers lattice steps that land exactly on v and phi nodes (straight on, exact arcs of one
phi slice, one v node up or down while turning one slice): only x, y are interpolated along
them, and interpolating in v and phi is what made TTR read high at speed (+7% against
hj_reachability on the door room without them, under 2% with them).
"""

import numba
import numpy as np

# par layout (float64 array)
V_MAX, W_MAX, A_MAX, D_XY, D_PHI, CAP, GOAL_X, GOAL_Y, GOAL_R, MODE, REACH, DOWN = range(12)
N_PAR = 12
# step-table columns per v node: tau, speed, first v node of the slab, then per a (3): slab row and
# fraction, then per net heading rate (3): slab column and fraction, then the taus of the lattice
# steps (inf where there is none): long straight, arc, speed up or slow down while turning; then
# 1 where the row is not swept (solvers.idle_rows)
T_TAU, T_VEL, T_BV, T_KA, T_FA, T_MW, T_FW, T_LONG, T_ARC, T_MIX_UP, T_MIX_DOWN, T_IDLE, N_TAB = (
    0,
    1,
    2,
    3,
    6,
    9,
    12,
    15,
    16,
    17,
    18,
    19,
    20,
)
# heading-table columns per phi slice: cos, sin, then for the arc and for the turn-and-speed step,
# per turn (right, left) and time (tau / 2, tau), the displacement per unit speed (x, y) and per
# unit acceleration (x, y)
H_COS, H_SIN, H_ARC, H_MIX, N_HEAD = 0, 1, 2, 18, 34
# lattice steps per node (see _lattice_geometry); changing speed straight on is left to the short
# step: as a lattice step it barely moves at low speed, and the pairs of slow states it links
# made convergence creep
N_LATTICE = 7
TTR, TTC = 0.0, 1.0
# step layout (float64 array): the grid spacing along x, y, v, phi, then 1 / spacing along x, y
# (a multiplication where the kernels map positions to cells: divisions held up each update)
INV_X, INV_Y = 4, 5
AT_CAP = -2.0  # _fill_slab's answer when every corner it read is at the cap
WALL_ZONE_CELLS = 3.0  # nodes nearer a wall or the grid edge (cells) check their short step
ERRORS = "numpy"  # divisions without zero checks (every divisor is checked or positive): 4% faster
# No reference counting in the kernels below the parallel drivers (they allocate nothing): numba
# otherwise counts references to the array arguments at branches and calls of each node update,
# atomics on counters both threads share; without them the solves took 0.5x to 1.0x the time
# (most on a contended machine), the same values bit for bit
KERNEL = dict(cache=True, error_model=ERRORS, _nrt=False)
# A node update is one function, every helper it calls inlined (inline="always"): a call passes
# each array as a dozen scalars, and kernels loaded from numba's cache ran 1.2x to 1.65x slower
# than freshly compiled ones while a few helpers (clearance_at, goal_hit_fraction, the wall
# checks) were still calls; the same values bit for bit. The sweep compiles in about 75 s (once
# per source version, kernel_cache.py)


def steps(spacing) -> np.ndarray:
    """The kernels' step array for a grid of this spacing (see INV_X)."""
    spacing = np.asarray(spacing, np.float64)
    return np.concatenate([spacing, 1.0 / spacing[:2]])


@numba.njit(inline="always", **KERNEL)
def _cell(q, lo, inv_h, n):
    """Cell index (clamped to the grid) and fraction of coordinate q on an axis of n nodes,
    1 / inv_h apart."""
    f = (q - lo) * inv_h
    j = min(max(int(np.floor(f)), 0), n - 2)
    return j, min(max(f - j, 0.0), 1.0)


@numba.njit(inline="always", **KERNEL)
def _norm(a, b):
    """Length of (a, b)."""
    return np.sqrt(a * a + b * b)


@numba.njit(inline="always", **KERNEL)
def clearance_at(clear, lo, step, px, py):
    """Bilinear clearance at (px, py), also bounded by the distance to the grid edge (a wall)."""
    nx, ny = clear.shape
    jx, tx = _cell(px, lo[0], step[INV_X], nx)
    jy, ty = _cell(py, lo[1], step[INV_Y], ny)
    c = (1.0 - tx) * ((1.0 - ty) * clear[jx, jy] + ty * clear[jx, jy + 1]) + tx * (
        (1.0 - ty) * clear[jx + 1, jy] + ty * clear[jx + 1, jy + 1]
    )
    box = min(
        px - lo[0], lo[0] + (nx - 1) * step[0] - px, py - lo[1], lo[1] + (ny - 1) * step[1] - py
    )
    return min(c, box)


@numba.njit(inline="always", **KERNEL)
def _clearance_gradient(clear, ix, iy, step):
    """Central-difference gradient of the clearance field at a node."""
    nx, ny = clear.shape
    a, b = min(ix + 1, nx - 1), max(ix - 1, 0)
    c, d = min(iy + 1, ny - 1), max(iy - 1, 0)
    gx = (clear[a, iy] - clear[b, iy]) / max((a - b) * step[0], 1e-12)
    gy = (clear[ix, c] - clear[ix, d]) / max((c - d) * step[1], 1e-12)
    return gx, gy


@numba.njit(inline="always", **KERNEL)
def goal_hit_fraction(x, y, px, py, gx, gy, r):
    """Smallest t in [0, 1] where segment (x, y) -> (px, py) meets the goal disc; -1 if never."""
    dx, dy, ox, oy = px - x, py - y, x - gx, y - gy
    c = ox * ox + oy * oy - r * r
    if c <= 0.0:
        return 0.0
    a = dx * dx + dy * dy
    b = 2.0 * (ox * dx + oy * dy)
    disc = b * b - 4.0 * a * c
    if a <= 0.0 or disc < 0.0:
        return -1.0
    t = (-b - np.sqrt(disc)) / (2.0 * a)
    return t if 0.0 <= t <= 1.0 else -1.0


@numba.njit(inline="always", **KERNEL)
def _ghost_source(free, jx, jy, cx, cy, tx, ty):
    """Cell corner (dx, dy) standing in for obstacle corner (cx, cy): a free edge neighbour, the
    one nearer the foot (tx, ty) first, so a foot on a cell edge reads that edge's corners only."""
    x_first = abs(tx - cx) >= abs(ty - cy)
    for i in range(2):
        if (i == 0) == x_first:
            if free[jx + 1 - cx, jy + cy]:
                return 1 - cx, cy
        elif free[jx + cx, jy + 1 - cy]:
            return cx, 1 - cy
    return 1 - cx, 1 - cy


@numba.njit(inline="always", **KERNEL)
def _corner_weights(free, clear, jx, jy, tx, ty, ghosts, weights):
    """Bilinear weights on the foot cell's free corners (dx + 2 dy) and their slopes in tx, ty
    (weights[4 + c], weights[8 + c]); False if no corner is free.

    Obstacle corners are dropped (weights renormalised over free ones), except with `ghosts` (a
    TTC step that cannot keep off the wall): there an obstacle corner takes the ghost value
    V_free * c_obstacle / c_free, linear through zero at the sub-cell wall.
    """
    total, total_x, total_y = 0.0, 0.0, 0.0
    for c in range(4):
        cx, cy = c % 2, c // 2
        wx, wy = (tx if cx else 1.0 - tx), (ty if cy else 1.0 - ty)
        on = free[jx + cx, jy + cy]
        weights[c] = wx * wy if on else 0.0
        weights[4 + c] = (2 * cx - 1) * wy if on else 0.0
        weights[8 + c] = (2 * cy - 1) * wx if on else 0.0
        total += weights[c]
        total_x += weights[4 + c]
        total_y += weights[8 + c]
    if total < 1e-9:
        return False
    if not ghosts:
        if total == 1.0 and total_x == 0.0 and total_y == 0.0:
            return True  # every corner free: the renormalisation below would leave them as is
        for c in range(4):
            w = weights[c] / total
            weights[4 + c] = (weights[4 + c] - w * total_x) / total
            weights[8 + c] = (weights[8 + c] - w * total_y) / total
            weights[c] = w
        return True
    for c in range(4):
        cx, cy = c % 2, c // 2
        if free[jx + cx, jy + cy]:
            continue
        wx, wy = (tx if cx else 1.0 - tx), (ty if cy else 1.0 - ty)
        sx, sy = _ghost_source(free, jx, jy, cx, cy, tx, ty)
        c_free = max(clear[jx + sx, jy + sy], 1e-6)
        ratio = max(min(clear[jx + cx, jy + cy], 0.0) / c_free, -3.0)
        s = sx + 2 * sy
        weights[s] += wx * wy * ratio
        weights[4 + s] += (2 * cx - 1) * wy * ratio
        weights[8 + s] += (2 * cy - 1) * wx * ratio
    return True


@numba.njit(inline="always", **KERNEL)
def _side(j, t, rho, n):
    """The neighbour cell along an axis that a disc of radius rho (cells) around fraction t of
    cell j crosses into: -1 below, +1 above, 0 neither.

    A disc that only touches the edge does not count: straight steps along an axis end exactly
    there (tau (v + d_xy) is one cell), and rounding must not pick a side.
    """
    rho -= 1e-9
    return -1 if t < rho and j >= 1 else (1 if t > 1.0 - rho and j + 2 < n else 0)


@numba.njit(inline="always", **KERNEL)
def _slope(values, w, jx, jy, kv, jp):
    """Slope of the interpolation with weights' slopes w[0:4] over cell (jx, jy)'s corners."""
    return (
        w[0] * values[jx, jy, kv, jp]
        + w[1] * values[jx + 1, jy, kv, jp]
        + w[2] * values[jx, jy + 1, kv, jp]
        + w[3] * values[jx + 1, jy + 1, kv, jp]
    )


@numba.njit(inline="always", **KERNEL)
def _in_band(values, band, weights, jx, jy, kv, jp, cap):
    """True if a free corner of the foot cell in slab entry kv, jp is a blocked node at the cap."""
    for c in range(4):
        a, b = jx + c % 2, jy + c // 2
        if weights[c] > 0.0 and values[a, b, kv, jp] >= cap and band[a, b, kv, jp]:
            return True
    return False


@numba.njit(inline="always", **KERNEL)
def _reached_entry(values, band, weights, jx, jy, kv, jp, cap, own, step, slab, e):
    """TTR's slab entry e without its blocked corners at the cap (renormalised), and its slopes;
    returns the node's own weight in it (own: its corner, -1 if none), 0 if it is dropped.

    A node whose own short step leaves free space (heading into a wall) is often at the cap in a
    band thinner than a cell; interpolating that cap across the cell would spread the band
    (the wall is already in each step's own check). With no corner left, the entry is the cap.
    """
    total, sx_total, sy_total, val, sx, sy = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for c in range(4):
        a, b = jx + c % 2, jy + c // 2
        v = values[a, b, kv, jp]
        if weights[c] > 0.0 and not (band[a, b, kv, jp] and v >= cap):
            total += weights[c]
            sx_total += weights[4 + c]
            sy_total += weights[8 + c]
            val += weights[c] * v
            sx += weights[4 + c] * v
            sy += weights[8 + c] * v
    if total <= 1e-12:
        slab[e], slab[9 + e], slab[18 + e], slab[27 + e], slab[36 + e] = cap, 0.0, 0.0, 0.0, 0.0
        slab[45], slab[46], slab[47], slab[48] = 0.0, 0.0, 0.0, 0.0
        return 0.0
    val /= total
    gx, gy = (sx - val * sx_total) / (total * step[0]), (sy - val * sy_total) / (total * step[1])
    slab[e], slab[9 + e], slab[18 + e], slab[27 + e], slab[36 + e] = val, gx, gx, gy, gy
    a, b = jx + own % 2, jy + own // 2
    if own < 0 or (band[a, b, kv, jp] and values[a, b, kv, jp] >= cap):
        slab[45], slab[46], slab[47], slab[48] = 0.0, 0.0, 0.0, 0.0
        return 0.0
    w = weights[own] / total
    ox = (weights[4 + own] - w * sx_total) / (total * step[0])
    oy = (weights[8 + own] - w * sy_total) / (total * step[1])
    slab[45], slab[46], slab[47], slab[48] = ox, ox, oy, oy
    return w


@numba.njit(inline="always", **KERNEL)
def _fill_slab(
    values,
    band,
    free,
    clear,
    lo,
    step,
    ix,
    iy,
    px,
    py,
    r,
    bv,
    iv,
    ip,
    doomed,
    ttc,
    cap,
    slab,
    weights,
):
    """xy interpolation at the foot for v nodes bv..bv+2, phi cells ip-1..ip+1, and its slopes
    (m^-1) for motion toward +x, -x, +y, -y (slab[9 * (1 + d)], d = 0..3).

    The slopes are the foot cell's, except toward a neighbour cell that the disturbance disc of
    radius r reaches: there the neighbour's at their shared edge (the interpolant bends at cell
    edges; the worst case may lie on either side, and a foot on an edge has both). The node
    itself is always a corner of the foot's cell; its own term is left out of the value (so the
    update can solve for itself, its weight returned), not out of the slopes; -1 when no corner
    is free. Also returned: whether a slope was taken from a neighbour cell (else the slopes
    toward -x and -y are those toward +x and +y).
    """
    nx, ny, _, nphi = values.shape
    jx, tx = _cell(px, lo[0], step[INV_X], nx)
    jy, ty = _cell(py, lo[1], step[INV_Y], ny)
    if not _corner_weights(free, clear, jx, jy, tx, ty, doomed, weights):
        return -1.0, False
    # the neighbour cells' weights (12:24 along x, 24:36 along y), where the disc reaches them
    hx, hy = step[INV_X], step[INV_Y]
    side_x, side_y = _side(jx, tx, r * hx, nx), _side(jy, ty, r * hy, ny)
    if side_x != 0 and not _corner_weights(
        free, clear, jx + side_x, jy, 0.5 - 0.5 * side_x, ty, doomed, weights[12:]
    ):
        side_x = 0
    if side_y != 0 and not _corner_weights(
        free, clear, jx, jy + side_y, tx, 0.5 - 0.5 * side_y, doomed, weights[24:]
    ):
        side_y = 0
    dx, dy = ix - jx, iy - jy
    own = dx + 2 * dy if 0 <= dx <= 1 and 0 <= dy <= 1 else -1
    w_self = weights[own] if own >= 0 else 0.0
    own_done = False  # the node's own slopes already set (by _reached_entry)
    w0, w1, w2, w3 = weights[0], weights[1], weights[2], weights[3]
    gx0, gx1, gx2, gx3 = weights[4], weights[5], weights[6], weights[7]
    gy0, gy1, gy2, gy3 = weights[8], weights[9], weights[10], weights[11]
    lowest = np.inf
    for k in range(3):
        kv = bv + k
        for m in range(3):
            jp = ip - 1 + m
            jp = jp + nphi if jp < 0 else (jp - nphi if jp >= nphi else jp)
            e = k * 3 + m
            v00, v10 = values[jx, jy, kv, jp], values[jx + 1, jy, kv, jp]
            v01, v11 = values[jx, jy + 1, kv, jp], values[jx + 1, jy + 1, kv, jp]
            lowest = min(lowest, min(min(v00, v10), min(v01, v11)))
            if (
                not ttc
                and max(max(v00, v10), max(v01, v11)) >= cap
                and _in_band(values, band, weights, jx, jy, kv, jp, cap)
            ):
                f = _reached_entry(values, band, weights, jx, jy, kv, jp, cap, own, step, slab, e)
                if kv == iv and jp == ip:
                    w_self, own_done = f, True
                continue
            slab[e] = w0 * v00 + w1 * v10 + w2 * v01 + w3 * v11
            if r <= 0.0:
                continue
            sx = (gx0 * v00 + gx1 * v10 + gx2 * v01 + gx3 * v11) * hx
            sy = (gy0 * v00 + gy1 * v10 + gy2 * v01 + gy3 * v11) * hy
            slab[9 + e], slab[18 + e], slab[27 + e], slab[36 + e] = sx, sx, sy, sy
            if side_x != 0:
                out = _slope(values, weights[16:20], jx + side_x, jy, kv, jp) * hx
                slab[(9 if side_x > 0 else 18) + e] = out
            if side_y != 0:
                out = _slope(values, weights[32:36], jx, jy + side_y, kv, jp) * hy
                slab[(27 if side_y > 0 else 36) + e] = out
    if lowest >= cap and not doomed:
        return AT_CAP, False
    if not own_done:
        _own_slopes(dx, dy, side_x, side_y, step, weights, slab)
    slab[(iv - bv) * 3 + 1] -= w_self * values[ix, iy, iv, ip]
    return w_self, side_x != 0 or side_y != 0


@numba.njit(inline="always", **KERNEL)
def _corner_slope(w, dx, dy):
    """Slope weight w[dx + 2 dy] of corner (dx, dy) of a cell; 0 if the corner is not in it."""
    return w[dx + 2 * dy] if 0 <= dx <= 1 and 0 <= dy <= 1 else 0.0


@numba.njit(inline="always", **KERNEL)
def _own_slopes(dx, dy, side_x, side_y, step, weights, slab):
    """The node's own weight in the four slopes (slab[45:49]: +x, -x, +y, -y; m^-1), for a node
    at corner (dx, dy) of the foot's cell."""
    sx = _corner_slope(weights[4:8], dx, dy) * step[INV_X]
    sy = _corner_slope(weights[8:12], dx, dy) * step[INV_Y]
    slab[45], slab[46], slab[47], slab[48] = sx, sx, sy, sy
    if side_x != 0:
        slab[45 if side_x > 0 else 46] = (
            _corner_slope(weights[16:20], dx - side_x, dy) * step[INV_X]
        )
    if side_y != 0:
        slab[47 if side_y > 0 else 48] = (
            _corner_slope(weights[32:36], dx, dy - side_y) * step[INV_Y]
        )


@numba.njit(inline="always", **KERNEL)
def _doomed(clear, ix, iy, step, vel, cos, sin, c_foot, par):
    """True if the robot cannot keep off the nearest wall: its speed toward it, the disturbance's
    added, cannot be braked within the foot's clearance, or, slower than the disturbance, it is
    pushed in before it can turn to face away."""
    gx, gy = _clearance_gradient(clear, ix, iy, step)
    g = _norm(gx, gy)
    if g <= 1e-12:
        return False
    facing = (cos * gx + sin * gy) / g  # cosine of the angle between heading and away
    closing = par[D_XY] - vel * facing
    c = max(c_foot, 0.0)
    if closing > 0.0 and closing * closing > 2.0 * par[A_MAX] * c:
        return True
    turn = np.arccos(min(max(facing, -1.0), 1.0)) / (par[W_MAX] - par[D_PHI])
    return vel <= par[D_XY] and c < par[D_XY] * turn


@numba.njit(inline="always", **KERNEL)
def _row_weight(r, k, f):
    """Weight of slab row/column r in a linear interpolation between k and k + 1 at fraction f."""
    return 1.0 - f if r == k else (f if r == k + 1 else 0.0)


@numba.njit(inline="always", **KERNEL)
def _rise(plus, minus, d_plus, d_minus):
    """Largest rate of increase along an axis, moving up (slope plus) or down (slope minus), and
    its derivative in the node's own value (given the slopes' d_plus, d_minus); 0 where neither
    way rises (a peak at a cell edge: staying put is the worst push along the axis)."""
    if plus >= -minus:
        return (plus, d_plus) if plus > 0.0 else (0.0, 0.0)
    return (-minus, -d_minus) if minus < 0.0 else (0.0, 0.0)


@numba.njit(inline="always", **KERNEL)
def _beaten(calm, calm_denominator, best, old):
    """True if a TTR candidate cannot come below both best and the node's old value (which the
    sweep keeps if lower), from its value without the disturbance's push, calm / calm_denominator.

    The push only adds: V = (calm + r rise + Q old) / (calm_denominator + Q), rise and Q >= 0
    (the push's slope in V, linearised about old), is at least calm / calm_denominator when
    that is at most old, and above old otherwise.
    """
    return calm_denominator <= 1e-9 or calm >= min(best, old) * calm_denominator


@numba.njit(inline="always", **KERNEL)
def _phi_rows(slab, m, fp, first, step):
    """The slab's rows q = first, first + step, ... (value, then slopes toward +x, -x, +y, -y)
    at phi column m + fp, per v row, into slab[49:64]."""
    for q in range(first, 5, step):
        for k in range(3):
            e = 9 * q + 3 * k + m
            slab[49 + 3 * q + k] = (1.0 - fp) * slab[e] + fp * slab[e + 1]


@numba.njit(inline="always", **KERNEL)
def _v_row(slab, q, k, fv):
    """Row q of _phi_rows at v row k + fv."""
    return (1.0 - fv) * slab[49 + 3 * q + k] + fv * slab[50 + 3 * q + k]


@numba.njit(inline="always", **KERNEL)
def _repeats(tab, iv, ai):
    """True if acceleration ai's foot is the last one's (the speed clipped at a bound of v: at
    rest braking is standing still, at v_max speeding up is cruising)."""
    return (
        ai > 0
        and tab[iv, T_KA + ai] == tab[iv, T_KA + ai - 1]
        and tab[iv, T_FA + ai] == tab[iv, T_FA + ai - 1]
    )


@numba.njit(inline="always", **KERNEL)
def _calm_game(slab, w_self, k_self, tab, iv, ttc):
    """_game without an xy disturbance."""
    tau = tab[iv, T_TAU]
    best = -np.inf if ttc else np.inf
    for wi in range(3):
        m = int(tab[iv, T_MW + wi])
        fp = tab[iv, T_FW + wi]
        p0 = (1.0 - fp) * slab[m] + fp * slab[m + 1]
        p1 = (1.0 - fp) * slab[3 + m] + fp * slab[4 + m]
        p2 = (1.0 - fp) * slab[6 + m] + fp * slab[7 + m]
        w_phi = w_self * _row_weight(1, m, fp)
        for ai in range(3):
            if _repeats(tab, iv, ai):
                continue
            k = int(tab[iv, T_KA + ai])
            fv = tab[iv, T_FA + ai]
            lo_v, hi_v = (p0, p1) if k == 0 else (p1, p2)
            coef = w_phi * _row_weight(k_self, k, fv)
            if coef >= 1.0 - 1e-9:
                continue
            val = (tau + (1.0 - fv) * lo_v + fv * hi_v) / (1.0 - coef)
            best = max(best, val) if ttc else min(best, val)
    return best


@numba.njit(inline="always", **KERNEL)
def _game(slab, w_self, k_self, tab, iv, ttc, r, v_self, sided):
    """Best bang-bang control (a, net heading rate) over the slab: min for TTR, max for TTC.

    Each control meets its own worst xy disturbance of length r (m): the foot moved by r up its
    value's slopes (TTR), down them (TTC); exact for the linear part of the interpolation. Each
    candidate is solved for the node's own value V, which enters the interpolation (weight
    w_self own) and the slopes (linearised about v_self): V = tau + rest + w_self own V +
    r |rise(V)|. A candidate that cannot leave its node (no solution) is no candidate. Unless
    sided (see _fill_slab), the slopes toward -x, -y are those toward +x, +y.
    """
    if r <= 0.0:
        return _calm_game(slab, w_self, k_self, tab, iv, ttc)
    tau = tab[iv, T_TAU]
    best = -np.inf if ttc else np.inf
    sign = -1.0 if ttc else 1.0
    for wi in range(3):
        m = int(tab[iv, T_MW + wi])
        fp = tab[iv, T_FW + wi]
        w_phi = _row_weight(1, m, fp)
        _phi_rows(slab, m, fp, 0, 5)
        slopes = False  # this column's slopes (_phi_rows 1 to 4) not yet interpolated
        for ai in range(3):
            if _repeats(tab, iv, ai):
                continue
            k = int(tab[iv, T_KA + ai])
            fv = tab[iv, T_FA + ai]
            own = w_phi * _row_weight(k_self, k, fv)  # the candidate's weight on the node's entry
            if not ttc and _beaten(tau + _v_row(slab, 0, k, fv), 1.0 - w_self * own, best, v_self):
                continue
            if not slopes:
                _phi_rows(slab, m, fp, 1, 1 if sided else 2)
                slopes = True
            plus_x, plus_y = sign * _v_row(slab, 1, k, fv), sign * _v_row(slab, 3, k, fv)
            minus_x = sign * _v_row(slab, 2, k, fv) if sided else plus_x
            minus_y = sign * _v_row(slab, 4, k, fv) if sided else plus_y
            rise_x, d_x = _rise(plus_x, minus_x, sign * own * slab[45], sign * own * slab[46])
            rise_y, d_y = _rise(plus_y, minus_y, sign * own * slab[47], sign * own * slab[48])
            rise = _norm(rise_x, rise_y)
            q = min(sign * r * (rise_x * d_x + rise_y * d_y) / rise, 0.0) if rise > 0.0 else 0.0
            denominator = 1.0 - w_self * own - q
            if denominator <= 1e-9:
                continue
            val = (tau + _v_row(slab, 0, k, fv) + sign * r * rise - q * v_self) / denominator
            best = max(best, val) if ttc else min(best, val)
    return best


@numba.njit(inline="always", **KERNEL)
def _blocked_step(clear, lo, step, x, y, px, py, ttc, cap, tau, r):
    """Hit time (TTC) or cap (TTR) if the step leaves free space when the disturbance moves its
    foot by r (m) toward the nearest wall; -1 if it stays free.

    Clearance is 1-Lipschitz: moving a point by r toward the wall takes r off its clearance.
    """
    c1 = clearance_at(clear, lo, step, px, py) - r
    cm = clearance_at(clear, lo, step, 0.5 * (x + px), 0.5 * (y + py)) - 0.5 * r
    if c1 >= 0.0 and cm >= 0.0:
        return -1.0
    if not ttc:
        return cap
    c0 = max(clearance_at(clear, lo, step, x, y), 0.0)
    t = 0.5 * c0 / (c0 - cm) if cm < 0.0 else 0.5 + 0.5 * cm / (cm - c1)
    return t * tau


@numba.njit(inline="always", **KERNEL)
def _path_blocked(clear, lo, step, x, y, px, py, r0, r1):
    """True if the segment (x, y) -> (px, py), sampled every half cell, leaves free space when the
    disturbance moves its points toward the wall, from r0 (m) at its start to r1 at its end."""
    n = int(np.ceil(2.0 * max(abs(px - x) * step[INV_X], abs(py - y) * step[INV_Y]))) + 1
    for i in range(1, n + 1):
        f = i / n
        margin = r0 + f * (r1 - r0)
        if clearance_at(clear, lo, step, x + f * (px - x), y + f * (py - y)) < margin:
            return True
    return False


@numba.njit(inline="always", **KERNEL)
def _dot4(w, o, a, b, c, d):
    """w[o:o + 4] dotted with (a, b, c, d), in that order."""
    return w[o] * a + w[o + 1] * b + w[o + 2] * c + w[o + 3] * d


@numba.njit(inline="always", **KERNEL)
def _lattice_step(
    values,
    free,
    clear,
    lo,
    step,
    par,
    tau,
    x,
    y,
    mx,
    my,
    px,
    py,
    ix,
    iy,
    iv,
    ip,
    jv,
    jp,
    near_goal,
    room,
    weights,
    bound,
):
    """TTR of a step of duration tau through (mx, my) at tau / 2 to (px, py), landing on nodes
    jv, jp in v, phi, under its worst xy disturbance.

    Only x, y are interpolated, so a step that lands on v and phi nodes adds no v or phi
    interpolation error. The disturbance moves the foot by r = tau d_xy: up the interpolant's
    slope, toward the wall in the path check, away from the goal (the goal disc shrinks by r).
    The node's own weight is solved for, as in _game. The goal is checked only where the step
    can reach it (near_goal), walls only beyond `room` (m) from the node. A step that cannot beat
    `bound` (its time before the disturbance's push is already there) returns unchecked, at
    least `bound`.
    """
    cap = par[CAP]
    r = tau * par[D_XY]
    if near_goal:
        goal_r = max(par[GOAL_R] - r, 0.0)
        t = goal_hit_fraction(x, y, mx, my, par[GOAL_X], par[GOAL_Y], goal_r)
        if t >= 0.0:
            return 0.5 * t * tau
        t = goal_hit_fraction(mx, my, px, py, par[GOAL_X], par[GOAL_Y], goal_r)
        if t >= 0.0:
            return 0.5 * (1.0 + t) * tau
    # the path lies within the disc around (x, y) through its farther end
    span = room - r  # the path, moved by up to r, stays within room of the node if within span
    far = max((mx - x) ** 2 + (my - y) ** 2, (px - x) ** 2 + (py - y) ** 2)
    nx, ny = free.shape
    jx, tx = _cell(px, lo[0], step[INV_X], nx)
    jy, ty = _cell(py, lo[1], step[INV_Y], ny)
    v00, v10 = values[jx, jy, jv, jp], values[jx + 1, jy, jv, jp]
    v01, v11 = values[jx, jy + 1, jv, jp], values[jx + 1, jy + 1, jv, jp]
    if tau + min(min(v00, v10), min(v01, v11)) >= bound:
        return cap
    near_wall = not (span > 0.0 and span * span > far)
    if not near_wall:  # all four corners free: plain bilinear weights
        w = ((1.0 - tx) * (1.0 - ty), tx * (1.0 - ty), (1.0 - tx) * ty, tx * ty)
    elif not _corner_weights(free, clear, jx, jy, tx, ty, False, weights):
        return cap
    else:
        w = (weights[0], weights[1], weights[2], weights[3])
    rest = tau + w[0] * v00 + w[1] * v10 + w[2] * v01 + w[3] * v11
    dx, dy = ix - jx, iy - jy
    own = jv == iv and jp == ip and 0 <= dx <= 1 and 0 <= dy <= 1
    if rest >= bound and not own:  # the disturbance only adds, a blocked path is the cap
        return rest
    if near_wall and (
        _path_blocked(clear, lo, step, x, y, mx, my, 0.0, 0.5 * r)
        or _path_blocked(clear, lo, step, mx, my, px, py, 0.5 * r, r)
    ):
        return cap
    if r > 0.0:
        if near_wall:
            sx = _dot4(weights, 4, v00, v10, v01, v11) * step[INV_X]
            sy = _dot4(weights, 8, v00, v10, v01, v11) * step[INV_Y]
        else:
            sx = ((1.0 - ty) * (v10 - v00) + ty * (v11 - v01)) * step[INV_X]
            sy = ((1.0 - tx) * (v01 - v00) + tx * (v11 - v10)) * step[INV_Y]
        rest += r * _norm(sx, sy)
    if not own:
        return rest
    w_self = w[dx + 2 * dy]
    rest -= w_self * values[ix, iy, iv, ip]
    return rest / (1.0 - w_self) if w_self < 1.0 - 1e-9 else cap


@numba.njit(inline="always", **KERNEL)
def _lattice_geometry(c, tab, heads, vel, iv, ip, nphi, h_v):
    """Lattice step c: tau, displacement at tau / 2 and at tau before the xy disturbance, and the
    v, phi nodes it lands on.

    c = 0 straight on at constant speed; 1, 2 an arc one slice right, left; 3 to 6 one v node up
    (3, 4) or down (5, 6) while turning one slice right or left.
    """
    cos, sin = heads[ip, H_COS], heads[ip, H_SIN]
    if c == 0:
        tau = tab[iv, T_LONG]
        return (
            tau,
            0.5 * tau * vel * cos,
            0.5 * tau * vel * sin,
            tau * vel * cos,
            tau * vel * sin,
            iv,
            ip,
        )
    if c <= 2:
        o = H_ARC + 8 * (c - 1)
        jp = (ip + 2 * (c - 1) - 1) % nphi
        return (
            tab[iv, T_ARC],
            vel * heads[ip, o],
            vel * heads[ip, o + 1],
            vel * heads[ip, o + 4],
            vel * heads[ip, o + 5],
            iv,
            jp,
        )
    down, si = (c - 3) // 2, (c - 3) % 2
    tau = tab[iv, T_MIX_UP + down]
    a = (1 - 2 * down) * h_v / tau
    o = H_MIX + 8 * si
    jp = (ip + 2 * si - 1) % nphi
    return (
        tau,
        vel * heads[ip, o] + a * heads[ip, o + 2],
        vel * heads[ip, o + 1] + a * heads[ip, o + 3],
        vel * heads[ip, o + 4] + a * heads[ip, o + 6],
        vel * heads[ip, o + 5] + a * heads[ip, o + 7],
        iv + 1 - 2 * down,
        jp,
    )


@numba.njit(inline="always", **KERNEL)
def _lattice_steps(
    values, free, clear, room, lo, step, par, tab, vel, x, y, ix, iy, iv, ip, heads, weights, best
):
    """Best TTR, `best` or lower, over the steps that land on v and phi nodes, each under its
    worst xy disturbance (the control cancels the heading disturbance).

    Straight on at constant speed (the foot up to LONG_CELLS away), exact arcs turning one phi
    slice at the net rate w_max - d_phi, and one v node up or down while turning one slice.
    """
    nphi = values.shape[3]
    reach = par[REACH] * min(step[0], step[1])  # no step goes farther
    near_goal = (
        par[GOAL_R] >= 0.0 and _norm(x - par[GOAL_X], y - par[GOAL_Y]) <= par[GOAL_R] + reach
    )
    # clearance is 1-Lipschitz and its bilinear form errs by under 1.5 cells: a path within this
    # distance of the node, and its foot cell's corners, are free
    free_within = room[ix, iy] - 1.5 * max(step[0], step[1])
    for c in range(N_LATTICE):
        tau, mx, my, px, py, jv, jp = _lattice_geometry(c, tab, heads, vel, iv, ip, nphi, step[2])
        if tau < np.inf:
            best = min(
                best,
                _lattice_step(
                    values,
                    free,
                    clear,
                    lo,
                    step,
                    par,
                    tau,
                    x,
                    y,
                    x + mx,
                    y + my,
                    x + px,
                    y + py,
                    ix,
                    iy,
                    iv,
                    ip,
                    jv,
                    jp,
                    near_goal,
                    free_within,
                    weights,
                    best,
                ),
            )
    return best


@numba.njit(inline="always", **KERNEL)
def update_node(
    values, band, free, clear, room, lo, step, par, tab, heads, ix, iy, iv, ip, slab, weights
):
    """New value of one node: tau + the game's value at the foot, or the step's hit time/cap.

    The xy disturbance moves the foot by r = tau d_xy, each control's worst way: toward the
    nearest wall in the wall checks, away from the goal (its disc shrinks by r), along its value's
    slope in the game. TTR also offers the lattice steps (_lattice_steps), which still count when
    the short step is blocked.
    """
    ttc = par[MODE] == TTC
    cap = par[CAP]
    tau = tab[iv, T_TAU]
    if not np.isfinite(tau):
        return values[ix, iy, iv, ip]
    x, y = lo[0] + ix * step[0], lo[1] + iy * step[1]
    vel = tab[iv, T_VEL]
    r = tau * par[D_XY]
    px = x + tau * vel * heads[ip, H_COS]
    py = y + tau * vel * heads[ip, H_SIN]
    if not ttc and par[GOAL_R] >= 0.0:
        t = goal_hit_fraction(x, y, px, py, par[GOAL_X], par[GOAL_Y], max(par[GOAL_R] - r, 0.0))
        if t >= 0.0:
            return t * tau
    short = True
    doomed = False
    # no short step from farther can leave free space
    if room[ix, iy] <= WALL_ZONE_CELLS * max(step[0], step[1]):
        hit = _blocked_step(clear, lo, step, x, y, px, py, ttc, cap, tau, r)
        if hit >= 0.0:
            if ttc:
                return hit
            short = False
        elif ttc:
            c_foot = clearance_at(clear, lo, step, px, py) - r
            doomed = _doomed(
                clear, ix, iy, step, vel, heads[ip, H_COS], heads[ip, H_SIN], c_foot, par
            )
    bv = int(tab[iv, T_BV])
    w_self, sided = -1.0, False
    if short:
        w_self, sided = _fill_slab(
            values,
            band,
            free,
            clear,
            lo,
            step,
            ix,
            iy,
            px,
            py,
            r,
            bv,
            iv,
            ip,
            doomed,
            ttc,
            cap,
            slab,
            weights,
        )
    best = cap  # also when every corner is at the cap (AT_CAP): so is every short step
    if w_self >= 0.0:
        # ghost corners (TTC) can extrapolate below zero: a time is never negative
        best = min(
            cap,
            max(_game(slab, w_self, iv - bv, tab, iv, ttc, r, values[ix, iy, iv, ip], sided), 0.0),
        )
    elif ttc and w_self != AT_CAP:
        return tau
    if ttc:
        return best
    # every candidate, short or lattice step, already holds its own worst disturbance; the sweep
    # keeps the old value if lower (TTR only comes down), so no step need beat it
    best = min(best, values[ix, iy, iv, ip])
    return _lattice_steps(
        values,
        free,
        clear,
        room,
        lo,
        step,
        par,
        tab,
        vel,
        x,
        y,
        ix,
        iy,
        iv,
        ip,
        heads,
        weights,
        best,
    )


@numba.njit(cache=True, parallel=True, error_model=ERRORS)
def blocked_band(shape, clear, room, lo, step, par, tab, heads):
    """Nodes whose short step leaves free space under the disturbance (TTR's wall band)."""
    nx, ny, nv, nphi = shape
    band = np.zeros(shape, np.bool_)
    for ix in numba.prange(nx):
        for iy in range(ny):
            if room[ix, iy] > WALL_ZONE_CELLS * max(step[0], step[1]):
                continue
            x, y = lo[0] + ix * step[0], lo[1] + iy * step[1]
            for iv in range(nv):
                tau, vel = tab[iv, T_TAU], tab[iv, T_VEL]
                if not np.isfinite(tau):
                    continue
                r = tau * par[D_XY]
                for ip in range(nphi):
                    px = x + tau * vel * heads[ip, H_COS]
                    py = y + tau * vel * heads[ip, H_SIN]
                    band[ix, iy, iv, ip] = (
                        _blocked_step(clear, lo, step, x, y, px, py, False, 1.0, tau, r) >= 0.0
                    )
    return band


@numba.njit(inline="always", **KERNEL)
def _near_changes(dirty_prev, dirty_cur, ix, iy, iv, r, n_bits, whole_rows, sx, sy, reads):
    """The heading bits an update of row iv must redo: those within one bit of a bit in `reads`
    set in a v row it reads (its slab's three, and iv +- 1), last iteration or in this one (bits
    cyclic, as headings are); every bit if any, with whole_rows.

    The quadrant's headings read ahead of the node (against the sweep order sx, sy): up to r
    columns that way, one the other way (the foot's cell).
    """
    nx, ny, nv = dirty_prev.shape
    bv = min(max(iv - 1, 0), nv - 3)
    x0, x1, y0, y1 = _read_box(ix, iy, r, sx, sy, nx, ny)
    full = _all_bits(n_bits)
    bits = np.uint64(0)
    for a in range(x0, x1):
        for b in range(y0, y1):
            for k in range(min(bv, max(iv - 1, 0)), max(bv + 3, min(iv + 2, nv))):
                bits |= (dirty_prev[a, b, k] | dirty_cur[a, b, k]) & reads
                if whole_rows and bits:
                    return full
            if bits == reads:  # every heading read: no need to read on
                return _spread(bits, n_bits)
    return _spread(bits, n_bits)


@numba.njit(inline="always", **KERNEL)
def _read_box(ix, iy, r, sx, sy, nx, ny):
    """The xy columns [x0, x1) x [y0, y1) that the updates at (ix, iy) of a quadrant swept in
    the order sx, sy read: up to r ahead (against the sweep order), one behind."""
    x0, x1 = (ix - 1, ix + r) if sx < 0 else (ix - r, ix + 1)
    y0, y1 = (iy - 1, iy + r) if sy < 0 else (iy - r, iy + 1)
    return max(x0, 0), min(x1 + 1, nx), max(y0, 0), min(y1 + 1, ny)


@numba.njit(inline="always", **KERNEL)
def _box_changed(columns_prev, columns_cur, ix, iy, r, sx, sy, reads):
    """True if a column _read_box gives holds a change in a heading of `reads` in any v row (the
    per-column unions of the change maps): else no row at (ix, iy) need be redone."""
    nx, ny = columns_prev.shape
    x0, x1, y0, y1 = _read_box(ix, iy, r, sx, sy, nx, ny)
    for a in range(x0, x1):
        for b in range(y0, y1):
            if (columns_prev[a, b] | columns_cur[a, b]) & reads:
                return True
    return False


@numba.njit(inline="always", **KERNEL)
def _spread(bits, n_bits):
    """Heading bits and their neighbours, cyclic over n_bits."""
    one, top = np.uint64(1), np.uint64(n_bits - 1)
    return (bits | (bits << one) | (bits >> one) | (bits >> top) | (bits << top)) & _all_bits(
        n_bits
    )


@numba.njit(inline="always", **KERNEL)
def _all_bits(n_bits):
    """The mask of the n_bits lowest bits."""
    one = np.uint64(1)
    return (one << np.uint64(n_bits)) - one if n_bits < 64 else ~np.uint64(0)


@numba.njit(**KERNEL)
def _sweep_quadrant(
    values,
    active,
    band,
    free,
    clear,
    room,
    lo,
    step,
    par,
    tab,
    heads,
    slices,
    count,
    sx,
    sy,
    reverse,
    dirty_prev,
    dirty_cur,
    columns_prev,
    columns_cur,
    lock_eps,
    slab,
    weights,
):
    """Gauss-Seidel sweep of the given phi slices in the xy order (sx, sy); returns the max change.

    A node is skipped when no node it reads (ahead of it within reach, v +- 1, one heading bit
    away; see _near_changes, heading_bits) changed by more than lock_eps: its update would not
    change by more either.
    dirty_* hold per x, y, v row the bits of the headings that changed, columns_* their unions
    over v (an x, y column whose box holds no change is passed over without reading its rows).
    """
    nx, ny, nv, nphi = values.shape
    reach = int(par[REACH])
    per_bit, n_bits = heading_bits(nphi)
    # TTR's changes span a row's headings (every heading leads to the goal): whole rows cost
    # less than the per-heading bookkeeping would save; TTC's are sparse (a wall threatens
    # the headings toward it)
    whole_rows = par[MODE] == TTR
    reads = np.uint64(0)  # the headings this quadrant's updates read: its own and one beyond
    for d in range(count):
        reads |= _heading_bit(slices[d], per_bit)
    reads = _spread(reads, n_bits)
    change = 0.0
    for a in range(nx):
        ix = a if sx > 0 else nx - 1 - a
        for b in range(ny):
            iy = b if sy > 0 else ny - 1 - b
            if not active[ix, iy] or not _box_changed(
                columns_prev, columns_cur, ix, iy, reach, sx, sy, reads
            ):
                continue
            for c in range(nv):
                iv = nv - 1 - c if reverse else c
                if tab[iv, T_IDLE] > 0.0:
                    continue
                redo = _near_changes(
                    dirty_prev, dirty_cur, ix, iy, iv, reach, n_bits, whole_rows, sx, sy, reads
                )
                if redo == 0:
                    continue
                changed = np.uint64(0)
                for d in range(count):
                    ip = slices[count - 1 - d] if reverse else slices[d]
                    bit = _heading_bit(ip, per_bit)
                    if not redo & bit:
                        continue
                    old = values[ix, iy, iv, ip]
                    # iterated down from the cap; only down where par[DOWN] (see _iterate)
                    new = update_node(
                        values,
                        band,
                        free,
                        clear,
                        room,
                        lo,
                        step,
                        par,
                        tab,
                        heads,
                        ix,
                        iy,
                        iv,
                        ip,
                        slab,
                        weights,
                    )
                    if par[DOWN] > 0.0:
                        new = min(new, old)
                    values[ix, iy, iv, ip] = new
                    if abs(new - old) > lock_eps:
                        changed |= bit
                        if not whole_rows:  # the row's next headings read this one
                            redo |= _spread(bit, n_bits)
                    change = max(change, abs(new - old))
                dirty_cur[ix, iy, iv] |= changed
                columns_cur[ix, iy] |= changed
    return change


@numba.njit(inline="always", **KERNEL)
def _heading_bit(ip, per_bit):
    """The change-mask bit of phi slice ip (per_bit slices a bit)."""
    return np.uint64(1) << np.uint64(ip if per_bit == 1 else ip // per_bit)


@numba.njit(inline="always", **KERNEL)
def heading_bits(nphi):
    """Headings per bit of a change mask, and the bits used: one heading a bit up to 64."""
    per_bit = (nphi + 63) // 64
    return per_bit, (nphi + per_bit - 1) // per_bit


@numba.njit(cache=True, error_model=ERRORS)
def _column_unions(rows):
    """Per x, y: the union of the change bits of its v rows."""
    nx, ny, nv = rows.shape
    columns = np.zeros((nx, ny), np.uint64)
    for ix in range(nx):
        for iy in range(ny):
            for iv in range(nv):
                columns[ix, iy] |= rows[ix, iy, iv]
    return columns


# Quadrants that share no heading boundary, swept together: (0, 3) then (1, 2) (see _quadrants).
PHASES = np.array([[0, 3], [1, 2]], np.int64)


@numba.njit(cache=True, parallel=True, error_model=ERRORS)
def sweep(
    values,
    active,
    band,
    free,
    clear,
    room,
    lo,
    step,
    par,
    tab,
    heads,
    slices,
    counts,
    signs,
    reverse,
    dirty_prev,
    dirty_cur,
    lock_eps,
):
    """One iteration: each heading quadrant swept in the xy order its characteristics need.

    An update reads headings at most one slice away, so two quadrants with no common boundary
    run in parallel without reading each other's slices; with a change map per quadrant
    (dirty_cur[q]), the result does not depend on thread timing. The second phase's row skipping
    also sees the first phase's changes (an update reads the neighbouring quadrants' slices).
    """
    changes = np.zeros(4)
    scratch = np.empty((4, 100))  # per quadrant: the slab (64) and the corner weights (36)
    seen = dirty_prev.copy()  # the second phase also sees the first one's changes
    columns_seen = _column_unions(dirty_prev)
    columns_cur = np.zeros((4,) + dirty_prev.shape[:2], np.uint64)
    for phase in range(2):
        if phase == 1:
            seen |= dirty_cur[PHASES[0, 0]] | dirty_cur[PHASES[0, 1]]
            columns_seen |= columns_cur[PHASES[0, 0]] | columns_cur[PHASES[0, 1]]
        for j in numba.prange(2):
            q = PHASES[phase, j]
            changes[q] = _sweep_quadrant(
                values,
                active,
                band,
                free,
                clear,
                room,
                lo,
                step,
                par,
                tab,
                heads,
                slices[q],
                counts[q],
                signs[q, 0],
                signs[q, 1],
                reverse,
                seen,
                dirty_cur[q],
                columns_seen,
                columns_cur[q],
                lock_eps,
                scratch[q, :64],
                scratch[q, 64:],
            )
    return changes.max()
