"""The closed-loop episode runner: any planner, replanning every few steps, until it ends."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numba
import numpy as np

from pipelines.config import GenerateConfig
from pipelines.dynamics import DT, CarLimits, Disturbance, Plan, rollout, wrap_angle
from pipelines.simulation.tasks import Task, validate_task
from pipelines.world.occupancy import OccupancyMap

OUTCOMES = ("success", "collision", "timeout")
LIMITS = CarLimits()


class Planner(Protocol):
    """Anything that maps the car state (x, y, v, phi) and the world-frame goal (x, y) to a Plan."""

    def plan(self, state: np.ndarray, goal_xy: np.ndarray) -> Plan: ...


@dataclass
class EpisodeResult:
    """One closed-loop run, cut at its last step T: states (T + 1, 4), applied controls (T, 2).

    replans holds one dict per planner call: step (index into states), state (4,), waypoint (3,)
    or None, and controls (n, 2) applied until the next replan (n < replan_steps at the end).
    """

    task: Task
    outcome: str
    time_s: float
    states: np.ndarray
    controls: np.ndarray
    min_obstacle_distance_m: float
    replans: list[dict] = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-safe form (lists and floats)."""
        return {
            "task": self.task.to_dict(),
            "outcome": self.outcome,
            "time_s": float(self.time_s),
            "states": self.states.tolist(),
            "controls": self.controls.tolist(),
            "min_obstacle_distance_m": float(self.min_obstacle_distance_m),
            "replans": [_replan_to_dict(r) for r in self.replans],
        }

    @classmethod
    def from_dict(cls, d: dict) -> EpisodeResult:
        """Inverse of to_dict."""
        if d.get("outcome") not in OUTCOMES:
            raise ValueError(
                f"episode result: outcome must be one of {OUTCOMES}, got {d.get('outcome')!r}"
            )
        return cls(
            Task.from_dict(d["task"]),
            d["outcome"],
            float(d["time_s"]),
            np.asarray(d["states"], float).reshape(-1, 4),
            np.asarray(d["controls"], float).reshape(-1, 2),
            float(d["min_obstacle_distance_m"]),
            [_replan_from_dict(r) for r in d["replans"]],
        )


def _replan_to_dict(r: dict) -> dict:
    waypoint = None if r["waypoint"] is None else np.asarray(r["waypoint"], float).tolist()
    return {
        "step": int(r["step"]),
        "state": np.asarray(r["state"], float).tolist(),
        "waypoint": waypoint,
        "controls": np.asarray(r["controls"], float).tolist(),
    }


def _replan_from_dict(r: dict) -> dict:
    waypoint = None if r["waypoint"] is None else np.asarray(r["waypoint"], float)
    return {
        "step": int(r["step"]),
        "state": np.asarray(r["state"], float),
        "waypoint": waypoint,
        "controls": np.asarray(r["controls"], float).reshape(-1, 2),
    }


def run_episode(
    planner: Planner,
    map: OccupancyMap,
    task: Task,
    replan_steps: int = 30,
    max_time_s: float = GenerateConfig.episode_s,
    goal_radius: float = GenerateConfig.goal_radius,
    dt: float = DT,
    limits: CarLimits = LIMITS,
    noise: Disturbance | None = None,
    seed: int = 0,
    on_replan: Callable[[int, np.ndarray, Plan], None] | None = None,
) -> EpisodeResult:
    """Drive the task's start under the planner, replanning every replan_steps steps.

    Collision: the robot centre leaves the free (dilated) space or the map at a step. Success: the
    geodesic distance to the goal is <= goal_radius (see goal_distance). Timeout at max_time_s.
    `noise` adds a random per-step disturbance within its bounds (seeded by `seed`).
    on_replan(step, state, plan) is called after each planner call, before the plan runs.
    """
    validate_task(map, task)
    if replan_steps < 1:
        raise ValueError(f"task {task.task_id}: replan_steps must be >= 1, got {replan_steps}")
    goal = np.asarray(task.goal, float)
    max_steps = round(max_time_s / dt)
    rng = np.random.default_rng(seed)
    to_goal = goal_metric(map, goal)
    state = task.start_state()
    states, controls, replans = [state[None]], [], []
    step = 0
    outcome = "success" if to_goal(state[None, :2])[0] <= goal_radius else None
    while outcome is None and step < max_steps:
        plan = planner.plan(state.copy(), goal.copy())
        if on_replan is not None:
            on_replan(step, state.copy(), plan)
        seg, applied = _execute(
            plan, state, min(replan_steps, max_steps - step), dt, limits, noise, rng
        )
        keep, outcome = _first_terminal(map, to_goal, goal_radius, seg[1:])
        replans.append(
            {
                "step": step,
                "state": state.copy(),
                "waypoint": _waypoint(plan),
                "controls": applied[:keep].copy(),
            }
        )
        states.append(seg[1 : keep + 1])
        controls.append(applied[:keep])
        step, state = step + keep, seg[keep]
    return _result(map, task, outcome or "timeout", step * dt, states, controls, replans)


def _result(map, task, outcome, time_s, states, controls, replans) -> EpisodeResult:
    """The episode's record from its pieces, with its minimum distance to obstacles."""
    states = np.concatenate(states)
    controls = np.concatenate(controls) if controls else np.zeros((0, 2))
    clearance = float(map.distance_to_obstacles(states[:, :2]).min())
    return EpisodeResult(task, outcome, time_s, states, controls, clearance, replans)


def goal_distance(map: OccupancyMap, goal: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Geodesic distance (m) from points to the goal; see goal_metric."""
    return goal_metric(map, goal)(xy)


def goal_metric(map: OccupancyMap, goal: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Points -> geodesic distance to the goal, bilinear in the fast-marched grid.

    Where a neighbouring cell is blocked (inf) it falls back to the nearest cell's value, the map's
    own `geodesic_at`; inf in obstacles and outside the map.
    """
    grid = map.geodesic_distance(goal)
    finite = np.where(np.isfinite(grid), grid, np.nan)  # NaN marks the corners to fall back at

    def distance(xy: np.ndarray) -> np.ndarray:
        smooth = map.sample(finite, xy, outside=np.inf)
        nearest = map.geodesic_at(goal, xy)
        return np.where(np.isnan(smooth) | ~np.isfinite(nearest), nearest, smooth)

    return distance


def _first_terminal(map: OccupancyMap, to_goal, goal_radius, seg_states) -> tuple[int, str | None]:
    """Steps of the segment to keep and the outcome of its first collision or success, else None."""
    xy = seg_states[:, :2]
    collided = ~map.is_free(xy)
    arrived = to_goal(xy) <= goal_radius
    hits = np.flatnonzero(collided | arrived)
    if hits.size == 0:
        return len(seg_states), None
    first = hits[0]
    return first + 1, "collision" if collided[first] else "success"


def _waypoint(plan) -> np.ndarray | None:
    """The waypoint a replan records: the expert's own (its `label`) where the plan explores."""
    plan = getattr(plan, "label", None) or plan
    return None if plan.waypoint is None else np.asarray(plan.waypoint, float).reshape(3).copy()


def _execute(plan, state, n_steps, dt, limits: CarLimits, noise: Disturbance | None, rng):
    """Run the plan n_steps from state (dynamics.rollout, or the disturbed variant)."""
    u_ref, x_ref, gains = _plan_arrays(plan)
    args = (dt, limits.v_max, limits.w_max, limits.a_max)
    if noise is None or noise.is_none:
        return rollout(state, u_ref, x_ref, gains, n_steps, *args)
    return rollout_disturbed(
        state, u_ref, x_ref, gains, draw_disturbance(noise, n_steps, rng), *args
    )


def _plan_arrays(plan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The plan's arrays as contiguous float64, shapes checked (K, 2), (K, 3|0), (K, 2, 3|0)."""
    u_ref = np.ascontiguousarray(plan.u_ref, dtype=np.float64)
    x_ref = np.ascontiguousarray(plan.x_ref, dtype=np.float64)
    gains = np.ascontiguousarray(plan.gains, dtype=np.float64)
    k = u_ref.shape[0] if u_ref.ndim == 2 else 0
    m = x_ref.shape[1] if x_ref.ndim == 2 else -1
    if (
        k == 0
        or u_ref.shape[1] != 2
        or m not in (0, 3)
        or x_ref.shape[0] != k
        or gains.shape != (k, 2, m)
    ):
        raise ValueError(
            f"plan: expected u_ref (K, 2), x_ref (K, 3) or (K, 0) and gains (K, 2, 3) or "
            f"(K, 2, 0) with K >= 1, got {u_ref.shape}, {x_ref.shape}, {gains.shape}"
        )
    return u_ref, x_ref, gains


def draw_disturbance(noise: Disturbance, n_steps: int, rng) -> np.ndarray:
    """(n_steps, 3) rates: (dx, dy) uniform in the disc of radius noise.xy, dphi in +-noise.phi."""
    u = rng.random((n_steps, 3))
    r = noise.xy * np.sqrt(u[:, 0])
    a = 2.0 * math.pi * u[:, 1]
    return np.column_stack([r * np.cos(a), r * np.sin(a), noise.phi * (2.0 * u[:, 2] - 1.0)])


@numba.njit(cache=True)
def rollout_disturbed(state0, u_ref, x_ref, gains, disturbance, dt, v_max, w_max, a_max):
    """dynamics.rollout plus a disturbance rate (dx, dy, dphi) at each step, one row per step."""
    n_steps = disturbance.shape[0]
    states = np.empty((n_steps + 1, 4))
    applied = np.empty((n_steps, 2))
    states[0] = state0
    for k in range(n_steps):
        j = min(k, u_ref.shape[0] - 1)
        # one undisturbed step of the shared kernel keeps the feedback law in one place
        nxt, app = rollout(
            states[k],
            u_ref[j : j + 1],
            x_ref[j : j + 1],
            gains[j : j + 1],
            1,
            dt,
            v_max,
            w_max,
            a_max,
        )
        states[k + 1, 0] = nxt[1, 0] + disturbance[k, 0] * dt
        states[k + 1, 1] = nxt[1, 1] + disturbance[k, 1] * dt
        states[k + 1, 2] = nxt[1, 2]
        states[k + 1, 3] = wrap_angle(nxt[1, 3] + disturbance[k, 2] * dt)
        applied[k] = app[0]
    return states, applied
