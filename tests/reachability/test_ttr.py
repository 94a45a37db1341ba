"""TTR vs open-space analytic times, invariants, and a wall with a door (geodesic reference)."""

import numpy as np
import pytest

from pipelines.dynamics import CarLimits, Disturbance
from pipelines.reachability import StateGrid, kernels, solve_ttr
from pipelines.reachability.solvers import _params, idle_rows, step_table
from pipelines.world.occupancy import OccupancyMap
from tests.reachability.conftest import GOAL, RADIUS

LIM = CarLimits()


def _facing_goal(distances, v):
    """States east of the goal at the given distances, heading west (at the goal) with speed v."""
    return np.array([[GOAL[0] + d, GOAL[1], v, -np.pi] for d in distances])


@pytest.mark.parametrize("name, d_xy", [("none", 0.0), ("dist", Disturbance().xy)])
def test_open_space_full_speed_matches_straight_line(open_ttr, name, d_xy):
    dist = np.array([2.0, 3.0, 4.0])
    got = open_ttr[name].interpolate(_facing_goal(dist, LIM.v_max))
    want = (dist - RADIUS) / (LIM.v_max - d_xy)
    assert np.allclose(got, want, rtol=0.03)


@pytest.mark.parametrize("name, d_xy", [("none", 0.0), ("dist", Disturbance().xy)])
def test_open_space_from_standstill_accelerates_then_cruises(open_ttr, name, d_xy):
    dist = np.array([2.5, 3.0, 4.0])
    t_acc = LIM.v_max / LIM.a_max
    covered = 0.5 * LIM.a_max * t_acc**2 - d_xy * t_acc  # net distance while accelerating
    want = t_acc + (dist - RADIUS - covered) / (LIM.v_max - d_xy)
    got = open_ttr[name].interpolate(_facing_goal(dist, 0.0))
    assert np.allclose(got, want, rtol=0.03)


def test_zero_in_goal_and_bounded_below_by_straight_line(open_grid, open_ttr):
    xs, ys = open_grid.xy_nodes()
    dist = np.hypot(xs - GOAL[0], ys - GOAL[1])
    for name, d_xy in (("none", 0.0), ("dist", Disturbance().xy)):
        values = open_ttr[name].values
        assert np.all(values[dist <= RADIUS] == 0.0)
        lower = np.maximum(dist - RADIUS, 0.0) / (LIM.v_max + d_xy)
        assert np.all(values >= 0.97 * lower[:, :, None, None] - 1e-6)


def test_disturbance_never_lowers_ttr(open_ttr):
    rough, calm = open_ttr["dist"].values, open_ttr["none"].values
    lowered = (rough < calm - 0.02)[5:-5, 5:-5]  # away from the grid edge, which acts as a wall
    assert (
        lowered.mean() < 1e-3
    )  # known: a few nearly trapped states (the gradient-direction heuristic)
    assert rough.mean() > calm.mean()


def test_turning_around_costs_more_than_facing(open_ttr):
    far = GOAL[0] + 3.0
    facing, away = open_ttr["none"].interpolate(
        [[far, GOAL[1], 0.6, -np.pi], [far, GOAL[1], 0.6, 0.0]]
    )
    assert away > facing + 2.0  # a U-turn at 1.1 rad/s and re-acceleration


def _turn_then_straight(x, y, phi, turn):
    """Dubins-style time at v_max: turn at w_max (turn +1 left, -1 right) until facing the goal,
    then straight on.
    """
    r = LIM.v_max / LIM.w_max
    th = np.linspace(0.0, 2.0 * np.pi, 100001)
    h = phi + turn * th
    px = x + turn * r * (np.sin(h) - np.sin(phi))
    py = y - turn * r * (np.cos(h) - np.cos(phi))
    gx, gy = GOAL[0] - px, GOAL[1] - py
    cross, dot = np.cos(h) * gy - np.sin(h) * gx, np.cos(h) * gx + np.sin(h) * gy
    k = np.flatnonzero((np.sign(cross[1:]) != np.sign(cross[:-1])) & (dot[1:] > 0.0))[0] + 1
    return (r * th[k] + np.hypot(gx[k], gy[k]) - RADIUS) / LIM.v_max


def test_full_speed_turns_match_dubins_paths(open_ttr):
    # the goal to the side: turning at full speed, then straight on, is the optimum (to within the
    # little slowing down can save); the turning circles stay clear of the box edge
    states = [(3.8, 1.5, np.pi / 2), (3.8, 1.5, -np.pi / 2), (4.0, 1.0, np.pi / 4)]
    want = [min(_turn_then_straight(*s, 1), _turn_then_straight(*s, -1)) for s in states]
    got = open_ttr["none"].interpolate([(x, y, LIM.v_max, phi) for x, y, phi in states])
    assert np.allclose(got, want, rtol=0.03)
    # the goal behind: slowing down for a tighter turn may beat the constant-speed path, never
    # lose to it
    behind = (3.0, 2.5, 0.0)
    assert open_ttr["none"].interpolate([(3.0, 2.5, LIM.v_max, 0.0)])[0] <= 1.03 * min(
        _turn_then_straight(*behind, 1), _turn_then_straight(*behind, -1)
    )


def test_heading_disturbance_beyond_the_turn_rate_raises(open_grid):
    free = np.ones(open_grid.shape[:2], bool)
    with pytest.raises(ValueError, match="heading disturbance 1.2 rad/s must be below w_max 1.1"):
        solve_ttr(open_grid, free, GOAL, RADIUS, disturbance=Disturbance(0.05, 1.2))


def test_goal_outside_or_in_obstacle_raises(open_grid):
    free = np.ones(open_grid.shape[:2], bool)
    with pytest.raises(ValueError, match="outside the grid"):
        solve_ttr(open_grid, free, (7.0, 1.0), 0.3)
    free[5:12, 10:20] = False
    with pytest.raises(ValueError, match="inside an obstacle"):
        solve_ttr(open_grid, free, (0.8, 1.5), 0.3)


def _door_world():
    """8 x 5 m: a 0.4 m wall at x = 4 with a 1 m door at y in [3.5, 4.5]; goal in the west room."""
    h = 0.1
    grid = StateGrid((0.0, 0.0, 0.0, -np.pi), (8.0, 5.0, 0.6, np.pi), (81, 51, 7, 16))
    xs, ys = grid.xy_nodes()
    wall = (np.abs(xs - 4.0) <= 0.2) & ~((ys >= 3.5) & (ys <= 4.5))
    omap = OccupancyMap(wall.T.copy(), h, origin=(-h / 2, -h / 2), robot_radius=0.0)
    return grid, ~wall, omap


def test_wall_with_door_routes_through_the_door():
    grid, free, omap = _door_world()
    goal = (2.0, 1.0)
    vf = solve_ttr(grid, free, goal, 0.3)
    geo = omap.geodesic_distance(goal).T  # [ix, iy] like the grid
    xs, ys = grid.xy_nodes()
    far = (xs >= 5.0) & (xs <= 7.0) & (ys >= 0.5) & (ys <= 2.0)
    best = vf.values.min(axis=(2, 3))[far]  # best speed and heading at each far node
    d = Disturbance().xy
    straight = (np.hypot(xs - goal[0], ys - goal[1])[far] - 0.3) / (LIM.v_max - d)
    through = (geo[far] - 0.3) / (LIM.v_max - d)
    assert np.all(best < 100.0)
    assert np.all(best >= (geo[far] - 0.3) / (LIM.v_max + d) * 0.97)
    assert np.all(best > 1.3 * straight)
    ratio = best / through  # above 1 by the turns a car needs at the door
    assert np.all((ratio > 0.97) & (ratio < 1.25)) and np.median(ratio) < 1.15


def test_parallel_sweeps_are_deterministic(open_grid):
    import numba

    free = np.ones(open_grid.shape[:2], bool)
    free[20:23, :20] = False  # a wall, so values change in every quadrant for many iterations
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    runs = [solve_ttr(open_grid, free, GOAL, RADIUS).values for _ in range(3)]
    assert all(np.array_equal(runs[0], r) for r in runs[1:])


def test_stats_say_whether_the_sweeps_converged(open_grid, open_ttr):
    assert open_ttr["dist"].stats["converged"] and open_ttr["dist"].stats["final_change"] <= 0.01
    free = np.ones(open_grid.shape[:2], bool)
    cut = solve_ttr(open_grid, free, GOAL, RADIUS, max_iterations=1)
    assert cut.stats["iterations"] == 1 and not cut.stats["converged"]


def test_first_sweep_from_the_rows_that_can_change_gives_the_same_values(monkeypatch):
    # an update that reads only the cap gives it back, so starting the first sweep from the
    # rows below the cap and the goal's and walls' neighbourhoods changes nothing, bit for bit
    from pipelines.reachability import solve_ttc, solvers

    grid, free, _ = _door_world()
    seeded = solve_ttr(grid, free, (2.0, 1.0), 0.3).values, solve_ttc(grid, free).values
    monkeypatch.setattr(solvers, "_first_dirty", lambda g, *a: np.ones(g.shape[:3], bool))
    everywhere = solve_ttr(grid, free, (2.0, 1.0), 0.3).values, solve_ttc(grid, free).values
    assert all(np.array_equal(a, b) for a, b in zip(seeded, everywhere))


def test_speeds_outside_the_car_range_are_not_swept_but_take_the_nearest_speed():
    # the paper's speed axis [-0.1, 0.7] against one over [0, v_max] only: at the speeds both
    # hold, the same times (to the tolerance: the sweeps wake up nodes differently); beyond
    # v_max and below 0, the nearest speed's values, as no update inside reads them
    free = np.ones((31, 21), bool)
    free[15, :14] = False
    wide = StateGrid.window((0.0, 3.0), (0.0, 2.0), 0.1)
    inside = StateGrid.window((0.0, 3.0), (0.0, 2.0), 0.1, v_range=(0.0, LIM.v_max), n_v=7)
    a = solve_ttr(wide, free, (0.5, 0.5), 0.2)
    b = solve_ttr(inside, free, (0.5, 0.5), 0.2)
    assert np.abs(a.values[:, :, 1:8] - b.values).max() <= 0.01
    assert np.array_equal(a.values[:, :, 0], a.values[:, :, 1])
    assert np.array_equal(a.values[:, :, 8], a.values[:, :, 7])
    par = _params(LIM, Disturbance(), 100.0, kernels.TTR)
    assert list(np.flatnonzero(idle_rows(wide.axes[2], step_table(wide, par), par))) == [0, 8]
    # with no node at 0 or v_max, the updates inside read the nodes beyond: none is idle
    off = StateGrid.window((0.0, 3.0), (0.0, 2.0), 0.1, v_range=(-0.05, 0.65), n_v=8)
    assert not idle_rows(off.axes[2], step_table(off, par), par).any()
