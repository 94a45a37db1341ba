"""solve_ttr / solve_ttc: time-to-reach and time-to-collision value functions on a StateGrid."""

from __future__ import annotations

import time

import numpy as np
from scipy import ndimage

from pipelines.config import ValuesConfig
from pipelines.dynamics import CarLimits, Disturbance
from pipelines.reachability import kernels
from pipelines.reachability.grid import StateGrid
from pipelines.reachability.value_function import ValueFunction

LONG_CELLS = 2.0  # TTR's straight step moves the foot at most this many cells along each axis
FREE_TTC_ITERATIONS = 20  # TTC sweeps that may raise values (see _iterate)
# TTC's sweeps redo single headings (kernels._sweep_quadrant), so more nodes wait out changes
# below the wake-up threshold than with TTR's whole rows: at a quarter of tol they end nearer a
# tight solve than whole rows at tol did (72 headings: 0.008 s at most against 0.015)
TTC_LOCK = 0.25


def node_clearance(free: np.ndarray, spacing_xy) -> np.ndarray:
    """Signed distance (m) of each node to the non-free nodes, the boundary halfway between them."""
    half = 0.5 * min(spacing_xy)
    if free.all():
        return np.full(free.shape, 1e9)
    outside = ndimage.distance_transform_edt(free, sampling=spacing_xy)
    inside = ndimage.distance_transform_edt(~free, sampling=spacing_xy)
    return np.where(free, outside - half, half - inside)


def _check_maps(grid: StateGrid, free, clearance):
    """Validated (free bool, clearance float64) arrays of shape (nx, ny)."""
    free = np.asarray(free)
    if free.shape != grid.shape[:2] or free.dtype != bool:
        raise ValueError(
            f"free must be a bool array of shape {grid.shape[:2]} (nx, ny), "
            f"got {free.dtype} {free.shape}"
        )
    if not free.any():
        raise ValueError("free has no traversable node")
    if clearance is None:
        return free, node_clearance(free, grid.spacing[:2])
    clearance = np.asarray(clearance, np.float64)
    if clearance.shape != free.shape:
        raise ValueError(f"clearance must have shape {free.shape} (nx, ny), got {clearance.shape}")
    return free, np.ascontiguousarray(clearance)


def _params(
    limits: CarLimits, disturbance: Disturbance, cap: float, mode: float, goal=(0.0, 0.0, -1.0)
):
    """The kernel's parameter vector."""
    if abs(disturbance.phi) >= limits.w_max:
        raise ValueError(
            f"heading disturbance {abs(disturbance.phi)} rad/s must be below "
            f"w_max {limits.w_max} rad/s "
            "(otherwise the heading cannot be controlled)"
        )
    par = np.zeros(kernels.N_PAR)
    par[[kernels.V_MAX, kernels.W_MAX, kernels.A_MAX]] = limits.v_max, limits.w_max, limits.a_max
    par[[kernels.D_XY, kernels.D_PHI]] = abs(disturbance.xy), abs(disturbance.phi)
    par[kernels.CAP], par[kernels.MODE] = cap, mode
    par[[kernels.GOAL_X, kernels.GOAL_Y, kernels.GOAL_R]] = goal
    return par


def _quadrants(grid: StateGrid):
    """phi slices per heading quadrant and the xy sweep order (against the heading) for each.

    Quadrants are the half-open quarter turns [0, pi/2), [pi/2, pi), ...: a heading along an
    axis joins the quadrant it turns into counterclockwise, so headings split evenly where the
    axes are slices (16 slices: 4 a quadrant, not 5, 3, 4, 4), and the two quadrants swept in
    parallel (kernels.PHASES) take as long as each other.
    """
    phi = grid.axes[3]
    signs = np.array([[-1, -1], [1, -1], [-1, 1], [1, 1]], np.int64)  # each quadrant's xy order
    quarter = np.floor(np.mod(phi, 2 * np.pi) / (0.5 * np.pi) + 1e-9).astype(np.int64) % 4
    # quarter turns 0 to 3 head toward +x +y, -x +y, -x -y, +x -y: swept from the far side
    quadrant = np.array([0, 1, 3, 2])[quarter]
    slices = np.full((4, len(phi)), -1, np.int64)
    counts = np.zeros(4, np.int64)
    for q in range(4):
        members = np.flatnonzero(quadrant == q)
        slices[q, : len(members)] = members
        counts[q] = len(members)
    return slices, counts, signs


def step_table(grid: StateGrid, par: np.ndarray) -> np.ndarray:
    """Per v node: step tau (foot within a cell per axis), speed, slab coordinates, lattice taus,
    whether it is idle."""
    lo, h, nv = grid.lo_array, grid.spacing, grid.shape[2]
    v = grid.axes[2]
    v_max, w_max, a_max = par[kernels.V_MAX], par[kernels.W_MAX], par[kernels.A_MAX]
    d_phi = par[kernels.D_PHI]
    vel = np.clip(v, 0.0, v_max)
    ttr = par[kernels.MODE] == kernels.TTR
    # TTR turns exactly one slice at the net rate (no heading interpolation on its fastest
    # paths) and moves at most one cell with any xy disturbance up to v_max / 10, so the step,
    # and the dissipation it brings, is the same with and without the disturbance (otherwise a
    # disturbed TTR read below the undisturbed one at 0.9% of the nodes); TTC turns at the full
    # rate for the same reason, and steps exactly one cell (its braking boundary is sharper so)
    turn = w_max - d_phi if ttr else w_max
    drift = _drift(par)
    with np.errstate(divide="ignore"):
        tau = np.minimum.reduce(
            [
                np.full(nv, h[3] / turn),
                np.full(nv, h[2] / a_max),
                min(h[0], h[1]) / (vel + drift),
            ]
        )
    t = np.where(np.isfinite(tau), tau, 0.0)
    tab = np.zeros((nv, kernels.N_TAB))
    tab[:, kernels.T_TAU], tab[:, kernels.T_VEL] = tau, vel
    _lattice_taus(tab, v, vel, h, par)
    bv = np.clip(np.arange(nv) - 1, 0, nv - 3)
    tab[:, kernels.T_BV] = bv
    v_lo, v_hi = max(0.0, lo[2]), min(v_max, grid.hi[2])
    for ai, a in enumerate((-a_max, 0.0, a_max)):
        rv = np.clip((np.clip(v + t * a, v_lo, v_hi) - lo[2]) / h[2] - bv, 0.0, 2.0)
        k = np.minimum(np.floor(rv), 1.0)
        tab[:, kernels.T_KA + ai], tab[:, kernels.T_FA + ai] = k, rv - k
    # min over w, max over dphi of p (w + dphi) is -|p| (w_max - d_phi) (TTC: the reverse): the
    # disturbance only takes turn authority away, so the game over the heading is a choice of
    # net rate
    for wi, w in enumerate((d_phi - w_max, 0.0, w_max - d_phi)):
        rp = np.clip(t * w / h[3] + 1.0, 0.0, 2.0)
        m = np.minimum(np.floor(rp), 1.0)
        tab[:, kernels.T_MW + wi], tab[:, kernels.T_FW + wi] = m, rp - m
    tab[:, kernels.T_IDLE] = idle_rows(v, tab, par)
    return tab


def idle_rows(v: np.ndarray, tab: np.ndarray, par) -> np.ndarray:
    """The v nodes outside [0, v_max] that no update at a speed inside reads (its controls end
    within [0, v_max]): they cannot change a value inside, so they are not swept and take the
    nearest swept speed's values (_fill_idle). The paper's window has two of its nine."""
    physical = _car_speeds(v, par)
    if not physical.any():
        return np.zeros(len(v), bool)
    read = physical.copy()
    for iv in np.flatnonzero(physical):
        bv = int(tab[iv, kernels.T_BV])
        for ai in range(3):
            k, f = int(tab[iv, kernels.T_KA + ai]), tab[iv, kernels.T_FA + ai]
            read[bv + k] |= f < 1.0
            read[bv + k + 1] |= f > 0.0
    return ~read


def _car_speeds(v: np.ndarray, par) -> np.ndarray:
    """Which v nodes lie in [0, v_max] (to rounding)."""
    return (v >= -1e-9) & (v <= par[kernels.V_MAX] + 1e-9)


def _fill_idle(values: np.ndarray, idle: np.ndarray) -> None:
    """Give each idle v node the values of the nearest swept one."""
    swept = np.flatnonzero(~idle)
    for iv in np.flatnonzero(idle):
        values[:, :, iv] = values[:, :, swept[np.argmin(np.abs(swept - iv))]]


def _drift(par) -> float:
    """The xy drift (m/s) a step allows for; TTR's is the same for any disturbance to v_max / 10."""
    d_xy = par[kernels.D_XY]
    return max(d_xy, 0.1 * par[kernels.V_MAX]) if par[kernels.MODE] == kernels.TTR else d_xy


def _lattice_taus(tab, v, vel, h, par):
    """Fill the lattice steps' taus (inf where a step does not apply; only TTR uses them)."""
    w_max, a_max, d_phi = par[kernels.W_MAX], par[kernels.A_MAX], par[kernels.D_PHI]
    ttr = par[kernels.MODE] == kernels.TTR
    with np.errstate(divide="ignore"):
        long = LONG_CELLS * min(h[0], h[1]) / (vel + _drift(par))
    tab[:, kernels.T_LONG] = np.where(
        ttr & (vel > 0.0) & (long > tab[:, kernels.T_TAU]), long, np.inf
    )
    tab[:, kernels.T_ARC] = h[3] / (w_max - d_phi) if ttr else np.inf
    physical = _car_speeds(v, par)
    up = np.append(physical[:-1] & physical[1:], False)
    down = np.insert(physical[1:] & physical[:-1], 0, False)
    mix = max(
        h[2] / a_max, h[3] / (w_max - d_phi)
    )  # one v node and one phi slice, one control at its limit
    tab[:, kernels.T_MIX_UP] = np.where(ttr & up, mix, np.inf)
    tab[:, kernels.T_MIX_DOWN] = np.where(ttr & down, mix, np.inf)


def reach_cells(tab, h, par) -> int:
    """Columns (per xy axis) a node's update can read: the longest step's foot, rounded up."""
    speed = tab[:, kernels.T_VEL] + par[kernels.D_XY]
    lengths = [speed * tab[:, kernels.T_TAU]]
    for col in (kernels.T_LONG, kernels.T_ARC, kernels.T_MIX_UP, kernels.T_MIX_DOWN):
        t = np.where(np.isfinite(tab[:, col]), tab[:, col], 0.0)
        lengths.append(speed * t + 0.5 * par[kernels.A_MAX] * t * t)
    return int(np.ceil(np.max(lengths) / min(h[0], h[1]) - 1e-9))


def heading_table(grid: StateGrid, tab: np.ndarray) -> np.ndarray:
    """Per phi slice: cos, sin and the one-slice turns' displacements (kernels.H_*)."""
    phi, h = grid.axes[3], grid.spacing[3]
    heads = np.zeros((len(phi), kernels.N_HEAD))
    heads[:, kernels.H_COS], heads[:, kernels.H_SIN] = np.cos(phi), np.sin(phi)
    for col, tau_col in ((kernels.H_ARC, kernels.T_ARC), (kernels.H_MIX, kernels.T_MIX_UP)):
        taus = tab[np.isfinite(tab[:, tau_col]), tau_col]
        if taus.size:
            _turns(heads, col, phi, h, taus[0])
    return heads


def _turns(heads, col, phi, h, tau):
    """Turning one slice right, left over tau: displacement at tau / 2 and tau per unit speed and
    unit acceleration.

    From x' = (v + a t) cos(phi + w t), y' = (v + a t) sin(phi + w t), integrated exactly.
    """
    for si, turn in enumerate((-1.0, 1.0)):
        w = turn * h / tau
        for j, t in enumerate((0.5 * tau, tau)):
            end = phi + w * t
            c = col + 8 * si + 4 * j
            heads[:, c] = (np.sin(end) - np.sin(phi)) / w
            heads[:, c + 1] = (np.cos(phi) - np.cos(end)) / w
            heads[:, c + 2] = t * np.sin(end) / w + (np.cos(end) - np.cos(phi)) / w**2
            heads[:, c + 3] = -t * np.cos(end) / w + (np.sin(end) - np.sin(phi)) / w**2


def _room(grid: StateGrid, clear: np.ndarray) -> np.ndarray:
    """Each node's distance (m) to the nearest wall or grid edge: shorter steps skip wall checks."""
    xs, ys = grid.xy_nodes()
    box = np.minimum.reduce([xs - grid.lo[0], grid.hi[0] - xs, ys - grid.lo[1], grid.hi[1] - ys])
    return np.minimum(clear, box)


def _first_dirty(grid, values, room, par) -> np.ndarray:
    """The x, y, v rows the first sweep starts from: those holding a value below the cap and the
    nodes whose update can give one from a field at the cap (within reach of the goal, TTR; in
    the wall checks' zone, TTC). Elsewhere an update reads only the cap and gives it back, so
    the sweep reaches those nodes only as values below the cap spread to them."""
    rows = (values < par[kernels.CAP]).any(axis=3)
    xs, ys = grid.xy_nodes()
    h = max(grid.spacing[0], grid.spacing[1])
    if par[kernels.MODE] == kernels.TTR:
        near = np.hypot(xs - par[kernels.GOAL_X], ys - par[kernels.GOAL_Y])
        seeds = near <= par[kernels.GOAL_R] + (par[kernels.REACH] + 1.0) * h
    else:
        seeds = room <= kernels.WALL_ZONE_CELLS * h + 1e-9  # update_node's wall checks
    return rows | seeds[:, :, None]


def _iterate(grid, values, active, free, clear, par, tol, max_iterations):
    """Sweep until the max change is at most tol; returns the stats dict."""
    slices, counts, signs = _quadrants(grid)
    lo, step = grid.lo_array, kernels.steps(grid.spacing)
    tab, room = step_table(grid, par), _room(grid, clear)
    heads = heading_table(grid, tab)
    par[kernels.REACH] = max(reach_cells(tab, step, par), 1)
    # per x, y, v row: the bits of the headings that changed last iteration (kernels.heading_bits)
    dirty_prev = np.where(_first_dirty(grid, values, room, par), ~np.uint64(0), np.uint64(0))
    start = time.perf_counter()
    band = (
        kernels.blocked_band(grid.shape, clear, room, lo, step, par, tab, heads)
        if par[kernels.MODE] == kernels.TTR
        else np.zeros((1, 1, 1, 1), bool)
    )
    lock_eps = tol if par[kernels.MODE] == kernels.TTR else TTC_LOCK * tol
    change, it = np.inf, 0
    while it < max_iterations and change > tol:
        # TTR only ever comes down from the cap. TTC may need to come back up near walls (its
        # scheme is not monotone there: kept down from the start, it locked in values that
        # depend on the sweep order), until FREE_TTC_ITERATIONS, when the last few oscillating
        # nodes are held to settle
        par[kernels.DOWN] = par[kernels.MODE] == kernels.TTR or it >= FREE_TTC_ITERATIONS
        dirty_cur = np.zeros((4,) + grid.shape[:3], np.uint64)
        change = kernels.sweep(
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
            bool(it % 2),
            dirty_prev,
            dirty_cur,
            lock_eps if it else 0.0,  # the first sweep wakes on any change: its seeds are exact
        )
        dirty_prev = np.bitwise_or.reduce(dirty_cur, axis=0)
        it += 1
    _fill_idle(values, tab[:, kernels.T_IDLE] > 0.0)
    seconds = time.perf_counter() - start
    return {
        "iterations": it,
        "final_change": float(change),
        "converged": bool(change <= tol),
        "seconds": seconds,
        "nodes_per_second": grid.n_nodes / max(seconds, 1e-9),
    }


def solve_ttr(
    grid: StateGrid,
    free,
    goal_xy,
    goal_radius: float,
    limits: CarLimits = CarLimits(),
    disturbance: Disturbance = Disturbance(),
    cap: float = ValuesConfig.cap,
    clearance=None,
    tol: float = 0.01,
    max_iterations: int = 100,
) -> ValueFunction:
    """Minimum time (s) to reach the goal disc (any v, phi) avoiding non-free space,
    worst-case disturbance.

    `free[ix, iy]` marks traversable (x, y) nodes; `clearance[ix, iy]` (optional) is the signed
    distance (m) to the non-free region and places walls between nodes. `cap` where unreachable.
    Speeds outside [0, v_max] that no update reads take the nearest speed's values (idle_rows).
    """
    free, clear = _check_maps(grid, free, clearance)
    gx, gy = float(goal_xy[0]), float(goal_xy[1])
    if not grid.contains_xy((gx, gy)):
        raise ValueError(
            f"goal ({gx:.2f}, {gy:.2f}) is outside the grid x [{grid.lo[0]}, {grid.hi[0]}], "
            f"y [{grid.lo[1]}, {grid.hi[1]}]"
        )
    goal_clear = kernels.clearance_at(clear, grid.lo_array, kernels.steps(grid.spacing), gx, gy)
    nearest = tuple(
        np.clip(
            np.round((np.array([gx, gy]) - grid.lo_array[:2]) / grid.spacing[:2]).astype(int),
            0,
            np.array(grid.shape[:2]) - 1,
        )
    )
    if goal_clear < 0.0 or not free[nearest]:
        raise ValueError(
            f"goal ({gx:.2f}, {gy:.2f}) is inside an obstacle (clearance {goal_clear:.3f} m)"
        )
    if goal_radius < 0:
        raise ValueError(f"goal_radius must be >= 0, got {goal_radius}")
    xs, ys = grid.xy_nodes()
    in_goal = np.hypot(xs - gx, ys - gy) <= goal_radius
    values = np.full(grid.shape, cap, np.float32)
    values[in_goal & free] = 0.0
    par = _params(limits, disturbance, cap, kernels.TTR, (gx, gy, float(goal_radius)))
    stats = _iterate(grid, values, free & ~in_goal, free, clear, par, tol, max_iterations)
    return ValueFunction(grid, values, cap, stats)


def solve_ttc(
    grid: StateGrid,
    free,
    limits: CarLimits = CarLimits(),
    disturbance: Disturbance = Disturbance(),
    cap: float = ValuesConfig.cap,
    clearance=None,
    tol: float = 0.01,
    max_iterations: int = 100,
) -> ValueFunction:
    """Maximum time (s) before a collision under the worst-case disturbance, capped at `cap`;
    0 in obstacles.

    The grid edge counts as a wall. `clearance`, and speeds outside [0, v_max], as in solve_ttr.
    """
    free, clear = _check_maps(grid, free, clearance)
    values = np.full(grid.shape, cap, np.float32)
    values[~free] = 0.0
    par = _params(limits, disturbance, cap, kernels.TTC)
    stats = _iterate(grid, values, free.copy(), free, clear, par, tol, max_iterations)
    return ValueFunction(grid, values, cap, stats)
