"""The MPC expert on analytic value maps: heads for the goal, avoids a wall, stops when stuck."""

import numpy as np
import pytest
import skfmm

from pipelines.dynamics import DT, CarLimits, rollout
from pipelines.planning import Expert, HeuristicCost, ReachabilityCost, WaypointGrid
from pipelines.planning.exploration import Exploring
from pipelines.simulation.episode import run_episode
from pipelines.simulation.tasks import Task
from pipelines.world.occupancy import OccupancyMap

GOAL = np.array([7.0, 3.0])
WALL = (2.4, 2.6, 2.0, 4.0)  # a wall box across the straight line from (1, 3) to the goal
LIM = CarLimits()


def ttr_to(goal):
    """Time to reach in open space: Euclidean distance / v_max."""
    return lambda x, y, v, phi: np.hypot(x - goal[0], y - goal[1]) / LIM.v_max


@pytest.fixture
def open_cost(make_value_map):
    return ReachabilityCost(
        make_value_map(ttr_to(GOAL), 81, 61),
        make_value_map(lambda x, y, v, phi: 100.0 + 0 * x, 81, 61),
    )


@pytest.fixture
def wall_cost(make_value_map, distance_to_box):
    # TTC 0 within 0.2 m of the wall, the cap (100) beyond 0.5 m
    ttc = make_value_map(
        lambda x, y, v, phi: np.clip((distance_to_box(x, y, WALL) - 0.2) / 0.3 * 100.0, 0.0, 100.0),
        81,
        61,
    )
    return ReachabilityCost(make_value_map(ttr_to(GOAL), 81, 61), ttc)


def test_open_space_waypoint_heads_straight_for_the_goal(open_cost):
    expert = Expert(open_cost)
    plan = expert.plan(np.array([1.0, 3.0, 0.0, 0.0]), GOAL)
    # this TTR ignores heading: any end heading within two 9-degree bins of straight is fair
    assert plan.waypoint[0] > 2.0 and abs(plan.waypoint[1]) < 0.15 and abs(plan.waypoint[2]) < 0.32
    # goal to the robot's right when it faces +y: the waypoint is on its right
    side = expert.plan(np.array([1.0, 3.0, 0.2, np.pi / 2]), GOAL).waypoint
    assert side[1] < -0.3
    assert plan.u_ref.shape == (120, 2) and plan.x_ref.shape == (120, 3)
    assert plan.gains.shape == (120, 2, 3) and plan.trajectory.shape == (121, 4)
    assert np.allclose(plan.trajectory[0], [1.0, 3.0, 0.0, 0.0])


def test_reachability_cost_has_no_goal_distance_term(open_cost):
    expert = Expert(open_cost)
    state = np.array([1.0, 3.0, 0.2, 0.0])
    a = expert.choose(state, GOAL)
    b = expert.choose(state, np.array([1.0, 0.5]))  # same maps, another goal
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_wall_in_ttc_is_avoided_while_heading_for_the_goal(wall_cost, distance_to_box):
    state = np.array([1.0, 3.0, 0.0, 0.0])
    plan = Expert(wall_cost).plan(state, GOAL)
    clear = distance_to_box(plan.trajectory[:, 0], plan.trajectory[:, 1], WALL)
    assert clear.min() > 0.45  # the straight line to the goal would hit the wall at 1.4 m
    assert np.hypot(*(plan.trajectory[-1, :2] - GOAL)) < np.hypot(*(state[:2] - GOAL)) - 0.5


def test_closed_loop_with_a_geodesic_ttr_goes_around_the_wall(make_value_map, distance_to_box):
    # TTR = shortest-path distance around the wall (fast marching on the nodes) / v_max
    geo = make_value_map(lambda x, y, v, phi: x * 0, 81, 61)
    xs, ys = np.meshgrid(np.arange(81) * 0.1, np.arange(61) * 0.1, indexing="ij")
    blocked = distance_to_box(xs, ys, WALL) < 0.3
    phi = np.ma.MaskedArray(np.hypot(xs - GOAL[0], ys - GOAL[1]) - 0.05, blocked)
    dist = np.ma.filled(skfmm.distance(phi, dx=0.1), 100.0 * LIM.v_max) + 0.05
    geo.values[:] = (dist / LIM.v_max)[:, :, None, None]
    ttc = make_value_map(
        lambda x, y, v, phi: np.clip((distance_to_box(x, y, WALL) - 0.2) / 0.3 * 100.0, 0.0, 100.0),
        81,
        61,
    )
    expert = Expert(ReachabilityCost(geo, ttc))
    states = [np.array([1.0, 3.0, 0.0, 0.0])]
    for _ in range(8):  # replan every 1.5 s
        plan = expert.plan(states[-1], GOAL)
        traj, _ = rollout(
            states[-1], plan.u_ref, plan.x_ref, plan.gains, 30, DT, LIM.v_max, LIM.w_max, LIM.a_max
        )
        states.extend(traj[1:])
    path = np.array(states)
    assert distance_to_box(path[:, 0], path[:, 1], WALL).min() > 0.4
    assert path[-1, 0] > 3.5


def test_plan_is_tracked_closely_by_its_lqr(wall_cost):
    state = np.array([1.0, 3.0, 0.35, 0.2])
    plan = Expert(wall_cost).plan(state, GOAL)
    traj, _ = rollout(
        state, plan.u_ref, plan.x_ref, plan.gains, 120, DT, LIM.v_max, LIM.w_max, LIM.a_max
    )
    assert np.abs(traj[:, :2] - plan.trajectory[:, :2]).max() < 0.03


def test_no_feasible_candidate_gives_a_stop_plan(open_cost):
    expert = Expert(open_cost, grid=WaypointGrid(np.array([[5.0, 0.0, 0.0]])))  # out of reach
    plan = expert.plan(np.array([1.0, 3.0, 0.4, 0.0]), GOAL)
    assert (
        plan.waypoint is None and plan.x_ref.shape == (120, 0) and plan.gains.shape == (120, 2, 0)
    )
    assert np.all(plan.u_ref == 0) and plan.trajectory[-1, 2] == 0.0
    # braking at a_max: 0.4 m/s to rest in 1 s
    assert np.allclose(plan.trajectory[20:, 2], 0.0) and plan.trajectory[19, 2] > 0


def test_set_goal_swaps_the_ttr(make_value_map, open_cost):
    cost = open_cost.with_goal(GOAL, open_cost.ttr)
    expert = Expert(cost)
    with pytest.raises(ValueError, match="solved for goal"):
        expert.plan(np.array([1.0, 3.0, 0.0, 0.0]), (1.0, 0.5))
    up = np.array([1.0, 5.5])
    expert.set_goal(up, make_value_map(ttr_to(up), 81, 61))
    assert expert.plan(np.array([1.0, 3.0, 0.0, 0.0]), up).waypoint[1] > 0.5


def test_snap_returns_a_feasible_grid_waypoint(open_cost):
    expert = Expert(open_cost)
    snapped = expert.snap([1.03, 0.21, 0.12], 0.3)
    pts = expert.grid.points[expert.candidates(0.3).index]
    assert np.any(np.all(np.isclose(pts, snapped), axis=1))
    assert np.hypot(snapped[0] - 1.03, snapped[1] - 0.21) < 0.15


def test_heuristic_expert_goes_around_a_wall():
    res = 0.05
    occ = np.zeros((120, 160), bool)  # 8 m x 6 m
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    xs, ys = (np.arange(160) + 0.5) * res, (np.arange(120) + 0.5) * res
    occ[np.ix_((ys >= WALL[2]) & (ys <= WALL[3]), (xs >= WALL[0]) & (xs <= WALL[1]))] = True
    m = OccupancyMap(occ, res)
    plan = Expert(HeuristicCost(m, GOAL)).plan(np.array([1.0, 3.0, 0.0, 0.0]), GOAL)
    assert m.distance_to_obstacles(plan.trajectory[:, :2]).min() > 0.1
    assert abs(plan.trajectory[-1, 1] - 3.0) > 0.5  # it passes beside the wall, not into it


def test_a_narrow_door_stays_open_with_the_ttc_at_its_solve_spacing():
    # a 0.65 m door (0.29 m for the robot's centre), jambs between 0.1 m nodes: TTC resampled
    # to 0.1 m, as the paper's code did, smears each jamb by a cell and the expert waits in front
    # until the timeout (measured); kept at its 0.05 m solve spacing the expert passes

    from pipelines.config import ValuesConfig
    from pipelines.dynamics import Disturbance
    from pipelines.reachability import solve_ttc, solve_ttr
    from pipelines.reachability.windows import GridSpec, obstacle_field, state_grid
    from pipelines.simulation.episode import run_episode
    from pipelines.simulation.tasks import Task

    occ = np.zeros((60, 80), bool)  # 4 x 3 m at 0.05 m
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    occ[29:31, :33] = occ[29:31, 46:] = True  # a wall at y = 1.5 m, door x = 1.65 to 2.30 m
    omap = OccupancyMap(occ, 0.05, robot_radius=0.18, name="door")
    vcfg = ValuesConfig(
        xy_spacing=0.1,
        ttc_spacing=0.05,
        v_cells=7,
        v_lo=-0.15,
        v_hi=0.75,
        phi_cells=16,
        window_margin=1.0,
    )
    dist = Disturbance(0.05, 0.15)
    fine = state_grid(omap, GridSpec.of(vcfg, 0.05))
    free, clear = obstacle_field(omap, fine)
    ttc = solve_ttc(fine, free, LIM, dist, 100.0, clearance=clear)
    task = Task("door-0", "door", (1.975, 0.6, np.pi / 2), (1.975, 2.4))
    group = {"goal": list(task.goal), "starts": [list(task.start)], "task_ids": [task.task_id]}
    grid = state_grid(omap, GridSpec.of(vcfg), group["starts"], group["goal"])
    free, clear = obstacle_field(omap, grid)
    ttr = solve_ttr(grid, free, task.goal, 0.1, LIM, dist, 100.0, clearance=clear)
    expert = Expert(ReachabilityCost(ttr, ttc), limits=LIM)
    result = run_episode(expert, omap, task, replan_steps=10, max_time_s=40.0)
    assert result.outcome == "success"


# DART-style exploration: the robot follows near-best candidates, the label stays the expert's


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
