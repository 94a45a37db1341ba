"""DAgger: the expert labels each state a policy visits; what it cannot label is counted."""

from types import SimpleNamespace

import numpy as np
import pytest

from pipelines.dynamics import DT, CarLimits, Plan, rollout
from pipelines.learning.dagger import (
    COLLISION,
    EXPERT,
    OUTSIDE_WINDOW,
    POLICY,
    SKIPPED,
    gap_percentiles,
    labelled_samples,
    relabel_episode,
)
from pipelines.planning import Expert, ReachabilityCost
from pipelines.reachability import StateGrid, ValueFunction
from pipelines.samples import episode_samples
from pipelines.simulation.episode import run_episode
from pipelines.simulation.tasks import Task
from pipelines.world.occupancy import OccupancyMap

LIM = CarLimits()
GOAL = (6.0, 3.0)
ROOM = np.zeros((120, 160), bool)  # 8 m x 6 m at 0.05 m, border walls
ROOM[0], ROOM[-1], ROOM[:, 0], ROOM[:, -1] = True, True, True, True
WINDOW_Y = 1.5  # the TTR window covers y >= 1.5 m only


def value_function(fn, lo, hi, shape) -> ValueFunction:
    """A value map with values fn(x, y, v, phi) at the nodes of a grid."""
    grid = StateGrid(lo, hi, shape)
    nodes = np.meshgrid(*grid.axes, indexing="ij")
    return ValueFunction(grid, np.broadcast_to(fn(*nodes), shape).astype(np.float32))


@pytest.fixture(scope="module")
def occupancy():
    return OccupancyMap(ROOM, 0.05, name="room")


def make_expert() -> Expert:
    """A reachability expert: open-space TTR on a window above y = 1.5, TTC zero at the walls."""
    ttr = value_function(
        lambda x, y, v, phi: np.hypot(x - GOAL[0], y - GOAL[1]) / LIM.v_max,
        (0.0, WINDOW_Y, -0.1, -np.pi),
        (8.0, 6.0, 0.7, np.pi),
        (81, 46, 9, 24),
    )
    ttc = value_function(
        lambda x, y, v, phi: np.clip((np.minimum.reduce([x, 8 - x, y, 6 - y]) - 0.2) * 300, 0, 100),
        (0.0, 0.0, -0.1, -np.pi),
        (8.0, 6.0, 0.7, np.pi),
        (81, 61, 9, 24),
    )
    return Expert(ReachabilityCost(ttr, ttc))


class Straight:
    """A policy that drives straight on at 0.3 m/s, open loop."""

    def plan(self, state, goal_xy):
        return Plan.open_loop(np.tile([0.3, 0.0], (20, 1)))


def relabel(policy, occupancy, task, beta=0.0, seed=0, label_every=1):
    return relabel_episode(
        policy,
        make_expert(),
        occupancy,
        task,
        beta=beta,
        seed=seed,
        replan_steps=10,
        label_steps=30,
        max_time_s=20.0,
        goal_radius=0.3,
        limits=LIM,
        label_every=label_every,
    )


DOWN = Task("down", "room", (1.5, 2.6, -np.pi / 2), GOAL)  # drives out of the window, then a wall


def test_a_labelled_state_holds_the_expert_waypoint_and_controls_from_that_state(occupancy):
    run = relabel(Straight(), occupancy, DOWN)
    assert run.labelled, "the run starts inside the window"
    fresh = make_expert()  # a direct call of another expert on the same maps
    renderer = SimpleNamespace(
        spec=SimpleNamespace(height=4, width=4),
        render=lambda x, y, phi: np.zeros((4, 4, 3), np.uint8),
    )
    samples = labelled_samples(run, renderer, 30, episode_id=7)
    assert len(samples["waypoint"]) == len(run.labelled)
    for row, i in enumerate(run.labelled):
        state = run.result.replans[i]["state"]
        assert np.array_equal(run.labels[i]["state"], state)
        plan = fresh.plan(state, np.array(GOAL))
        _, controls = rollout(
            state, plan.u_ref, plan.x_ref, plan.gains, 30, DT, LIM.v_max, LIM.w_max, LIM.a_max
        )
        assert np.array_equal(samples["waypoint"][row], plan.waypoint.astype(np.float32))
        assert np.array_equal(samples["controls"][row], controls.astype(np.float32))
        assert np.array_equal(samples["state"][row], state.astype(np.float32))
        assert run.labels[i]["driver"] == POLICY
    assert (samples["episode"] == 7).all()


def test_a_state_outside_the_window_is_not_labelled_and_is_counted(occupancy):
    run = relabel(Straight(), occupancy, DOWN)
    states = np.array([r["state"] for r in run.result.replans])
    outside = states[:, 1] < WINDOW_Y
    assert run.result.outcome == "collision" and outside.sum() >= 3 and (~outside).sum() >= 3
    assert run.unlabelled == {OUTSIDE_WINDOW: int(outside.sum()), COLLISION: 0}
    assert run.labelled == list(np.flatnonzero(~outside))
    assert all(run.labels[i]["reason"] == OUTSIDE_WINDOW for i in np.flatnonzero(outside))
    # the velocity gaps are measured at the labelled replans only, over a replan interval each
    assert run.gaps.shape == (10 * len(run.labelled), 3)


def test_labelling_every_other_replan_keeps_the_labels_of_those_replans_and_counts_the_rest(
    occupancy,
):
    every = relabel(Straight(), occupancy, DOWN)
    other = relabel(Straight(), occupancy, DOWN, label_every=2)
    assert np.array_equal(every.result.states, other.result.states)  # the policy drives alike
    inside = set(every.labelled)
    assert other.labelled == [i for i in range(0, len(other.labels), 2) if i in inside]
    assert all(other.labels[i]["reason"] == SKIPPED for i in range(1, len(other.labels), 2))
    assert other.skipped == len(other.labels) // 2
    outside_asked = sum(i % 2 == 0 and i not in inside for i in range(len(other.labels)))
    assert other.unlabelled == {OUTSIDE_WINDOW: outside_asked, COLLISION: 0}
    for i in other.labelled:
        assert np.array_equal(other.labels[i]["waypoint"], every.labels[i]["waypoint"])
        assert np.array_equal(other.labels[i]["controls"], every.labels[i]["controls"])
    drawn = []
    renderer = SimpleNamespace(
        spec=SimpleNamespace(height=4, width=4),
        render=lambda x, y, phi: drawn.append((x, y)) or np.zeros((4, 4, 3), np.uint8),
    )
    samples = labelled_samples(other, renderer, 30, episode_id=0)
    assert len(drawn) == len(samples["step"]) == len(other.labelled)  # only those are rendered
    steps = [other.result.replans[i]["step"] for i in other.labelled]
    assert samples["step"].tolist() == steps
    whole = episode_samples(other.result, renderer, 30, 0)  # every replan: the previous turn rate
    for name in ("speed", "goal", "state"):
        assert np.array_equal(samples[name], whole[name][other.labelled])
    assert len(other.gaps) == 10 * len(other.labelled)


def test_beta_one_follows_the_expert_everywhere_it_can_label(occupancy):
    task = Task("up", "room", (1.5, 2.6, 0.0), GOAL)
    mixed = relabel(Straight(), occupancy, task, beta=1.0)
    alone = run_episode(make_expert(), occupancy, task, replan_steps=10, max_time_s=20.0)
    assert mixed.result.outcome == "success"
    assert np.array_equal(mixed.result.states, alone.states)
    assert {lab["driver"] for lab in mixed.labels} == {EXPERT} and len(mixed.gaps) == 0


def test_the_velocity_gap_is_zero_for_the_expert_and_its_speed_error_for_a_straight_policy(
    occupancy,
):
    task = Task("up", "room", (1.5, 2.6, 0.0), GOAL)
    same = relabel(make_expert(), occupancy, task)
    assert len(same.gaps) and np.abs(same.gaps).max() == 0.0
    straight = relabel(Straight(), occupancy, DOWN)
    first = straight.labels[0]
    plan = make_expert().plan(first["state"], np.array(GOAL))
    states, applied = rollout(
        first["state"], plan.u_ref, plan.x_ref, plan.gains, 10, DT, LIM.v_max, LIM.w_max, LIM.a_max
    )
    assert np.allclose(straight.gaps[:10, 2], 0.0 - applied[:, 1])  # the policy never turns
    summary = gap_percentiles(straight.gaps)
    assert summary["steps"] == len(straight.gaps) and summary["w_abs_rad_s"]["p50"] >= 0.0
