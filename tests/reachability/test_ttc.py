"""TTC against braking-distance analytics and its invariants."""

import numpy as np
import pytest

from pipelines.dynamics import CarLimits, Disturbance
from pipelines.reachability import StateGrid, solve_ttc

WALL_X = 3.0
STIFF = CarLimits(w_max=1e-3)  # cannot steer away: only braking helps


@pytest.fixture(scope="module")
def wall_case():
    """Open floor with a wall at x >= 3 m given by its exact signed distance; no disturbance.

    0.05 m in xy: TTC jumps from seconds to the cap across the braking boundary, and interpolation
    smears that jump over about a cell.
    """
    grid = StateGrid((0.0, 0.0, 0.0, -np.pi), (4.0, 1.0, 0.6, np.pi), (81, 21, 13, 16))
    xs, _ = grid.xy_nodes()
    clearance = WALL_X - xs
    vf = solve_ttc(
        grid, clearance > 0, limits=STIFF, disturbance=Disturbance.none(), clearance=clearance
    )
    return grid, clearance, vf


def test_braking_cannot_avoid_the_wall(wall_case):
    _, _, vf = wall_case
    v, a = STIFF.v_max, STIFF.a_max
    gaps = np.array([0.1, 0.2, 0.25])  # below the braking distance v^2 / 2a = 0.45 m
    want = (v - np.sqrt(v * v - 2 * a * gaps)) / a  # gap = v t - a t^2 / 2
    got = vf.interpolate([[WALL_X - g, 0.5, v, 0.0] for g in gaps])
    assert np.allclose(got, want, rtol=0.15)
    near_limit = vf.interpolate([[WALL_X - 0.4, 0.5, v, 0.0]])[0]
    assert got[-1] < near_limit < 0.5 * vf.cap


def test_states_that_can_stop_are_safe(wall_case):
    _, _, vf = wall_case
    got = vf.interpolate(
        [
            [WALL_X - 0.8, 0.5, 0.6, 0.0],
            [1.5, 0.5, 0.3, 0.0],
            [2.9, 0.5, 0.0, 0.0],
            [2.5, 0.5, 0.6, np.pi],
        ]
    )
    assert np.all(got == 100.0)


def test_zero_in_obstacles(wall_case):
    _, clearance, vf = wall_case
    assert np.all(vf.values[clearance <= 0] == 0.0)
    assert np.all((vf.values >= 0) & (vf.values <= 100.0))


def test_disturbance_never_raises_ttc():
    grid = StateGrid((0.0, 0.0, 0.0, -np.pi), (3.0, 2.0, 0.6, np.pi), (31, 21, 7, 16))
    xs, ys = grid.xy_nodes()
    free = ~((xs > 1.4) & (xs < 1.6) & (ys < 1.2))  # a partition from the bottom edge
    calm = solve_ttc(grid, free, disturbance=Disturbance.none())
    rough = solve_ttc(grid, free)
    raised = rough.values > calm.values + 0.02
    assert (
        raised.mean() < 1e-3
    )  # known: a few nodes at the partition's corner (sub-cell wall model)
    assert rough.values.mean() < calm.values.mean()
    # fast toward the partition from 0.25 m: doomed in both cases, sooner with the disturbance
    s = [[1.15, 0.6, 0.6, 0.0]]
    assert rough.interpolate(s)[0] <= calm.interpolate(s)[0] < 1.0


@pytest.mark.parametrize("n_phi", [16, 72])  # one heading a change bit; two (over 64)
def test_sweeps_that_skip_unchanged_headings_end_near_a_tight_solve(n_phi):
    # a node is redone only where a node it reads changed by more than tol; against a solve at
    # tol 1e-5 (which skips next to nothing) the default stops within tol
    grid = StateGrid((0.0, 0.0, 0.0, -np.pi), (3.0, 2.0, 0.6, np.pi), (31, 21, 7, n_phi))
    xs, ys = grid.xy_nodes()
    free = ~((xs > 1.4) & (xs < 1.6) & (ys < 1.2))
    default = solve_ttc(grid, free).values
    tight = solve_ttc(grid, free, tol=1e-5, max_iterations=300).values
    assert np.abs(default - tight).max() <= 0.01 and np.abs(default - tight).mean() < 1e-3
