"""Trajectory costs of the MPC expert: ReachabilityCost (TTR, TTC) and LB-WayPtNav's HeuristicCost.

Both score candidate trajectories given as robot-frame states (M, S, 4: x, y, v, phi) by the
mean over the S steps of a per-state cost at the states moved to the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numba
import numpy as np
from scipy import ndimage

from pipelines.config import ValuesConfig
from pipelines.dynamics import wrap_scalar
from pipelines.planning.lattice import UnionAxis, summed_table, union_cell

VALUE_CAP = ValuesConfig.cap  # TTC_max, and TTR where the goal is unreachable (s)
GOAL_TOLERANCE_M = 1e-6
NO_AXIS = UnionAxis(np.zeros(2), np.zeros(2), np.zeros((1, 3), np.int64), 1.0, 0.0, 0.0, 0.0, 0.0)


@numba.njit(cache=True, inline="always")
def _to_world(pose, c, s, xr, yr, phr):
    """A robot-frame point (xr, yr, phr) in the world frame of a robot at pose (x, y, phi),
    c, s = cos phi, sin phi."""
    return pose[0] + c * xr - s * yr, pose[1] + s * xr + c * yr, wrap_scalar(pose[2] + phr)


# FMA contraction only (no reassociation): the costs move by ~1e-12 and the kernel runs 10% faster
FAST = dict(cache=True, error_model="numpy", fastmath={"contract"})


@numba.njit(inline="always", **FAST)
def _frame(pose, lo, step):
    """Affine map from robot-frame (x, y, v, phi) to a grid's fractional node coordinates."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    hx, hy, hv, hp = 1.0 / step[0], 1.0 / step[1], 1.0 / step[2], 1.0 / step[3]
    return (
        (pose[0] - lo[0]) * hx,
        c * hx,
        -s * hx,
        (pose[1] - lo[1]) * hy,
        s * hy,
        c * hy,
        -lo[2] * hv,
        hv,
        (pose[2] - lo[3]) * hp,
        hp,
    )


@numba.njit(inline="always", **FAST)
def _xy_fraction(f, xr, yr):
    """Fractional x, y node coordinates of a robot-frame point under frame f."""
    return f[0] + f[1] * xr + f[2] * yr, f[3] + f[4] * xr + f[5] * yr


@numba.njit(inline="always", **FAST)
def _on_grid(shape, fx, fy):
    """True when fractional coordinates (fx, fy) lie within a grid's x and y node ranges."""
    return -1e-9 <= fx <= shape[0] - 1 + 1e-9 and -1e-9 <= fy <= shape[1] - 1 + 1e-9


@numba.njit(inline="always", **FAST)
def _v_phi(shape, f, vr, pr):
    """Whether a robot-frame state's v lies on a phi-padded table's v range under frame f, and
    its v cell, v fraction, phi column and phi fraction."""
    nv, nphi = shape[2], shape[3] - 1
    fv = f[6] + f[7] * vr
    iv = min(int(max(fv, 0.0)), nv - 2)
    fp = f[8] + f[9] * pr
    ip = int(np.floor(fp))
    tp = fp - ip
    while ip >= nphi:
        ip -= nphi
    while ip < 0:
        ip += nphi
    return -1e-9 <= fv <= nv - 1 + 1e-9, iv, min(max(fv - iv, 0.0), 1.0), ip, tp


@numba.njit(inline="always", **FAST)
def _corners(shape, f, xr, yr, vr, pr):
    """Flat index of the lower corner of a robot-frame state's cell in a phi-padded table (see
    padded) under frame f, and its fractions (x, y, v, phi); index -1 off the grid."""
    nx, ny, nv, n_pad = shape
    fx, fy = _xy_fraction(f, xr, yr)
    v_ok, iv, tv, ip, tp = _v_phi(shape, f, vr, pr)
    if not (_on_grid(shape, fx, fy) and v_ok):
        return -1, 0.0, 0.0, 0.0, 0.0
    ix, iy = min(int(max(fx, 0.0)), nx - 2), min(int(max(fy, 0.0)), ny - 2)
    return (
        ((ix * ny + iy) * nv + iv) * n_pad + ip,
        min(max(fx - ix, 0.0), 1.0),
        min(max(fy - iy, 0.0), 1.0),
        tv,
        tp,
    )


@numba.njit(inline="always", **FAST)
def _union_corners(shape, f, ux, uy, xr, yr, vr, pr):
    """_corners for a table on a union lattice (axes ux, uy) under the first map's frame f."""
    _, ny, nv, n_pad = shape
    fx, fy = _xy_fraction(f, xr, yr)
    v_ok, iv, tv, ip, tp = _v_phi(shape, f, vr, pr)
    x_ok = ux.first - 1e-9 <= fx <= ux.last + 1e-9
    if not (x_ok and uy.first - 1e-9 <= fy <= uy.last + 1e-9 and v_ok):
        return -1, 0.0, 0.0, 0.0, 0.0
    ix, tx = union_cell(ux, fx)
    iy, ty = union_cell(uy, fy)
    return ((ix * ny + iy) * nv + iv) * n_pad + ip, tx, ty, tv, tp


@numba.njit(inline="always", **FAST)
def _blend(flat, shape, b, tx, ty, tv, tp):
    """Quadrilinear blend of the 16 nodes around flat index b of a phi-padded table.

    Straight-line code on unsigned indices: numba checks signed ones for wraparound at every
    load, and a branch here would keep the array's reference counting in the loop.
    """
    _, ny, nv, n_pad = shape
    s_v, s_y = np.uint64(n_pad), np.uint64(nv * n_pad)
    s_x = np.uint64(ny) * s_y
    b0, one = np.uint64(b), np.uint64(1)
    b1, b2, b3 = b0 + s_x, b0 + s_y, b0 + s_x + s_y
    ux, uy, up = 1.0 - tx, 1.0 - ty, 1.0 - tp
    w0, w1, w2, w3 = ux * uy, tx * uy, ux * ty, tx * ty
    p0 = w0 * flat[b0] + w1 * flat[b1] + w2 * flat[b2] + w3 * flat[b3]
    p1 = w0 * flat[b0 + one] + w1 * flat[b1 + one] + w2 * flat[b2 + one] + w3 * flat[b3 + one]
    b0, b1, b2, b3 = b0 + s_v, b1 + s_v, b2 + s_v, b3 + s_v
    q0 = w0 * flat[b0] + w1 * flat[b1] + w2 * flat[b2] + w3 * flat[b3]
    q1 = w0 * flat[b0 + one] + w1 * flat[b1 + one] + w2 * flat[b2 + one] + w3 * flat[b3 + one]
    return (1.0 - tv) * (up * p0 + tp * p1) + tv * (up * q0 + tp * q1)


@numba.njit(inline="always", **FAST)
def _value(flat, shape, f, xr, yr, vr, pr, cap):
    """Quadrilinear value of a flattened phi-padded table at a robot-frame state; cap off it."""
    b, tx, ty, tv, tp = _corners(shape, f, xr, yr, vr, pr)
    value = _blend(flat, shape, max(b, 0), tx, ty, tv, tp)  # read anyway: no branch (_blend)
    return value if b >= 0 else cap


@numba.njit(parallel=True, **FAST)
def reachability_costs(
    states,
    pose,
    ttr,
    ttr_lo,
    ttr_step,
    ttr_cap,
    ttc,
    ttc_lo,
    ttc_step,
    ttc_cap,
    alpha,
    ttc_max,
    combined,
    ux,
    uy,
):
    """Mean over steps of TTR(z) + alpha (ttc_max - TTC(z)) per candidate, quadrilinear lookups
    in phi-padded tables.

    `combined` (empty when unused) is TTR + alpha (ttc_max - TTC) on the grids' union lattice
    (axes ux, uy; see lattice): one lookup in it equals the two lookups at points inside it;
    elsewhere the two lookups are made.
    """
    m, n = states.shape[0], states.shape[1]
    fr, fc = _frame(pose, ttr_lo, ttr_step), _frame(pose, ttc_lo, ttc_step)
    use_combined = combined.size > 0
    r_flat, c_flat, rc_flat = ttr.reshape(-1), ttc.reshape(-1), combined.reshape(-1)
    out = np.empty(m)
    for i in numba.prange(m):
        acc = 0.0
        for k in range(n):
            xr, yr, vr, pr = states[i, k, 0], states[i, k, 1], states[i, k, 2], states[i, k, 3]
            if use_combined:
                b, tx, ty, tv, tp = _union_corners(combined.shape, fr, ux, uy, xr, yr, vr, pr)
                if b >= 0:
                    acc += _blend(rc_flat, combined.shape, b, tx, ty, tv, tp)
                    continue
            acc += _value(r_flat, ttr.shape, fr, xr, yr, vr, pr, ttr_cap)
            acc += alpha * (ttc_max - _value(c_flat, ttc.shape, fc, xr, yr, vr, pr, ttc_cap))
        out[i] = acc / n
    return out


def padded(values: np.ndarray) -> np.ndarray:
    """A value table (nx, ny, nv, nphi) with its first phi column repeated after its last
    (float32), so a periodic lookup reads two neighbouring columns."""
    return np.ascontiguousarray(np.concatenate([values, values[..., :1]], axis=3), np.float32)


@numba.njit(cache=True, inline="always")
def _map_cell(shape, x0, y0, res, x, y):
    """Lower-left cell (iy, ix) and fractions (ty, tx) of (x, y) on a cell-centred map grid,
    as interpolation.bilinear finds them; iy = -1 off the map."""
    ny, nx = shape[1], shape[2]
    fx = (x - x0) / res - 0.5
    fy = (y - y0) / res - 0.5
    if fx < -0.5 or fy < -0.5 or fx > nx - 0.5 or fy > ny - 0.5:
        return -1, 0, 0.0, 0.0
    ix = min(max(int(np.floor(fx)), 0), nx - 2)
    iy = min(max(int(np.floor(fy)), 0), ny - 2)
    return iy, ix, min(max(fy - iy, 0.0), 1.0), min(max(fx - ix, 0.0), 1.0)


@numba.njit(cache=True, inline="always")
def _map_value(fields, f, iy, ix, ty, tx):
    """interpolation.bilinear's value of field f at a cell and fractions (straight-line code:
    a branch would keep the array's reference counting in the caller's loop)."""
    return (1 - ty) * ((1 - tx) * fields[f, iy, ix] + tx * fields[f, iy, ix + 1]) + ty * (
        (1 - tx) * fields[f, iy + 1, ix] + tx * fields[f, iy + 1, ix + 1]
    )


@numba.njit(cache=True, parallel=True)
def heuristic_costs(
    states,
    pose,
    fields,
    x0,
    y0,
    res,
    sdist_out,
    geo_out,
    margin,
    obstacle_scale,
    goal_weight,
    angle_weight,
):
    """Mean over steps of (max(0, margin - d_obs) / scale)^3 + wg d_goal^2 + wa |phi - phi_goal|.

    fields (4, ny, nx) are the map's signed distance, geodesic distance and descent direction
    (x, y) on one cell-centred grid: one cell lookup serves the four.
    """
    m, n = states.shape[0], states.shape[1]
    c, s = np.cos(pose[2]), np.sin(pose[2])  # once: the loop's stores might alias pose
    out = np.empty(m)
    for i in numba.prange(m):
        acc = 0.0
        for k in range(n):
            x, y, phi = _to_world(pose, c, s, states[i, k, 0], states[i, k, 1], states[i, k, 3])
            iy, ix, ty, tx = _map_cell(fields.shape, x0, y0, res, x, y)
            inside, iy = iy >= 0, max(iy, 0)  # read anyway: no branch (_map_value)
            d_obs, d_goal = (
                _map_value(fields, 0, iy, ix, ty, tx),
                _map_value(fields, 1, iy, ix, ty, tx),
            )
            gx, gy = _map_value(fields, 2, iy, ix, ty, tx), _map_value(fields, 3, iy, ix, ty, tx)
            if not inside:
                d_obs, d_goal, gx, gy = sdist_out, geo_out, 0.0, 0.0
            intrusion = max(0.0, margin - d_obs) / obstacle_scale
            heading_error = abs(wrap_scalar(phi - np.arctan2(gy, gx)))
            acc += intrusion**3 + goal_weight * d_goal**2 + angle_weight * heading_error
        out[i] = acc / n
    return out


def value_arrays(vf, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(values float32 [ix, iy, iv, iphi], lo (4,), spacing (4,)) of a ValueFunction-like object."""
    try:
        values, lo, spacing = vf.values, vf.grid.lo, vf.grid.spacing
    except AttributeError as err:
        raise TypeError(
            f"{name}: expected an object with .values, .grid.lo, .grid.spacing ({err})"
        ) from None
    values = np.ascontiguousarray(values, dtype=np.float32)
    lo = np.ascontiguousarray(lo, dtype=np.float64)
    spacing = np.ascontiguousarray(spacing, dtype=np.float64)
    if values.ndim != 4 or lo.shape != (4,) or spacing.shape != (4,) or np.any(spacing <= 0):
        raise ValueError(
            f"{name}: need 4D values and length-4 lo, spacing > 0; got {values.shape}, "
            f"{lo.shape}, {spacing}"
        )
    return values, lo, spacing


@dataclass(frozen=True, eq=False)
class ReachabilityCost:
    """TTR(z) + alpha (ttc_max - TTC(z)): the paper's cost, and nothing more
    (no goal-distance term).

    The TTR belongs to one goal; `goal_xy` (if given) is checked against the planner's goal, and
    `with_goal(goal_xy, ttr)` swaps in the TTR of a new goal. The caps (the lookups' value off the
    grid, and TTC_max) are the value maps' own unless given.
    """

    ttr: object
    ttc: object
    alpha: float = 30.0
    ttc_max: float | None = None  # None: the TTC map's cap
    ttr_cap: float | None = None  # None: the TTR map's cap
    ttc_cap: float | None = None
    goal_xy: tuple[float, float] | None = None
    # what the kernel reads: (phi-padded table, lo, spacing) for each map, and (phi-padded
    # table, x axis, y axis) of their sum on the union lattice (an empty table when none)
    _ttr: tuple = field(init=False, repr=False)
    _ttc: tuple = field(init=False, repr=False)
    _combined: tuple = field(init=False, repr=False)

    def __post_init__(self):
        ttr = value_arrays(self.ttr, "ReachabilityCost.ttr")
        ttc = value_arrays(self.ttc, "ReachabilityCost.ttc")
        for name, source in (("ttr_cap", self.ttr), ("ttc_cap", self.ttc), ("ttc_max", self.ttc)):
            if getattr(self, name) is None:
                object.__setattr__(self, name, float(getattr(source, "cap", VALUE_CAP)))
        summed = summed_table(ttr, ttc, 1.0, -self.alpha, self.alpha * self.ttc_max)
        if summed is None:
            summed = (np.empty((0, 0, 0, 0)), NO_AXIS, NO_AXIS)
        object.__setattr__(self, "_ttr", (padded(ttr[0]),) + ttr[1:])
        object.__setattr__(self, "_ttc", (padded(ttc[0]),) + ttc[1:])
        object.__setattr__(self, "_combined", summed)

    def with_goal(self, goal_xy, ttr) -> ReachabilityCost:
        """The same cost with the TTR solved for another goal (and that map's cap)."""
        return replace(self, ttr=ttr, ttr_cap=None, goal_xy=(float(goal_xy[0]), float(goal_xy[1])))

    def for_goal(self, goal_xy) -> ReachabilityCost:
        """This cost if its TTR is for goal_xy (or its goal is unknown); an error otherwise."""
        if (
            self.goal_xy is not None
            and np.hypot(goal_xy[0] - self.goal_xy[0], goal_xy[1] - self.goal_xy[1])
            > GOAL_TOLERANCE_M
        ):
            raise ValueError(
                f"ReachabilityCost: TTR was solved for goal {self.goal_xy}, planning asked "
                f"for {tuple(goal_xy)}; call with_goal (Expert.set_goal) with its TTR"
            )
        return self

    def evaluate(self, states: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """Cost (M,) of robot-frame candidates (M, S, 4) for a robot at world pose (x, y, phi)."""
        (ttr, rlo, rst), (ttc, clo, cst) = self._ttr, self._ttc
        return reachability_costs(
            states,
            np.asarray(pose, np.float64),
            ttr,
            rlo,
            rst,
            float(self.ttr_cap),
            ttc,
            clo,
            cst,
            float(self.ttc_cap),
            float(self.alpha),
            float(self.ttc_max),
            *self._combined,
        )


@dataclass(frozen=True, eq=False)
class HeuristicCost:
    """LB-WayPtNav's cost: (max(0, 0.5 - d_obs) / 0.2)^3 + 0.08 d_goal^2 + 0.008 |phi - phi_goal|.

    d_obs is the map's signed distance to the dilated obstacles; d_goal its fast-marching geodesic
    distance to the goal; phi_goal the direction of steepest descent of that geodesic distance
    (as LB-WayPtNav's fmm angle map): the way the shortest path leaves each point, which bends
    around walls, where the straight line to the goal would point into them. Direction fields
    are interpolated as unit-vector components, so the angle does not jump at +-pi.
    """

    map: object
    goal_xy: tuple[float, float]
    margin: float = 0.5
    obstacle_scale: float = 0.2
    goal_weight: float = 0.08
    angle_weight: float = 0.008
    _fields: tuple = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "goal_xy", (float(self.goal_xy[0]), float(self.goal_xy[1])))
        sdist, geo, dx, dy, geo_out = goal_fields(self.map, self.goal_xy)
        object.__setattr__(self, "_fields", (np.stack([sdist, geo, dx, dy]), geo_out))

    def with_goal(self, goal_xy, ttr=None) -> HeuristicCost:
        """The same cost for another goal (ttr is ignored; accepted for a common signature)."""
        return replace(self, goal_xy=goal_xy)

    def for_goal(self, goal_xy) -> HeuristicCost:
        """This cost, or a new one when goal_xy differs from its goal."""
        if np.hypot(goal_xy[0] - self.goal_xy[0], goal_xy[1] - self.goal_xy[1]) <= GOAL_TOLERANCE_M:
            return self
        return self.with_goal(goal_xy)

    def evaluate(self, states: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """Cost (M,) of robot-frame candidates (M, S, 4) for a robot at world pose (x, y, phi)."""
        fields, geo_out = self._fields
        m = self.map
        return heuristic_costs(
            states,
            np.asarray(pose, np.float64),
            fields,
            float(m.origin[0]),
            float(m.origin[1]),
            float(m.resolution),
            -float(m.robot_radius),
            geo_out,
            float(self.margin),
            float(self.obstacle_scale),
            float(self.goal_weight),
            float(self.angle_weight),
        )


def goal_fields(occupancy, goal_xy) -> tuple:
    """(signed distance, filled geodesic distance, descent direction x, y, value outside the map).

    Cells where the geodesic is infinite (obstacles, cut-off pockets) take the nearest finite
    cell's value plus the distance to it, so interpolation stays finite beside walls; staying out
    of obstacles is the d_obs term's job.
    """
    res = float(occupancy.resolution)
    geo = np.asarray(occupancy.geodesic_distance(goal_xy), dtype=np.float64)
    finite = np.isfinite(geo)
    dist, (iy, ix) = ndimage.distance_transform_edt(~finite, return_indices=True)
    filled = np.where(finite, geo, geo[iy, ix] + dist * res)
    gy, gx = np.gradient(filled, res)
    norm = np.hypot(gx, gy)
    norm[norm == 0] = 1.0
    sdist = np.ascontiguousarray(occupancy.signed_distance, dtype=np.float64)
    return sdist, np.ascontiguousarray(filled), -gx / norm, -gy / norm, float(filled.max())
