"""DART-style data collection: the expert labels every state, a perturbed plan drives the robot.

Imitation learned only from the expert's own states never sees the states a learner's small
errors lead to (Ross et al. 2011; Laskey et al., DART, 2017). With probability `p` at a replan,
the robot instead follows a random candidate whose cost is within `slack` (relative) of the best:
a plan the expert's cost calls nearly as good, so it stays safe, yet it leaves the expert's path.
The sample's label is still the expert's own choice from the state reached.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pipelines.planning.expert import Expert, Plan


@dataclasses.dataclass
class Exploring:
    """A planner that returns the expert's plan, or with probability p an exploring one whose
    `label` is the expert's plan."""

    expert: Expert
    p: float
    slack: float
    rng: np.random.Generator

    def plan(self, state, goal_xy) -> Plan:
        """The expert's plan, or a near-optimal random candidate's labelled with it."""
        state = np.asarray(state, dtype=np.float64)
        waypoints, costs = self.expert.scores(state, goal_xy)
        if len(costs) == 0:
            return self.expert.stop_plan(state)
        best = int(np.argmin(costs))
        chosen = self.expert.track(state, waypoints[best], float(costs[best]))
        if self.rng.random() >= self.p:
            return chosen
        near = np.flatnonzero(costs <= costs[best] + self.slack * abs(costs[best]))
        pick = int(near[self.rng.integers(near.size)])
        explored = self.expert.track(state, waypoints[pick], float(costs[pick]))
        return dataclasses.replace(explored, label=chosen)
