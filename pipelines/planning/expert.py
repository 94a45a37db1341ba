"""The MPC expert: pick the least-cost feasible spline to a grid waypoint and track it with LQR."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipelines import dynamics
from pipelines.config import GenerateConfig
from pipelines.dynamics import DT, CarLimits, rollout
from pipelines.planning.lqr import tracking_gains
from pipelines.planning.splines import CandidateSet, SplineLibrary, spline_plan
from pipelines.planning.waypoints import WaypointGrid

DEFAULT_LIMITS = CarLimits()
DEFAULT_COST_STRIDE = 4  # cost on every 4th step (0.2 s); see bench/bench_planning.py


@dataclass(frozen=True, eq=False)
class Plan(dynamics.Plan):
    """A dynamics.Plan and what it aims at: `trajectory` (K + 1, 4), the planned world states
    (x, y, v, phi), and `cost`, the chosen candidate's cost. x_ref and gains are world-frame; a
    stop plan is open loop (x_ref (K, 0), gains (K, 2, 0)) with waypoint None. `label` is the
    expert's own plan where this one explores (planning.exploration), else None.
    """

    trajectory: np.ndarray | None = None
    cost: float = float("nan")
    label: Plan | None = None


class Expert:
    """Receding-horizon planner over a waypoint grid with a ReachabilityCost or HeuristicCost.

    `cost_stride` > 1 scores candidates on every stride-th step of the horizon (plus the last);
    the chosen spline itself is always planned and tracked at full resolution.
    """

    def __init__(
        self,
        cost,
        limits: CarLimits = DEFAULT_LIMITS,
        grid: WaypointGrid | None = None,
        horizon_s: float = GenerateConfig.horizon_s,
        dt: float = DT,
        cost_stride: int = DEFAULT_COST_STRIDE,
        speed_step: float = 0.02,
        library: SplineLibrary | None = None,
    ):
        self.cost = cost
        self.limits = limits
        self.grid = WaypointGrid.default() if grid is None else grid
        self.horizon_s, self.dt = float(horizon_s), float(dt)
        self.n_steps = round(horizon_s / dt)
        if abs(self.n_steps * dt - horizon_s) > 1e-9:
            raise ValueError(f"horizon {horizon_s} s is not a whole number of {dt} s steps")
        self.library = library or SplineLibrary(
            self.grid.points, limits, horizon_s, self.n_steps, cost_stride, speed_step
        )

    def set_goal(self, goal_xy, ttr=None) -> None:
        """Plan for a new goal from now on (a ReachabilityCost needs that goal's TTR)."""
        self.cost = self.cost.with_goal(goal_xy, ttr)

    def candidates(self, v0: float) -> CandidateSet:
        """The feasible candidates from speed v0 (its speed bin)."""
        return self.library.at(v0)

    def scores(self, state, goal_xy) -> tuple[np.ndarray, np.ndarray]:
        """The feasible robot-frame waypoints from state (x, y, v, phi) (N, 3) and their costs."""
        self.cost = self.cost.for_goal(goal_xy)
        cs = self.candidates(state[2])
        if len(cs) == 0:
            return np.zeros((0, 3)), np.zeros(0)
        pose = np.array([state[0], state[1], state[3]], dtype=np.float64)
        return self.grid.points[cs.index], self.cost.evaluate(cs.states, pose)

    def choose(self, state, goal_xy) -> tuple[np.ndarray | None, float]:
        """The least-cost feasible robot-frame waypoint from state (x, y, v, phi), and its cost."""
        waypoints, costs = self.scores(state, goal_xy)
        if len(costs) == 0:
            return None, float("nan")
        best = int(np.argmin(costs))
        return waypoints[best].copy(), float(costs[best])

    def plan(self, state, goal_xy) -> Plan:
        """Plan from (x, y, v, phi) toward goal_xy (world); a stop plan if nothing is feasible."""
        state = np.asarray(state, dtype=np.float64)
        waypoint, cost = self.choose(state, goal_xy)
        if waypoint is None:
            return self.stop_plan(state)
        return self.track(state, waypoint, cost)

    def track(self, state, waypoint, cost: float = float("nan")) -> Plan:
        """Spline from the exact current speed to a robot-frame waypoint, with LQR gains."""
        state = np.asarray(state, dtype=np.float64)
        waypoint = np.asarray(waypoint, dtype=np.float64)
        v0 = min(max(float(state[2]), 0.0), self.limits.v_max)
        local, u_ref = spline_plan(v0, waypoint, self.horizon_s, self.n_steps)
        world = to_world(local, state)
        x_ref = np.ascontiguousarray(world[:-1][:, [0, 1, 3]])
        gains = tracking_gains(x_ref, u_ref, self.dt)
        return Plan(u_ref, x_ref, gains, waypoint, world, cost)

    def snap(self, waypoint, v0: float) -> np.ndarray:
        """The feasible grid waypoint (from speed v0) nearest to a predicted one."""
        mask = np.zeros(len(self.grid), dtype=bool)
        mask[self.candidates(v0).index] = True
        if not mask.any():
            raise ValueError(f"no feasible waypoint from speed {v0:.3f} m/s")
        return self.grid.nearest(waypoint, mask)

    def stop_plan(self, state) -> Plan:
        """Brake to a standstill, heading held (open loop)."""
        k = self.n_steps
        u_ref = np.zeros((k, 2))
        lim = self.limits
        traj, _ = rollout(
            np.asarray(state, np.float64),
            u_ref,
            np.zeros((k, 0)),
            np.zeros((k, 2, 0)),
            k,
            self.dt,
            lim.v_max,
            lim.w_max,
            lim.a_max,
        )
        return Plan(u_ref, np.zeros((k, 0)), np.zeros((k, 2, 0)), None, traj)


def to_world(local: np.ndarray, state) -> np.ndarray:
    """Robot-frame states (N, 4: x, y, v, phi) of a robot at (x, y, v, phi) in the world frame."""
    c, s = np.cos(state[3]), np.sin(state[3])
    out = np.empty_like(local)
    out[:, 0] = state[0] + c * local[:, 0] - s * local[:, 1]
    out[:, 1] = state[1] + s * local[:, 0] + c * local[:, 1]
    out[:, 2] = local[:, 2]
    out[:, 3] = (state[3] + local[:, 3] + np.pi) % (2.0 * np.pi) - np.pi
    return out
