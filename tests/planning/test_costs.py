"""Trajectory costs against hand-computed values on tiny grids."""

import numpy as np
import pytest

from pipelines.interpolation import quadrilinear
from pipelines.planning.costs import HeuristicCost, ReachabilityCost
from pipelines.world.occupancy import OccupancyMap

DPHI = 2 * np.pi / 30


def ttr_fn(x, y, v, phi):
    return 2.0 * x + 3.0 * y + 5.0 * v  # affine in x, y, v: interpolated exactly


def ttc_fn(x, y, v, phi):
    return 60.0 + 20.0 * np.cos(phi) + 4.0 * x  # exact at node headings


def hand_cost(world_pts):
    """Mean of TTR + 30 (100 - TTC) with the TTR cap (100) outside the TTR window x > 3."""
    x, y, v, phi = world_pts.T
    ttr = np.where(x <= 3.0, ttr_fn(x, y, v, phi), 100.0)
    return np.mean(ttr + 30.0 * (100.0 - ttc_fn(x, y, v, phi)))


def robot_frame(world_pts, pose):
    """Robot-frame states whose world images under pose are world_pts."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dx, dy = world_pts[:, 0] - pose[0], world_pts[:, 1] - pose[1]
    return np.column_stack(
        [c * dx + s * dy, -s * dx + c * dy, world_pts[:, 2], world_pts[:, 3] - pose[2]]
    ).astype(np.float32)


@pytest.mark.parametrize(
    "ttc_offset, ttc_res, ttc_dv, one_lookup",
    [
        ((0.0, 0.0), 0.1, 0.1, True),
        ((-1.0, -0.5), 0.1, 0.1, True),
        ((-0.95, -0.45), 0.1, 0.1, True),  # half a cell
        ((-1.0, -0.5), 0.05, 0.1, True),
        ((-0.95, -0.45), 0.05, 0.1, True),
        ((-0.975, -0.5), 0.05, 0.1, True),
        ((-1.0, -0.5), 0.15, 0.1, True),
        ((-0.9637, -0.4711), 0.1, 0.1, True),  # no common lattice but their union
        ((-0.95, -0.45), 0.1, 0.05, False),  # another v axis: two lookups
    ],
)
def test_reachability_cost_matches_hand_values(
    ttc_offset, ttc_res, ttc_dv, one_lookup, make_value_map
):
    # TTR on x in [0, 3], y in [0, 2]; TTC on a bigger grid, node-aligned or offset, at the
    # TTR's spacing or another
    ttr = make_value_map(ttr_fn, 31, 21)
    n = round(6.0 / ttc_res) + 1
    ttc = make_value_map(
        ttc_fn,
        n,
        round(n * 2 / 3),
        res=ttc_res,
        x0=ttc_offset[0],
        y0=ttc_offset[1],
        nv=round(0.8 / ttc_dv) + 1,
        dv=ttc_dv,
    )
    cost = ReachabilityCost(ttr, ttc)
    assert (cost._combined[0].size > 0) == one_lookup
    pose = np.array([0.7, 0.4, 4 * DPHI])
    world_a = np.array(
        [[0.93, 0.51, 0.2, 5 * DPHI], [1.37, 1.12, 0.45, 7 * DPHI], [2.04, 1.66, 0.1, 9 * DPHI]]
    )
    world_b = np.array(
        [[1.5, 0.5, 0.3, 4 * DPHI], [2.6, 0.6, 0.6, 2 * DPHI], [3.4, 0.8, 0.0, 0.0]]
    )  # last point beyond the TTR window
    states = np.stack([robot_frame(world_a, pose), robot_frame(world_b, pose)])
    got = cost.evaluate(states, pose)
    want = [hand_cost(world_a), hand_cost(world_b)]
    assert np.allclose(got, want, rtol=1e-5, atol=1e-3)


def test_points_outside_the_ttc_grid_read_the_ttc_cap(make_value_map):
    # TTC aligned but only from x = 1 m: there the TTR window's points read the TTC cap (100)
    ttc = make_value_map(ttc_fn, 61, 41, res=0.1, x0=1.0, y0=-0.5)
    cost = ReachabilityCost(make_value_map(ttr_fn, 31, 21), ttc)
    assert cost._combined[0].size > 0
    world = np.array([[0.5, 1.0, 0.2, 5 * DPHI], [2.0, 1.2, 0.4, 3 * DPHI]])
    pose = np.array([0.3, 0.2, 0.0])
    got = cost.evaluate(robot_frame(world, pose)[:, None], pose)
    inside_ttc = ttr_fn(*world[1]) + 30.0 * (100.0 - ttc_fn(*world[1]))
    assert np.allclose(got, [ttr_fn(*world[0]), inside_ttc], rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize(
    "ttc_lo, ttc_res",
    [
        ((0.35, -0.45), 0.1),
        ((0.325, -0.2), 0.05),
        ((0.3137, -0.4711), 0.0713),
        ((-0.21, 0.13), 0.2),
    ],
)
def test_one_lookup_on_the_union_lattice_equals_two_generic_lookups(
    ttc_lo, ttc_res, make_value_map
):
    # random maps on grids offset by half or a quarter cell or by no fraction of one, at 0.1 m
    # and other spacings, overlapping in part; the reference is ValueFunction's own quadrilinear
    # lookup, twice a state
    rng = np.random.default_rng(3)
    zero = lambda x, y, v, phi: 0 * x  # noqa: E731
    ttr = make_value_map(zero, 31, 21)
    ttc = make_value_map(zero, 41, 41, res=ttc_res, x0=ttc_lo[0], y0=ttc_lo[1])
    for vf, scale in ((ttr, 40.0), (ttc, 100.0)):
        vf.values = (scale * rng.random(vf.values.shape)).astype(np.float32)
    cost = ReachabilityCost(ttr, ttc)
    assert cost._combined[0].size > 0
    pose = np.array([1.1, 0.7, 0.4])
    states = np.column_stack(
        [rng.uniform(-1.5, 3.0, 400), rng.uniform(-1.5, 2.5, 400), rng.uniform(0, 0.6, 400)]
        + [rng.uniform(-np.pi, np.pi, 400)]
    ).astype(np.float32)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    want = []
    for xr, yr, v, pr in states.astype(np.float64):
        z = (pose[0] + c * xr - s * yr, pose[1] + s * xr + c * yr, v, pose[2] + pr)
        r = quadrilinear(ttr.values, ttr.grid.lo, ttr.grid.spacing, *z, 100.0)
        t = quadrilinear(ttc.values, ttc.grid.lo, ttc.grid.spacing, *z, 100.0)
        want.append(r + 30.0 * (100.0 - t))
    got = cost.evaluate(states[:, None], pose)
    assert np.allclose(got, want, rtol=1e-9, atol=1e-9)


def test_a_summed_table_over_budget_falls_back_to_two_lookups(make_value_map, monkeypatch):
    from pipelines.planning import lattice

    ttr = make_value_map(ttr_fn, 31, 21)
    ttc = make_value_map(ttc_fn, 61, 41, x0=-0.95, y0=-0.45)
    pose = np.array([0.7, 0.4, 4 * DPHI])
    world = np.array([[0.93, 0.51, 0.2, 5 * DPHI], [2.6, 0.6, 0.6, 2 * DPHI]])
    states = robot_frame(world, pose)[None]
    one = ReachabilityCost(ttr, ttc)
    monkeypatch.setattr(lattice, "TABLE_BUDGET_BYTES", one._combined[0].nbytes - 1)
    two = ReachabilityCost(ttr, ttc)
    assert one._combined[0].size > 0 and two._combined[0].size == 0
    assert np.allclose(two.evaluate(states, pose), one.evaluate(states, pose), rtol=1e-9)
    assert np.allclose(two.evaluate(states, pose), hand_cost(world), rtol=1e-5)


def test_grids_that_do_not_overlap_are_looked_up_one_by_one(make_value_map):
    ttr = make_value_map(ttr_fn, 31, 21)
    ttc = make_value_map(ttc_fn, 21, 21, x0=4.0)  # x in [4, 6]: beside the TTR's [0, 3]
    cost = ReachabilityCost(ttr, ttc)
    assert cost._combined[0].size == 0
    pose = np.zeros(3)
    world = np.array([[1.0, 1.0, 0.3, 0.0], [5.0, 1.0, 0.3, 0.0]])
    got = cost.evaluate(robot_frame(world, pose)[:, None], pose)
    want = [ttr_fn(*world[0]), 100.0 + 30.0 * (100.0 - ttc_fn(*world[1]))]
    assert np.allclose(got, want, rtol=1e-5)


def test_reachability_cost_is_the_cap_outside_both_grids(make_value_map):
    cost = ReachabilityCost(make_value_map(ttr_fn, 5, 5), make_value_map(ttc_fn, 5, 5))
    states = np.array([[[10.0, 10.0, 0.2, 0.0]]], np.float32)
    assert np.allclose(cost.evaluate(states, np.zeros(3)), 100.0 + 30.0 * (100.0 - 100.0))


def test_reachability_cost_refuses_a_goal_its_ttr_was_not_solved_for(make_value_map):
    ttr, ttc = make_value_map(ttr_fn, 5, 5), make_value_map(ttc_fn, 5, 5)
    cost = ReachabilityCost(ttr, ttc, goal_xy=(1.0, 1.0))
    assert cost.for_goal((1.0, 1.0)) is cost
    with pytest.raises(ValueError, match="with_goal"):
        cost.for_goal((2.0, 1.0))
    assert cost.with_goal((2.0, 1.0), ttr).for_goal((2.0, 1.0)).goal_xy == (2.0, 1.0)
    with pytest.raises(TypeError, match="ttr"):
        ReachabilityCost(np.zeros((5, 5, 9, 30)), ttc)


def room(width=4.0, height=3.0, res=0.05, walls=()):
    """A room with a one-cell border wall and extra wall boxes (x0, x1, y0, y1)."""
    ny, nx = round(height / res), round(width / res)
    occ = np.zeros((ny, nx), bool)
    occ[[0, -1], :] = True
    occ[:, [0, -1]] = True
    xs, ys = (np.arange(nx) + 0.5) * res, (np.arange(ny) + 0.5) * res
    for x0, x1, y0, y1 in walls:
        occ[np.ix_((ys >= y0) & (ys <= y1), (xs >= x0) & (xs <= x1))] = True
    return OccupancyMap(occ, res)


def test_heuristic_cost_matches_hand_values_in_an_open_room():
    m, goal = room(), np.array([3.0, 1.5])
    cost = HeuristicCost(m, goal)
    pose = np.array([0.6, 1.2, 0.3])
    world = np.array([[1.0, 1.5, 0.2, 0.1], [1.8, 0.35, 0.3, 0.0], [0.4, 2.6, 0.1, -2.0]])
    d_obs = m.distance_to_obstacles(world[:, :2])
    d_goal = np.hypot(*(goal - world[:, :2]).T)  # geodesic = straight in an open room
    bearing = np.arctan2(goal[1] - world[:, 1], goal[0] - world[:, 0])
    turn = np.abs((world[:, 3] - bearing + np.pi) % (2 * np.pi) - np.pi)
    terms = (np.maximum(0, 0.5 - d_obs) / 0.2) ** 3 + 0.08 * d_goal**2 + 0.008 * turn
    assert d_obs.min() < 0.5  # the obstacle term is exercised
    got = cost.evaluate(robot_frame(world, pose)[None], pose)
    assert np.allclose(got, terms.mean(), rtol=0.02)


def test_heuristic_goal_direction_follows_the_geodesic_around_a_wall():
    # a wall between the robot and the goal, open at the top: the way to go is up, not at the goal
    m = room(walls=[(1.9, 2.1, 0.0, 2.2)])
    angle_only = HeuristicCost(m, (3.2, 0.8), margin=0.0, goal_weight=0.0, angle_weight=1.0)
    pose = np.zeros(3)
    at = np.array([1.2, 0.8])
    straight = np.arctan2(0.0, 2.0)
    up = np.arctan2(2.5 - 0.8, 1.9 - 1.2)
    states = np.array([[[*at, 0.2, straight]], [[*at, 0.2, up]]], np.float32)
    err_straight, err_up = angle_only.evaluate(states, pose)
    assert err_up < 0.35 < err_straight


def test_heuristic_cost_for_a_new_goal_recomputes_the_distances():
    m = room()
    cost = HeuristicCost(m, (3.0, 1.5))
    assert cost.for_goal((3.0, 1.5)) is cost
    other = cost.for_goal((1.0, 1.5))
    s = np.array([[[1.0, 1.5, 0.0, 0.0]]], np.float32)
    assert other.evaluate(s, np.zeros(3))[0] < cost.evaluate(s, np.zeros(3))[0]


def test_reachability_cost_reads_the_value_maps_own_caps(make_value_map):
    ttr, ttc = make_value_map(ttr_fn, 5, 5), make_value_map(ttc_fn, 5, 5)
    ttr.cap, ttc.cap = 50.0, 40.0
    cost = ReachabilityCost(ttr, ttc)
    assert (cost.ttr_cap, cost.ttc_cap, cost.ttc_max) == (50.0, 40.0, 40.0)
    off_grid = np.array([[[10.0, 10.0, 0.2, 0.0]]], np.float32)
    assert np.allclose(cost.evaluate(off_grid, np.zeros(3)), 50.0 + 30.0 * (40.0 - 40.0))
    other = make_value_map(ttr_fn, 5, 5)
    other.cap = 20.0
    assert cost.with_goal((1.0, 1.0), other).ttr_cap == 20.0  # a new goal's map, its cap
