"""numba kernels: one semi-Lagrangian Gauss-Seidel update per node and the quadrant sweeps.

Each node's value is tau + V(foot of a short characteristic) (tau moves the foot at most one cell
per axis), with the foot interpolated over the free corners of its cell only (obstacle nodes never
enter a stencil), bang-bang controls (the heading disturbance only takes turn authority away, so
the net turn rate is at most w_max - d_phi), and the xy disturbance along the value gradient (the
extremum over the disc to first order). Obstacles enter through a sub-cell clearance field along
the step: TTR drops steps that leave free space, TTC takes their hit time and, for steps that
cannot brake before the wall, ghost values that reach zero at the sub-cell wall. Each candidate is
solved for the node's own value (its weight in the interpolation), which makes slow states
converge in one pass.

TTR also offers lattice steps that land exactly on v and phi nodes (straight on, exact arcs of one
phi slice, one v node up or down while turning one slice): only x, y are interpolated along
them, and interpolating in v and phi is what made TTR read high at speed (+7% against
hj_reachability on the door room without them, under 2% with them).
"""

import numba
import numpy as np

# par layout (float64 array)
V_MAX, W_MAX, A_MAX, D_XY, D_PHI, CAP, GOAL_X, GOAL_Y, GOAL_R, MODE, REACH = range(11)
N_PAR = 11
# step-table columns per v node: tau, speed, first v node of the slab, then per a (3): slab row and
# fraction, then per net heading rate (3): slab column and fraction, then the taus of the lattice
# steps (inf where there is none): long straight, arc, speed up or slow down while turning
T_TAU, T_VEL, T_BV, T_KA, T_FA, T_MW, T_FW, T_LONG, T_ARC, T_MIX_UP, T_MIX_DOWN, N_TAB = (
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
ERRORS = "numpy"  # divisions without zero checks (every divisor is checked or positive): 4% faster


@numba.njit(cache=True, inline="always", error_model=ERRORS)
def _cell(q, lo, h, n):
    """Cell index (clamped to the grid) and fraction of coordinate q on an axis of n nodes."""
    f = (q - lo) / h
    j = min(max(int(np.floor(f)), 0), n - 2)
    return j, min(max(f - j, 0.0), 1.0)


@numba.njit(cache=True, inline="always", error_model=ERRORS)
def _norm(a, b):
    """Length of (a, b)."""
    return np.sqrt(a * a + b * b)


@numba.njit(cache=True, error_model=ERRORS)
def clearance_at(clear, lo, step, px, py):
    """Bilinear clearance at (px, py), also bounded by the distance to the grid edge (a wall)."""
    nx, ny = clear.shape
    jx, tx = _cell(px, lo[0], step[0], nx)
    jy, ty = _cell(py, lo[1], step[1], ny)
    c = (1.0 - tx) * ((1.0 - ty) * clear[jx, jy] + ty * clear[jx, jy + 1]) + tx * (
        (1.0 - ty) * clear[jx + 1, jy] + ty * clear[jx + 1, jy + 1]
    )
    box = min(
        px - lo[0], lo[0] + (nx - 1) * step[0] - px, py - lo[1], lo[1] + (ny - 1) * step[1] - py
    )
    return min(c, box)


@numba.njit(cache=True, inline="always", error_model=ERRORS)
def _difference(c, p, m, has_c, has_p, has_m, h):
    """Central difference when both neighbours are usable, else one-sided; 0 if neither works."""
    if has_p and has_m:
        return (p - m) / (2.0 * h)
    if has_p and has_c:
        return (p - c) / h
    if has_m and has_c:
        return (c - m) / h
    return 0.0


@numba.njit(cache=True, error_model=ERRORS)
def _value_gradient_xy(values, free, ix, iy, iv, ip, step, unknown):
    """xy gradient of V at a node from free neighbours whose value is below `unknown`."""
    nx, ny = free.shape
    c = values[ix, iy, iv, ip]
    xp, xm, yp, ym = min(ix + 1, nx - 1), max(ix - 1, 0), min(iy + 1, ny - 1), max(iy - 1, 0)
    vxp, vxm, vyp, vym = (
        values[xp, iy, iv, ip],
        values[xm, iy, iv, ip],
        values[ix, yp, iv, ip],
        values[ix, ym, iv, ip],
    )
    gx = _difference(
        c,
        vxp,
        vxm,
        c < unknown,
        ix + 1 < nx and free[xp, iy] and vxp < unknown,
        ix > 0 and free[xm, iy] and vxm < unknown,
        step[0],
    )
    gy = _difference(
        c,
        vyp,
        vym,
        c < unknown,
        iy + 1 < ny and free[ix, yp] and vyp < unknown,
        iy > 0 and free[ix, ym] and vym < unknown,
        step[1],
    )
    return gx, gy


@numba.njit(cache=True, error_model=ERRORS)
def _clearance_gradient(clear, ix, iy, step):
    """Central-difference gradient of the clearance field at a node."""
    nx, ny = clear.shape
    a, b = min(ix + 1, nx - 1), max(ix - 1, 0)
    c, d = min(iy + 1, ny - 1), max(iy - 1, 0)
    gx = (clear[a, iy] - clear[b, iy]) / max((a - b) * step[0], 1e-12)
    gy = (clear[ix, c] - clear[ix, d]) / max((c - d) * step[1], 1e-12)
    return gx, gy


@numba.njit(cache=True, error_model=ERRORS)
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


@numba.njit(cache=True, error_model=ERRORS)
def _disturbance_direction(values, free, clear, ix, iy, iv, ip, step, heads, cap, ttc):
    """Unit xy direction of the worst disturbance: up the value gradient (TTR), down it (TTC).

    TTR ignores unreached (cap) neighbours and, without a gradient, opposes the motion; TTC
    without a gradient pushes toward the nearest obstacle.
    """
    gx, gy = _value_gradient_xy(values, free, ix, iy, iv, ip, step, np.inf if ttc else cap)
    if ttc:
        gx, gy = -gx, -gy
    g = _norm(gx, gy)
    if g <= 1e-9:
        if ttc:
            gx, gy = _clearance_gradient(clear, ix, iy, step)
            gx, gy = -gx, -gy
        else:
            gx, gy = -heads[ip, H_COS], -heads[ip, H_SIN]
        g = _norm(gx, gy)
    if g <= 1e-9:
        return 0.0, 0.0
    return gx / g, gy / g


@numba.njit(cache=True, inline="always", error_model=ERRORS)
def _ghost_source(free, jx, jy, cx, cy):
    """Cell corner (dx, dy) standing in for obstacle corner (cx, cy): an edge neighbour if free."""
    if free[jx + 1 - cx, jy + cy]:
        return 1 - cx, cy
    if free[jx + cx, jy + 1 - cy]:
        return cx, 1 - cy
    return 1 - cx, 1 - cy


@numba.njit(cache=True, error_model=ERRORS)
def _corner_weights(free, clear, jx, jy, tx, ty, doomed, weights):
    """Bilinear weights on the foot cell's free corners (dx + 2 dy); False if none is free.

    Obstacle corners are dropped (weights renormalised over free ones), except for a TTC step
    that cannot brake before the wall: there an obstacle corner takes the ghost value
    V_free * c_obstacle / c_free, linear through zero at the sub-cell wall.
    """
    total = 0.0
    for c in range(4):
        cx, cy = c % 2, c // 2
        w = (tx if cx else 1.0 - tx) * (ty if cy else 1.0 - ty)
        weights[c] = w if free[jx + cx, jy + cy] else 0.0
        total += weights[c]
    if total < 1e-9:
        return False
    if not doomed:
        for c in range(4):
            weights[c] /= total
        return True
    for c in range(4):
        cx, cy = c % 2, c // 2
        if free[jx + cx, jy + cy]:
            continue
        w = (tx if cx else 1.0 - tx) * (ty if cy else 1.0 - ty)
        sx, sy = _ghost_source(free, jx, jy, cx, cy)
        c_free = max(clear[jx + sx, jy + sy], 1e-6)
        ratio = max(min(clear[jx + cx, jy + cy], 0.0) / c_free, -3.0)
        weights[sx + 2 * sy] += w * ratio
    return True


@numba.njit(cache=True, error_model=ERRORS)
def _fill_slab(values, free, clear, lo, step, ix, iy, px, py, bv, iv, ip, doomed, slab, weights):
    """xy interpolation at the foot for v nodes bv..bv+2, phi cells ip-1..ip+1.

    The node itself is always a corner of the foot's cell; its own term is left out of the slab and
    its xy weight returned (so the update can solve for itself), or -1 when no corner is free.
    """
    nx, ny, _, nphi = values.shape
    jx, tx = _cell(px, lo[0], step[0], nx)
    jy, ty = _cell(py, lo[1], step[1], ny)
    if not _corner_weights(free, clear, jx, jy, tx, ty, doomed, weights):
        return -1.0
    w00, w10, w01, w11 = weights[0], weights[1], weights[2], weights[3]
    for k in range(3):
        kv = bv + k
        for m in range(3):
            jp = ip - 1 + m
            jp = jp + nphi if jp < 0 else (jp - nphi if jp >= nphi else jp)
            slab[k * 3 + m] = (
                w00 * values[jx, jy, kv, jp]
                + w10 * values[jx + 1, jy, kv, jp]
                + w01 * values[jx, jy + 1, kv, jp]
                + w11 * values[jx + 1, jy + 1, kv, jp]
            )
    dx, dy = ix - jx, iy - jy
    w_self = weights[dx + 2 * dy] if 0 <= dx <= 1 and 0 <= dy <= 1 else 0.0
    slab[(iv - bv) * 3 + 1] -= w_self * values[ix, iy, iv, ip]
    return w_self


@numba.njit(cache=True, error_model=ERRORS)
def _cannot_brake(clear, ix, iy, step, vx, vy, c_foot, a_max):
    """True if the speed toward the nearest wall cannot be braked within the foot's clearance."""
    gx, gy = _clearance_gradient(clear, ix, iy, step)
    g = _norm(gx, gy)
    if g <= 1e-12:
        return False
    closing = -(vx * gx + vy * gy) / g
    return closing > 0.0 and closing * closing > 2.0 * a_max * max(c_foot, 0.0)


@numba.njit(cache=True, inline="always", error_model=ERRORS)
def _row_weight(r, k, f):
    """Weight of slab row/column r in a linear interpolation between k and k + 1 at fraction f."""
    return 1.0 - f if r == k else (f if r == k + 1 else 0.0)


@numba.njit(cache=True, error_model=ERRORS)
def _game(slab, w_self, k_self, tab, iv, ttc, cap):
    """Best bang-bang control (a, net heading rate) over the slab: min for TTR, max for TTC.

    Each candidate is solved for the node's own value: V = (tau + rest) / (1 - self weight).
    """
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
            k = int(tab[iv, T_KA + ai])
            fv = tab[iv, T_FA + ai]
            lo_v, hi_v = (p0, p1) if k == 0 else (p1, p2)
            rest = tau + (1.0 - fv) * lo_v + fv * hi_v
            coef = w_phi * _row_weight(k_self, k, fv)
            if coef <= 0.0:
                val = rest
            else:
                val = (
                    rest / (1.0 - coef) if coef < 1.0 - 1e-9 else cap
                )  # a node that cannot leave itself
            best = max(best, val) if ttc else min(best, val)
    return best


@numba.njit(cache=True, error_model=ERRORS)
def _blocked_step(clear, lo, step, x, y, px, py, ttc, cap, tau):
    """Hit time (TTC) or cap (TTR) if the step leaves free space; -1 if it stays free."""
    c1 = clearance_at(clear, lo, step, px, py)
    cm = clearance_at(clear, lo, step, 0.5 * (x + px), 0.5 * (y + py))
    if c1 >= 0.0 and cm >= 0.0:
        return -1.0
    if not ttc:
        return cap
    c0 = max(clearance_at(clear, lo, step, x, y), 0.0)
    t = 0.5 * c0 / (c0 - cm) if cm < 0.0 else 0.5 + 0.5 * cm / (cm - c1)
    return t * tau


@numba.njit(cache=True, error_model=ERRORS)
def _path_blocked(clear, lo, step, x, y, px, py):
    """True if the segment (x, y) -> (px, py), sampled every half cell, leaves free space."""
    n = int(np.ceil(2.0 * max(abs(px - x) / step[0], abs(py - y) / step[1]))) + 1
    for i in range(1, n + 1):
        f = i / n
        if clearance_at(clear, lo, step, x + f * (px - x), y + f * (py - y)) < 0.0:
            return True
    return False


@numba.njit(cache=True, inline="always", error_model=ERRORS)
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
):
    """TTR of a step of duration tau through (mx, my) at tau / 2 to (px, py), landing on nodes
    jv, jp in v, phi.

    Only x, y are interpolated, so a step that lands on v and phi nodes adds no v or phi
    interpolation error. The node's own weight is solved for, as in _game. The goal is checked
    only where the step can reach it (near_goal), walls only beyond `room` (m) from the node.
    """
    cap = par[CAP]
    if near_goal:
        t = goal_hit_fraction(x, y, mx, my, par[GOAL_X], par[GOAL_Y], par[GOAL_R])
        if t >= 0.0:
            return 0.5 * t * tau
        t = goal_hit_fraction(mx, my, px, py, par[GOAL_X], par[GOAL_Y], par[GOAL_R])
        if t >= 0.0:
            return 0.5 * (1.0 + t) * tau
    nx, ny = free.shape
    jx, tx = _cell(px, lo[0], step[0], nx)
    jy, ty = _cell(py, lo[1], step[1], ny)
    # the path lies within the disc around (x, y) through its farther end
    if room > 0.0 and room * room > max(
        (mx - x) ** 2 + (my - y) ** 2, (px - x) ** 2 + (py - y) ** 2
    ):
        w00, w10, w01, w11 = (1.0 - tx) * (1.0 - ty), tx * (1.0 - ty), (1.0 - tx) * ty, tx * ty
    else:
        if _path_blocked(clear, lo, step, x, y, mx, my) or _path_blocked(
            clear, lo, step, mx, my, px, py
        ):
            return cap
        if not _corner_weights(free, clear, jx, jy, tx, ty, False, weights):
            return cap
        w00, w10, w01, w11 = weights[0], weights[1], weights[2], weights[3]
    rest = tau + (
        w00 * values[jx, jy, jv, jp]
        + w10 * values[jx + 1, jy, jv, jp]
        + w01 * values[jx, jy + 1, jv, jp]
        + w11 * values[jx + 1, jy + 1, jv, jp]
    )
    dx, dy = ix - jx, iy - jy
    if jv != iv or jp != ip or not (0 <= dx <= 1 and 0 <= dy <= 1):
        return rest
    w_self = (w00, w10, w01, w11)[dx + 2 * dy]
    rest -= w_self * values[ix, iy, iv, ip]
    return rest / (1.0 - w_self) if w_self < 1.0 - 1e-9 else cap


@numba.njit(cache=True, inline="always", error_model=ERRORS)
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


@numba.njit(cache=True, error_model=ERRORS)
def _lattice_steps(
    values, free, clear, room, lo, step, par, tab, vel, x, y, ix, iy, iv, ip, heads, ux, uy, weights
):
    """Best TTR over the steps that land on v and phi nodes (the control cancels the heading
    disturbance).

    Straight on at constant speed (the foot up to LONG_CELLS away), exact arcs turning one phi
    slice at the net rate w_max - d_phi, and one v node up or down while turning one slice.
    """
    nphi = values.shape[3]
    best = par[CAP]
    dx, dy = par[D_XY] * ux, par[D_XY] * uy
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
            mx, my = x + mx + 0.5 * tau * dx, y + my + 0.5 * tau * dy
            px, py = x + px + tau * dx, y + py + tau * dy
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
                    free_within,
                    weights,
                ),
            )
    return best


@numba.njit(cache=True, error_model=ERRORS)
def update_node(
    values, free, clear, room, lo, step, par, tab, heads, ix, iy, iv, ip, slab, weights
):
    """New value of one node: tau + the game's value at the foot, or the step's hit time/cap.

    TTR also offers the lattice steps (_lattice_steps), which still count when the short
    step is blocked.
    """
    ttc = par[MODE] == TTC
    cap = par[CAP]
    tau = tab[iv, T_TAU]
    if not np.isfinite(tau):
        return values[ix, iy, iv, ip]
    x, y = lo[0] + ix * step[0], lo[1] + iy * step[1]
    vel = tab[iv, T_VEL]
    ux, uy = 0.0, 0.0
    if par[D_XY] > 0.0:
        ux, uy = _disturbance_direction(values, free, clear, ix, iy, iv, ip, step, heads, cap, ttc)
    px = x + tau * (vel * heads[ip, H_COS] + par[D_XY] * ux)
    py = y + tau * (vel * heads[ip, H_SIN] + par[D_XY] * uy)
    if not ttc and par[GOAL_R] >= 0.0:
        t = goal_hit_fraction(x, y, px, py, par[GOAL_X], par[GOAL_Y], par[GOAL_R])
        if t >= 0.0:
            return t * tau
    straight = cap
    if not ttc:
        straight = _lattice_steps(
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
            ux,
            uy,
            weights,
        )
    short = True
    doomed = False
    if room[ix, iy] <= 3.0 * max(
        step[0], step[1]
    ):  # no short step from farther can leave free space
        hit = _blocked_step(clear, lo, step, x, y, px, py, ttc, cap, tau)
        if hit >= 0.0:
            if ttc:
                return hit
            short = False
        elif ttc:
            c_foot = clearance_at(clear, lo, step, px, py)
            vx, vy = vel * heads[ip, H_COS], vel * heads[ip, H_SIN]
            doomed = _cannot_brake(clear, ix, iy, step, vx, vy, c_foot, par[A_MAX])
    bv = int(tab[iv, T_BV])
    w_self = -1.0
    if short:
        w_self = _fill_slab(
            values, free, clear, lo, step, ix, iy, px, py, bv, iv, ip, doomed, slab, weights
        )
    if w_self < 0.0:
        return tau if ttc else straight
    # ghost corners (TTC) can extrapolate below zero: a time is never negative
    best = max(_game(slab, w_self, iv - bv, tab, iv, ttc, cap), 0.0)
    # max over the disturbance of min(game, straight) = min(max, straight):
    # straight ignores its sign
    return min(cap, best, straight)


@numba.njit(cache=True, inline="always", error_model=ERRORS)
def _near_dirty(dirty_prev, dirty_cur, ix, iy, r):
    """True if any column within r columns (on each axis) changed last iteration or in this one."""
    nx, ny = dirty_prev.shape
    for a in range(max(ix - r, 0), min(ix + r + 1, nx)):
        for b in range(max(iy - r, 0), min(iy + r + 1, ny)):
            if dirty_prev[a, b] or dirty_cur[a, b]:
                return True
    return False


@numba.njit(cache=True, error_model=ERRORS)
def _sweep_quadrant(
    values,
    active,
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
    lock_eps,
):
    """Gauss-Seidel sweep of the given phi slices in the xy order (sx, sy); returns the max change.

    Columns whose 3 x 3 neighbourhood has not changed are skipped: their update would not change.
    """
    nx, ny, nv, _ = values.shape
    reach = int(par[REACH])
    slab = np.empty(9)
    weights = np.empty(4)
    change = 0.0
    for a in range(nx):
        ix = a if sx > 0 else nx - 1 - a
        for b in range(ny):
            iy = b if sy > 0 else ny - 1 - b
            if not active[ix, iy] or not _near_dirty(dirty_prev, dirty_cur, ix, iy, reach):
                continue
            col = 0.0
            for c in range(nv):
                iv = nv - 1 - c if reverse else c
                for d in range(count):
                    ip = slices[count - 1 - d] if reverse else slices[d]
                    old = values[ix, iy, iv, ip]
                    # both value functions are iterated down from the cap:
                    # keep the sequence monotone
                    new = min(
                        old,
                        update_node(
                            values,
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
                        ),
                    )
                    values[ix, iy, iv, ip] = new
                    col = max(col, abs(new - old))
            if col > lock_eps:
                dirty_cur[ix, iy] = True
            change = max(change, col)
    return change


# Quadrants that share no heading boundary, swept together: (0, 3) then (1, 2) (see _quadrants).
PHASES = np.array([[0, 3], [1, 2]], np.int64)


@numba.njit(cache=True, parallel=True, error_model=ERRORS)
def sweep(
    values,
    active,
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
    (dirty_cur[q]), the result does not depend on thread timing.
    """
    changes = np.zeros(4)
    for phase in range(2):
        for j in numba.prange(2):
            q = PHASES[phase, j]
            changes[q] = _sweep_quadrant(
                values,
                active,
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
                dirty_prev,
                dirty_cur[q],
                lock_eps,
            )
    return changes.max()
