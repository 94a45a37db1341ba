"""Differential-flatness splines from the robot's pose (robot frame) to candidate waypoints.

As in LB-WayPtNav's third-order spline: the path is a cubic x(p), y(p) in p in [0, 1] with
x'(0) = f (heading 0), x'(1) = f (cos theta, sin theta) and tangent factor f = v0 + |waypoint|;
time enters through a cubic time scaling p(s), s = t / T, with p(0) = 0, p(1) = 1,
dp/dt(0) = v0 / f (start speed v0) and dp/dt(T) = 0 (end speed 0, end heading still theta).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numba
import numpy as np

from pipelines.config import GenerateConfig
from pipelines.dynamics import CarLimits

FEASIBILITY_TOL = 1e-6
DEFAULT_LIMITS = CarLimits()


@numba.njit(cache=True, inline="always")
def _coefficients(v0, xg, yg, tg, horizon):
    """Cubic coefficients (a, b, c) of x(p), y(p) (no constant term) and p(s)."""
    f = v0 + np.hypot(xg, yg)
    cx = f
    ax = f * np.cos(tg) - 2.0 * xg + cx
    bx = 3.0 * xg - f * np.cos(tg) - 2.0 * cx
    ay = f * np.sin(tg) - 2.0 * yg
    by = 3.0 * yg - f * np.sin(tg)
    cp = horizon * v0 / f
    ap = cp - 2.0
    bp = 3.0 - 2.0 * cp
    return ax, bx, cx, ay, by, ap, bp, cp


@numba.njit(cache=True, inline="always")
def _path(co, s, horizon):
    """Path parameter p, its first two time derivatives and the path's first two derivatives
    in p (x', y', x'', y'') at normalised time s."""
    ax, bx, cx, ay, by, ap, bp, cp = co
    p = ((ap * s + bp) * s + cp) * s
    pt = ((3.0 * ap * s + 2.0 * bp) * s + cp) / horizon
    ptt = (6.0 * ap * s + 2.0 * bp) / (horizon * horizon)
    xp = (3.0 * ax * p + 2.0 * bx) * p + cx
    yp = (3.0 * ay * p + 2.0 * by) * p
    return p, pt, ptt, xp, yp, 6.0 * ax * p + 2.0 * bx, 6.0 * ay * p + 2.0 * by


@numba.njit(cache=True, inline="always")
def _rates(path):
    """(v, w, a) of the spline from _path's values at a time."""
    _, pt, ptt, xp, yp, xpp, ypp = path
    sp = np.hypot(xp, yp)
    if sp < 1e-12:  # a cusp: the heading is undefined and the turn rate unbounded
        return 0.0, np.inf, np.inf
    v = sp * pt
    w = (xp * ypp - yp * xpp) / (sp * sp) * pt
    a = (xp * xpp + yp * ypp) / sp * pt * pt + sp * ptt
    return v, w, a


@numba.njit(cache=True, inline="always")
def _within_limits(co, s, horizon, v_max, w_max, a_max):
    """True if (v, w, a) of _rates at normalised time s lie within the limits (FEASIBILITY_TOL),
    tested as _rates' quotients multiplied out by the path speed (no division, no hypot: the
    candidate banks' hot loop, 1.7x faster than testing _rates' values)."""
    _, pt, ptt, xp, yp, xpp, ypp = _path(co, s, horizon)
    s2 = xp * xp + yp * yp
    if s2 < 1e-24:  # a cusp (see _rates)
        return False
    tol, sp = FEASIBILITY_TOL, np.sqrt(s2)
    return (
        -tol <= sp * pt <= v_max + tol
        and abs((xp * ypp - yp * xpp) * pt) <= (w_max + tol) * s2
        and abs((xp * xpp + yp * ypp) * pt * pt + s2 * ptt) <= (a_max + tol) * sp
    )


@numba.njit(cache=True, inline="always")
def _evaluate(co, s, horizon):
    """(x, y, v, phi, w, a) of the spline with coefficients co at normalised time s."""
    ax, bx, cx, ay, by, _, _, _ = co
    path = _path(co, s, horizon)
    p, xp, yp = path[0], path[3], path[4]
    x = ((ax * p + bx) * p + cx) * p
    y = (ay * p + by) * p * p
    v, w, a = _rates(path)
    return x, y, v, np.arctan2(yp, xp) if np.hypot(xp, yp) >= 1e-12 else 0.0, w, a


@numba.njit(cache=True, parallel=True)
def spline_profiles(v0, points, horizon, n_steps):
    """States (N, n+1, 4: x, y, v, phi), turn rates and accelerations (N, n+1) at t = k T / n."""
    n = points.shape[0]
    states = np.empty((n, n_steps + 1, 4))
    w = np.empty((n, n_steps + 1))
    a = np.empty((n, n_steps + 1))
    for i in numba.prange(n):
        co = _coefficients(v0, points[i, 0], points[i, 1], points[i, 2], horizon)
        for k in range(n_steps + 1):
            x, y, v, phi, wk, ak = _evaluate(co, k / n_steps, horizon)
            states[i, k, 0] = x
            states[i, k, 1] = y
            states[i, k, 2] = v
            states[i, k, 3] = phi
            w[i, k] = wk
            a[i, k] = ak
    return states, w, a


@numba.njit(cache=True, parallel=True)
def candidate_bank(v0, points, horizon, n_steps, steps, v_max, w_max, a_max):
    """Feasibility (N,) and float32 states (N, len(steps), 4) at the given step indices.

    A candidate is feasible when 0 <= v <= v_max, |w| <= w_max and |a| <= a_max at every step
    and half step of the horizon (the half steps are where the commands are taken).
    """
    n = points.shape[0]
    feasible = np.empty(n, dtype=np.bool_)
    out = np.zeros((n, steps.shape[0], 4), dtype=np.float32)  # zero where infeasible
    for i in numba.prange(n):
        co = _coefficients(v0, points[i, 0], points[i, 1], points[i, 2], horizon)
        ok = True
        for j in range(2 * n_steps + 1):
            if not _within_limits(co, j / (2.0 * n_steps), horizon, v_max, w_max, a_max):
                ok = False
                break
        feasible[i] = ok
        if not ok:
            continue
        for j in range(steps.shape[0]):
            x, y, v, phi, _, _ = _evaluate(co, steps[j] / n_steps, horizon)
            out[i, j, 0] = x
            out[i, j, 1] = y
            out[i, j, 2] = v
            out[i, j, 3] = phi
    return feasible, out


@numba.njit(cache=True)
def spline_plan(v0, waypoint, horizon, n_steps):
    """One spline: states (n+1, 4) at the steps and commands (n, 2) = (v, w) at the half steps.

    Commands are taken mid-step because dynamics.step moves with the new speed and the old
    heading over each step; this keeps the open-loop rollout on the spline to O(dt^2).
    """
    co = _coefficients(v0, waypoint[0], waypoint[1], waypoint[2], horizon)
    states = np.empty((n_steps + 1, 4))
    controls = np.empty((n_steps, 2))
    for k in range(n_steps + 1):
        x, y, v, phi, _, _ = _evaluate(co, k / n_steps, horizon)
        states[k, 0] = x
        states[k, 1] = y
        states[k, 2] = v
        states[k, 3] = phi
    for k in range(n_steps):
        _, _, v, _, w, _ = _evaluate(co, (k + 0.5) / n_steps, horizon)
        controls[k, 0] = v
        controls[k, 1] = w
    return states, controls


def cost_steps(n_steps: int, stride: int) -> np.ndarray:
    """Step indices 0, stride, 2 stride, ... and always the last step n_steps."""
    if stride < 1:
        raise ValueError(f"cost stride must be >= 1, got {stride}")
    steps = np.arange(0, n_steps + 1, stride)
    return steps if steps[-1] == n_steps else np.append(steps, n_steps)


@dataclass(frozen=True, eq=False)
class CandidateSet:
    """The feasible candidates from one start speed: indices into the grid and their states.

    `states` (M, S, 4) float32 are robot-frame (x, y, v, phi) at the step indices `steps`.
    """

    v0: float
    index: np.ndarray
    states: np.ndarray
    steps: np.ndarray

    def __len__(self) -> int:
        return len(self.index)


def build_candidates(
    v0: float, points: np.ndarray, limits: CarLimits, horizon_s: float, n_steps: int, stride: int
) -> CandidateSet:
    """Splines from speed v0 to every point; keeps the feasible ones (arrays a stage may cache)."""
    steps = cost_steps(n_steps, stride)
    feasible, states = candidate_bank(
        float(v0),
        np.ascontiguousarray(points, dtype=np.float64),
        float(horizon_s),
        int(n_steps),
        steps.astype(np.int64),
        limits.v_max,
        limits.w_max,
        limits.a_max,
    )
    index = np.flatnonzero(feasible)
    return CandidateSet(float(v0), index, np.ascontiguousarray(states[index]), steps)


class SplineLibrary:
    """Candidate sets per start-speed bin, built on first use and kept in memory (LRU).

    The robot-frame splines do not depend on the world, so one set serves every replan whose
    speed rounds to the same bin (bin width `speed_step`).
    """

    def __init__(
        self,
        points: np.ndarray,
        limits: CarLimits = DEFAULT_LIMITS,
        horizon_s: float = GenerateConfig.horizon_s,
        n_steps: int = 120,
        stride: int = 1,
        speed_step: float = 0.02,
        max_sets: int = 32,
    ):
        if speed_step <= 0:
            raise ValueError(f"speed_step must be > 0, got {speed_step}")
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.limits, self.horizon_s, self.n_steps = limits, float(horizon_s), int(n_steps)
        self.stride, self.speed_step, self.max_sets = int(stride), float(speed_step), int(max_sets)
        self._sets: OrderedDict[int, CandidateSet] = OrderedDict()

    def speed_bin(self, v0: float) -> int:
        """Index of the bin nearest to speed v0 (clipped to [0, v_max])."""
        v = min(max(float(v0), 0.0), self.limits.v_max)
        return round(v / self.speed_step)

    def at(self, v0: float) -> CandidateSet:
        """The candidate set of the bin nearest to v0."""
        b = self.speed_bin(v0)
        if b in self._sets:
            self._sets.move_to_end(b)
            return self._sets[b]
        cs = build_candidates(
            min(b * self.speed_step, self.limits.v_max),
            self.points,
            self.limits,
            self.horizon_s,
            self.n_steps,
            self.stride,
        )
        self.add(cs)
        return cs

    def add(self, cs: CandidateSet) -> None:
        """Insert a set (e.g. loaded from a cached artifact) under its speed's bin."""
        if not np.array_equal(cs.steps, cost_steps(self.n_steps, self.stride)):
            raise ValueError("candidate set was built with other cost steps than this library's")
        self._sets[self.speed_bin(cs.v0)] = cs
        while len(self._sets) > self.max_sets:
            self._sets.popitem(last=False)
