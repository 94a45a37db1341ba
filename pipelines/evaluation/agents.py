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


class ScriptedNetwork:
    """A TorchScript export (`reachnav export`) behind the trained network's predict interface."""

    def __init__(self, module, head: str):
        self.module = module
        self.config = ModelHead(head)

    def predict(self, image, goal, speed):
        """Decoded outputs for uint8 images (B, H, W, 3), goals (B, 2) and speeds (B, 2)."""
        return self.module(image, goal, speed)


class ModelHead:
    """The one config field an agent reads from a network: its head."""

    def __init__(self, head: str):
        self.head = head


def load_network(path):
    """A model.pt from `reachnav train`, or its TorchScript export; ValueError when neither."""
    import json

    from pipelines.learning.training import load_exported

    if not _is_torchscript(path):
        return load_exported(path)
    extra = {"reachnav.json": ""}
    module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra).eval()
    try:
        head = json.loads(extra["reachnav.json"])["head"]
    except (ValueError, KeyError, TypeError):
        raise ValueError("a TorchScript file without reachnav's metadata (reachnav.json)") from None
    if head not in ("wayptnav", "e2e"):
        raise ValueError(f"a TorchScript export of an unknown head {head!r}")
    return ScriptedNetwork(module, head)


def _is_torchscript(path) -> bool:
    """Whether a file is a TorchScript archive (it holds code/ beside the data)."""
    import zipfile

    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as archive:
        return any("/code/" in name for name in archive.namelist())
