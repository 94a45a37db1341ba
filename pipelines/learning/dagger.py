"""DAgger (Ross, Gordon and Bagnell, AISTATS 2011): the expert labels the states a policy visits.

A trained network drives a training task in closed loop (at a share `beta` of the replans the
expert's own plan is followed instead); at every replan the expert plans from the state reached,
and its waypoint and controls become the label of that state. States the expert cannot plan
from are not labelled and are counted: outside the task's TTR window (the value map's x, y grid)
or in collision (the map's dilated obstacles, or where the TTC map is zero). At the replans where
the network's plan is followed, the gap between its velocity and that of the expert's plan from
the same state is recorded per simulation step (the measurement a disturbance bound is taken from).
With `label_every` n > 1 the expert is asked at every n-th replan only (the others are skipped,
and the policy drives after them).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from pipelines.dynamics import DT, CarLimits
from pipelines.samples import episode_samples
from pipelines.simulation.episode import EpisodeResult, _execute, run_episode

OUTSIDE_WINDOW = "outside_window"
COLLISION = "collision"
SKIPPED = "skipped"  # a replan between two labelled ones (label_every > 1): not asked
POLICY, EXPERT = 0, 1  # who drove the robot after a replan (the `driver` of a label)
GAP_COMPONENTS = ("vx", "vy", "w")  # m/s, m/s, rad/s: world-frame velocity and heading rate


@dataclass
class Relabelled:
    """A closed-loop run and, per replan, the expert's label from its state (or why there is none).

    labels[i] belongs to result.replans[i]: `state` (4,), `reason` (None when labelled), `driver`
    (POLICY or EXPERT), the expert's `waypoint` (3,) or None (a stop plan) and `controls` (K, 2).
    gaps (n, 3): per step of the network's replans, its plan's velocity minus the expert's.
    """

    result: EpisodeResult
    labels: list[dict]
    gaps: np.ndarray

    @property
    def labelled(self) -> list[int]:
        """Indices of the replans that carry a label."""
        return [i for i, lab in enumerate(self.labels) if lab["reason"] is None]

    @property
    def unlabelled(self) -> dict[str, int]:
        """How many replan states the expert could not label, by reason."""
        counts = Counter(lab["reason"] for lab in self.labels)
        return {OUTSIDE_WINDOW: counts[OUTSIDE_WINDOW], COLLISION: counts[COLLISION]}

    @property
    def skipped(self) -> int:
        """How many replans were not asked for a label (label_every > 1)."""
        return sum(lab["reason"] == SKIPPED for lab in self.labels)


def unlabelled_reason(expert, occupancy, state: np.ndarray) -> str | None:
    """Why the expert cannot label a state (OUTSIDE_WINDOW, COLLISION), or None when it can.

    An expert without value maps (HeuristicCost) plans anywhere in the map: only collisions count.
    """
    if not occupancy.is_free(np.asarray(state[None, :2], float))[0]:
        return COLLISION
    ttr = getattr(expert.cost, "ttr", None)
    if ttr is None:
        return None
    if not ttr.grid.contains_xy(state[:2]):
        return OUTSIDE_WINDOW
    if expert.cost.ttc.interpolate(state[None])[0] <= 0.0:
        return COLLISION
    return None


@dataclass
class MixedPlanner:
    """The policy's plan, or at a share beta of replans the expert's; labels the state of every
    label_every-th replan (the policy drives after the others)."""

    policy: object
    expert: object
    occupancy: object
    beta: float
    rng: np.random.Generator
    label_steps: int  # the controls a label holds (the dataset's K)
    gap_steps: int  # steps of a replan interval over which velocities are compared
    limits: CarLimits
    label_every: int = 1
    labels: list = field(default_factory=list)
    gaps: list = field(default_factory=list)

    def plan(self, state, goal_xy):
        """The plan to follow from state; records the expert's label of the state."""
        state = np.asarray(state, np.float64)
        due = len(self.labels) % self.label_every == 0
        reason = unlabelled_reason(self.expert, self.occupancy, state) if due else SKIPPED
        draw = self.rng.random()  # drawn at every replan: the stream does not depend on reasons
        label = self.expert.plan(state, goal_xy) if reason is None else None
        if label is not None and draw < self.beta:
            _remember(self.policy, label)
            self._record(state, reason, EXPERT, label)
            return label
        plan = self.policy.plan(state, goal_xy)
        if label is not None:
            self.gaps.append(self._velocities(plan, state) - self._velocities(label, state))
        self._record(state, reason, POLICY, label)
        return plan

    def _record(self, state, reason, driver, label) -> None:
        """One replan's label: the expert's waypoint and its controls over label_steps."""
        entry = {"state": state.copy(), "reason": reason, "driver": driver}
        if label is not None:
            _, applied = _execute(label, state, self.label_steps, DT, self.limits, None, None)
            waypoint = None if label.waypoint is None else np.asarray(label.waypoint, float)
            entry.update(waypoint=waypoint, controls=applied)
        self.labels.append(entry)

    def _velocities(self, plan, state) -> np.ndarray:
        """(gap_steps, 3) world-frame vx, vy (m/s) and heading rate (rad/s) of a plan from state."""
        states, applied = _execute(plan, state, self.gap_steps, DT, self.limits, None, None)
        return np.column_stack([np.diff(states[:, :2], axis=0) / DT, applied[:, 1]])


def _remember(policy, plan) -> None:
    """Let a network agent see the turn rate the expert's plan commanded, as if it were its own
    (its next query's speed input); other planners keep nothing."""
    remember = getattr(policy, "_remember", None)
    if remember is not None:
        remember(plan)


def relabel_episode(
    policy,
    expert,
    occupancy,
    task,
    *,
    beta: float,
    seed: int,
    replan_steps: int,
    label_steps: int,
    max_time_s: float,
    goal_radius: float,
    limits: CarLimits,
    label_every: int = 1,
) -> Relabelled:
    """Drive one task under the policy (the expert at a beta share of replans), labelling the
    states of every label_every-th replan."""
    mixed = MixedPlanner(
        policy,
        expert,
        occupancy,
        beta,
        np.random.default_rng([seed, 2]),
        label_steps,
        replan_steps,
        limits,
        label_every,
    )
    result = run_episode(
        mixed,
        occupancy,
        task,
        replan_steps=replan_steps,
        max_time_s=max_time_s,
        goal_radius=goal_radius,
        limits=limits,
        seed=seed,
    )
    gaps = np.concatenate(mixed.gaps) if mixed.gaps else np.zeros((0, 3))
    return Relabelled(result, mixed.labels, gaps)


def labelled_samples(run: Relabelled, renderer, k: int, episode_id: int) -> dict | None:
    """The run's labelled replans as samples in the generate stage's schema (None if none):
    the inputs as the robot saw them, the expert's waypoint and controls as the labels."""
    rows = run.labelled
    if not rows:
        return None
    samples = episode_samples(run.result, renderer, k, episode_id, rows)
    labels = [run.labels[i] for i in rows]
    samples["waypoint"] = np.array(
        [np.zeros(3) if lab["waypoint"] is None else lab["waypoint"] for lab in labels], np.float32
    )
    samples["controls"] = np.stack([lab["controls"] for lab in labels]).astype(np.float32)
    return samples


def gap_percentiles(gaps: np.ndarray, qs=(50, 90, 95)) -> dict:
    """Percentiles of the per-step velocity gaps: |vx|, |vy|, |(vx, vy)| (m/s) and |w| (rad/s)."""
    gaps = np.asarray(gaps, float).reshape(-1, 3)
    parts = {
        "vx_abs_m_s": np.abs(gaps[:, 0]),
        "vy_abs_m_s": np.abs(gaps[:, 1]),
        "xy_norm_m_s": np.hypot(gaps[:, 0], gaps[:, 1]),
        "w_abs_rad_s": np.abs(gaps[:, 2]),
    }
    out = {"steps": int(len(gaps))}
    for name, values in parts.items():
        out[name] = {f"p{q}": float(np.percentile(values, q)) if len(values) else None for q in qs}
    return out
