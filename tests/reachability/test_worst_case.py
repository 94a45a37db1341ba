"""The disturbance at its worst: mirror symmetry, monotonicity, and a closed form at a wall."""

import numpy as np
import pytest

from pipelines.dynamics import CarLimits, Disturbance
from pipelines.reachability import StateGrid, kernels, solve_ttc, solve_ttr

N_PHI = 16
GOAL = (2.0, 2.4)  # on the mirror axis x = 2


def _stub(xs, ys, cx, top):
    """Signed distance to a 0.1 m thick wall stub at x = cx from the floor up to y = top."""
    dx, dy = np.abs(xs - cx) - 0.05, ys - top
    outside = np.hypot(np.maximum(dx, 0.0), np.maximum(dy, 0.0))
    return np.where((dx <= 0) & (dy <= 0), np.maximum(dx, dy), outside)


@pytest.fixture(scope="module")
def room():
    """4 x 3 m room, mirror-symmetric about x = 2 m: a pillar on the axis and two wall stubs
    (clearance to the dilated obstacles in closed form), solved with and without disturbance."""
    grid = StateGrid((0.0, 0.0, -0.1, -np.pi), (4.0, 3.0, 0.7, np.pi), (41, 31, 9, N_PHI))
    xs, ys = grid.xy_nodes()
    walls = np.minimum.reduce([xs - 0.15, 3.85 - xs, ys - 0.15, 2.85 - ys])
    pillar = np.hypot(xs - 2.0, ys - 1.5) - 0.3
    clear = np.minimum.reduce([walls, pillar, _stub(xs, ys, 1.0, 1.2), _stub(xs, ys, 3.0, 1.2)])
    clear = clear - 0.18
    free = clear > 0.0
    solved = {}
    for name, dist in (("rough", Disturbance()), ("calm", Disturbance.none())):
        solved["ttc", name] = solve_ttc(grid, free, disturbance=dist, clearance=clear).values
        solved["ttr", name] = solve_ttr(
            grid, free, GOAL, 0.1, disturbance=dist, clearance=clear
        ).values
    physical = np.zeros(grid.shape, bool)
    physical[free, 1:-1] = True  # speeds 0 .. 0.6 m/s (the outer two are guards)
    return solved, physical


def _mirror(values):
    """The values at the mirror image (x -> 4 - x, phi -> pi - phi) of every node."""
    return values[::-1][..., (N_PHI // 2 - np.arange(N_PHI)) % N_PHI]


def test_ttc_is_mirror_symmetric(room):
    solved, physical = room
    ttc = solved["ttc", "rough"]
    doomed = physical & (ttc < 100.0)
    off = np.abs(ttc - _mirror(ttc))[doomed] > 0.1
    assert doomed.sum() > 1000
    assert off.mean() <= 0.05


def test_ttr_is_mirror_symmetric_with_the_goal_on_the_axis(room):
    solved, physical = room
    ttr = solved["ttr", "rough"].astype(float)
    image = _mirror(ttr)
    both = physical & (ttr < 100.0) & (image < 100.0)
    relative = np.abs(ttr - image)[both] / np.maximum(0.5 * (ttr + image)[both], 1e-6)
    assert both.sum() > 10000
    assert relative.mean() <= 0.02


def test_disturbance_can_only_hurt(room):
    solved, physical = room
    ttc_rough, ttc_calm = solved["ttc", "rough"], solved["ttc", "calm"]
    ttr_rough, ttr_calm = solved["ttr", "rough"], solved["ttr", "calm"]
    assert np.mean((ttc_rough <= ttc_calm + 0.01)[physical]) >= 0.999
    assert np.mean((ttr_rough >= ttr_calm - 0.01)[physical]) >= 0.999
    assert ttc_rough[physical].mean() < ttc_calm[physical].mean()


def test_braked_robot_is_pushed_into_the_wall():
    # it cannot turn: it brakes, and the disturbance pushes it on toward the wall ahead at d_xy,
    # so TTC = (c - v^2 / 2a) / d_xy for a gap c beyond the braking distance
    grid = StateGrid((0.0, 0.0, 0.0, -np.pi), (2.0, 3.0, 0.6, np.pi), (41, 61, 7, 8))
    xs, ys = grid.xy_nodes()
    clear = np.minimum.reduce([xs - 0.2, 1.8 - xs, ys - 0.2, 2.8 - ys])
    limits, d = CarLimits(w_max=1e-3), Disturbance(0.05, 0.0)
    ttc = solve_ttc(grid, clear > 0, limits, d, clearance=clear, max_iterations=300)
    gaps = np.array([0.3, 0.5, 0.7])
    at_rest = ttc.interpolate([[1.8 - c, 1.5, 0.0, 0.0] for c in gaps])
    assert np.allclose(at_rest, gaps / d.xy, rtol=0.02)
    # moving: each step holds its speed, so braking covers up to v tau more than it should, and
    # the disturbance takes that much less time: within the braking time v / a
    v = 0.2
    got = ttc.interpolate([[1.8 - c, 1.5, v, 0.0] for c in gaps])
    want = (gaps - v * v / (2 * limits.a_max)) / d.xy
    assert np.all((got <= want + 0.05) & (got >= want - v / limits.a_max - 0.05)), (got, want)


def test_no_push_along_an_axis_where_neither_way_rises():
    """At a peak on a cell edge (the value falls both ways) the worst push along that axis is to
    stay put: rise 0, not the gentler fall's rate."""
    assert kernels._rise(-5.0, 3.0, 1.0, 1.0) == (0.0, 0.0)  # falls 5 toward +x, 3 toward -x
    assert kernels._rise(-1.0, -3.0, 1.0, 2.0) == (3.0, -2.0)  # rises 3 toward -x
    assert kernels._rise(2.0, 3.0, 1.0, 1.0) == (2.0, 1.0)  # rises 2 toward +x, falls toward -x
    assert kernels._rise(-2.0, -2.0, 1.0, 1.0) == (2.0, -1.0)  # a plain slope: up toward -x
