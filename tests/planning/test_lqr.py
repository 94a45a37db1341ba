"""Time-varying LQR: the steady-state gain of the Riccati equation, signs, and tracking."""

import numpy as np
from scipy.linalg import solve_discrete_are

from pipelines.dynamics import DT, CarLimits, rollout
from pipelines.planning.expert import to_world
from pipelines.planning.lqr import tracking_gains
from pipelines.planning.splines import spline_plan


def straight_reference(n, v=0.4):
    x_ref = np.column_stack([np.arange(n) * v * DT, np.zeros(n), np.zeros(n)])
    return x_ref, np.column_stack([np.full(n, v), np.zeros(n)])


def test_long_horizon_gain_matches_the_discrete_riccati_solution():
    v = 0.4
    x_ref, u_ref = straight_reference(3000, v)
    gains = tracking_gains(x_ref, u_ref, DT)
    a = np.array([[1, 0, 0], [0, 1, v * DT], [0, 0, 1.0]])
    b = np.array([[DT, 0], [0, 0], [0, DT]])
    p = solve_discrete_are(a, b, np.eye(3), np.eye(2))
    k_inf = np.linalg.solve(np.eye(2) + b.T @ p @ b, b.T @ p @ a)
    assert np.allclose(gains[0], k_inf, atol=1e-6)
    assert gains.shape == (3000, 2, 3)


def test_gains_push_toward_the_reference():
    x_ref, u_ref = straight_reference(120)
    g = tracking_gains(x_ref, u_ref, DT)[0]
    # reference ahead (+x error): speed up; reference to the left (+y): turn left; heading too
    assert g[0, 0] > 0 and g[1, 1] > 0 and g[1, 2] > 0


def test_perturbed_start_converges_to_the_reference():
    lim, k = CarLimits(), 120
    start = np.array([0.0, 0.0, 0.3, 0.0])
    local, u_ref = spline_plan(0.3, np.array([2.0, 0.8, 0.6]), 6.0, k)
    world = to_world(local, start)
    x_ref = world[:-1][:, [0, 1, 3]]
    gains = tracking_gains(x_ref, u_ref, DT)
    off = start + np.array([0.12, -0.15, 0.0, 0.2])
    closed, _ = rollout(off, u_ref, x_ref, gains, k, DT, lim.v_max, lim.w_max, lim.a_max)
    opened, _ = rollout(
        off, u_ref, np.zeros((k, 0)), np.zeros((k, 2, 0)), k, DT, lim.v_max, lim.w_max, lim.a_max
    )
    err = np.hypot(*(closed[:k, :2] - x_ref[:, :2]).T)
    err_open = np.hypot(*(opened[:k, :2] - x_ref[:, :2]).T)
    assert err[0] > 0.19
    assert err[-1] < 0.25 * err[0] and err[-1] < 0.25 * err_open[-1]
    assert np.all(np.diff(err[40:]) < 1e-3)  # shrinking once the heading is corrected
