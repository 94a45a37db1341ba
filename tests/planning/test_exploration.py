"""DART-style exploration: the robot follows near-best candidates, the label stays the expert's."""

import numpy as np
import pytest

from pipelines.dynamics import CarLimits
from pipelines.planning import Expert, ReachabilityCost
from pipelines.planning.exploration import Exploring
from pipelines.simulation.episode import run_episode
from pipelines.simulation.tasks import Task
from pipelines.world.occupancy import OccupancyMap

GOAL = np.array([7.0, 3.0])
WALL = (2.4, 2.6, 2.0, 4.0)
LIM = CarLimits()


@pytest.fixture
def wall_cost(make_value_map, distance_to_box):
    ttc = make_value_map(
        lambda x, y, v, phi: np.clip((distance_to_box(x, y, WALL) - 0.2) / 0.3 * 100.0, 0.0, 100.0),
        81,
        61,
    )
    ttr = make_value_map(
        lambda x, y, v, phi: np.hypot(x - GOAL[0], y - GOAL[1]) / LIM.v_max, 81, 61
    )
    return ReachabilityCost(ttr, ttc)


def test_an_exploring_plan_is_labelled_with_the_experts_own_choice(wall_cost):
    expert = Expert(wall_cost)
    state = np.array([1.0, 3.0, 0.3, 0.0])
    best = expert.plan(state, GOAL)
    plan = Exploring(expert, 1.0, 1.0, np.random.default_rng(0)).plan(state, GOAL)
    assert plan.label is not None and np.array_equal(plan.label.waypoint, best.waypoint)
    assert not np.array_equal(plan.waypoint, best.waypoint)
    assert plan.cost <= 2.0 * best.cost  # within the slack of the best: (1 + 1.0) x


def test_without_exploration_the_expert_plans_alone(wall_cost):
    expert = Expert(wall_cost)
    state = np.array([1.0, 3.0, 0.3, 0.0])
    plan = Exploring(expert, 0.0, 1.0, np.random.default_rng(0)).plan(state, GOAL)
    assert plan.label is None
    assert np.array_equal(plan.waypoint, expert.plan(state, GOAL).waypoint)


def test_an_exploring_episode_records_the_labels_and_still_reaches_the_goal(wall_cost):
    occupied = np.zeros((60, 80), bool)
    occupied[20:40, 24:26] = True  # the wall of the TTC map
    occupancy = OccupancyMap(occupied, 0.1, (0.0, 0.0), robot_radius=0.0, name="room")
    task = Task("t", "room", (1.0, 3.0, 0.0), tuple(GOAL))
    explorer = Exploring(Expert(wall_cost), 0.5, 1.0, np.random.default_rng(1))
    seen = []
    result = run_episode(
        explorer,
        occupancy,
        task,
        replan_steps=10,
        on_replan=lambda step, state, plan: seen.append(plan),
    )
    assert result.outcome == "success"
    recorded = [r["waypoint"] for r in result.replans]
    assert all(np.allclose(w, (p.label or p).waypoint) for w, p in zip(recorded, seen, strict=True))
    explored = [p for p in seen if p.label is not None]
    assert explored and any(not np.allclose(p.waypoint, p.label.waypoint) for p in explored)
