"""Trained networks as planners: WayPtNav (a waypoint, tracked by LQR) and end-to-end (controls)."""

from __future__ import annotations

import numpy as np
import torch

from pipelines.dynamics import Plan, to_robot_frame
from pipelines.planning.expert import Expert


class NetworkAgent:
    """Renders the current view and asks the network; remembers the turn rate it last commanded."""

    def __init__(self, model, renderer, replan_steps: int):
        self.model = model
        self.renderer = renderer
        self.replan_steps = replan_steps
        self._w = 0.0

    def predict(self, state: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        """The network's output for the current image, goal and speeds."""
        image = self.renderer.render(state[0], state[1], state[3])
        goal = to_robot_frame(state[None], goal_xy)[0]
        with torch.no_grad():
            out = self.model.predict(
                torch.from_numpy(image[None]),
                torch.tensor(goal[None], dtype=torch.float32),
                torch.tensor([[state[2], self._w]], dtype=torch.float32),
            )
        return out[0].cpu().numpy().astype(np.float64)

    def _remember(self, plan: Plan) -> Plan:
        """Keep the turn rate commanded at the end of this control horizon for the next query."""
        self._w = float(plan.u_ref[min(self.replan_steps, len(plan.u_ref)) - 1, 1])
        return plan


class WaypointAgent(NetworkAgent):
    """WayPtNav: the predicted waypoint is snapped to the nearest feasible grid one and tracked."""

    def __init__(self, model, renderer, replan_steps: int, expert: Expert):
        super().__init__(model, renderer, replan_steps)
        self.expert = expert

    def plan(self, state: np.ndarray, goal_xy: np.ndarray) -> Plan:
        """Plan toward the network's waypoint."""
        waypoint = self.predict(state, goal_xy)
        try:
            snapped = self.expert.snap(waypoint, float(state[2]))
        except ValueError:
            return self._remember(self.expert.stop_plan(state))
        return self._remember(self.expert.track(state, snapped))


class ControlAgent(NetworkAgent):
    """End-to-end: the predicted (v, w) commands are applied open loop."""

    def plan(self, state: np.ndarray, goal_xy: np.ndarray) -> Plan:
        """Plan the network's controls."""
        return self._remember(Plan.open_loop(self.predict(state, goal_xy)))
