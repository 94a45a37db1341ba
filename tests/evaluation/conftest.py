"""Synthetic episodes for the evaluation tests."""

import numpy as np
import pytest

DT = 0.05


def make_episode(
    task_id, outcome="success", time_s=10.0, speeds=(0.0, 0.1, 0.2), min_dist=0.5, y=0.0
):
    """A straight-line episode along +x at height y driven with the given speed profile."""
    v = np.asarray(speeds, dtype=float)
    x = np.concatenate([[0.0], np.cumsum(v[1:]) * DT])
    states = np.stack([x, np.full_like(x, y), v, np.zeros_like(x)], axis=1)
    controls = np.stack([v[1:], np.zeros(len(v) - 1)], axis=1)
    return {
        "task": {
            "task_id": task_id,
            "building": "synthetic",
            "start": [0.0, y, 0.0],
            "goal": [float(x[-1]), y],
        },
        "outcome": outcome,
        "time_s": time_s,
        "states": states.tolist(),
        "controls": controls.tolist(),
        "min_obstacle_distance_m": min_dist,
        "replans": [{"step": 0, "state": states[0].tolist(), "waypoint": None}],
    }


@pytest.fixture
def episode():
    """The episode factory."""
    return make_episode


@pytest.fixture
def three_agents():
    """Agents A, B, C over tasks 0-4; only tasks 2 and 3 are solved by all three.

    Each episode's speed ramps at a constant rate (its acceleration, m/s^2) with no jerk.
    """

    def ramp(acc, n=41):
        return np.arange(n) * acc * DT

    spec = {  # task: (outcome, time_s, acceleration)
        "A": {
            0: ("success", 10, 0.1),
            1: ("success", 20, 0.1),
            2: ("success", 30, 0.1),
            3: ("success", 40, 0.3),
            4: ("collision", 5, 0.4),
        },
        "B": {
            0: ("timeout", 80, 0.2),
            1: ("success", 22, 0.2),
            2: ("success", 31, 0.2),
            3: ("success", 45, 0.2),
            4: ("success", 50, 0.2),
        },
        "C": {
            0: ("success", 11, 0.1),
            1: ("collision", 3, 0.1),
            2: ("success", 29, 0.05),
            3: ("success", 41, 0.15),
            4: ("timeout", 80, 0.1),
        },
    }
    return {
        agent: [make_episode(t, o, s, ramp(a)) for t, (o, s, a) in tasks.items()]
        for agent, tasks in spec.items()
    }
