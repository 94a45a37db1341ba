"""Splines: end conditions, the analytic straight-line speed, feasibility, the speed-bin library."""

import numpy as np

from pipelines.dynamics import DT, CarLimits, rollout
from pipelines.planning.splines import (
    SplineLibrary,
    build_candidates,
    cost_steps,
    spline_plan,
    spline_profiles,
)
from pipelines.planning.waypoints import WaypointGrid

T, K = 6.0, 120
WAYPOINTS = np.array([[1.5, 0.4, 0.5], [2.0, -0.6, -0.8], [0.8, 0.3, 1.2], [1.2, 0.0, 0.0]])


def test_spline_starts_at_the_robot_with_speed_v0_and_ends_at_the_waypoint_at_rest():
    for v0 in (0.0, 0.25, 0.5):
        states, _, _ = spline_profiles(v0, WAYPOINTS, T, K)
        assert np.allclose(states[:, 0], [0.0, 0.0, v0, 0.0], atol=1e-12)
        assert np.allclose(states[:, -1, :2], WAYPOINTS[:, :2], atol=1e-12)
        assert np.allclose(states[:, -1, 2], 0.0, atol=1e-12)
        assert np.allclose(states[:, -1, 3], WAYPOINTS[:, 2], atol=1e-12)


def test_spline_states_obey_the_car_kinematics():
    states, w, a = spline_profiles(0.3, WAYPOINTS, T, 4000)
    h = T / 4000
    x, y, v, phi = (states[..., i] for i in range(4))
    vmid = 0.5 * (v[:, 1:] + v[:, :-1])
    pmid = 0.5 * (phi[:, 1:] + phi[:, :-1])
    assert np.allclose(np.diff(x, axis=1) / h, vmid * np.cos(pmid), atol=1e-4)
    assert np.allclose(np.diff(y, axis=1) / h, vmid * np.sin(pmid), atol=1e-4)
    assert np.allclose(np.diff(phi, axis=1) / h, 0.5 * (w[:, 1:] + w[:, :-1]), atol=1e-3)
    assert np.allclose(np.diff(v, axis=1) / h, 0.5 * (a[:, 1:] + a[:, :-1]), atol=1e-3)


def test_straight_line_peak_speed_and_acceleration_match_the_analytic_profile():
    # from rest, x(p) = d p and p = 3 s^2 - 2 s^3: v peaks at 1.5 d / T, |a| at 6 d / T^2
    d = np.array([0.5, 1.0, 2.0])
    pts = np.column_stack([d, 0 * d, 0 * d])
    states, w, a = spline_profiles(0.0, pts, T, 240)
    assert np.allclose(states[:, :, 2].max(axis=1), 1.5 * d / T)
    assert np.allclose(np.abs(a).max(axis=1), 6 * d / T**2)
    assert np.allclose(w, 0.0) and np.allclose(states[:, :, 1], 0.0)


def test_feasibility_filter_cuts_straight_lines_at_the_analytic_distance():
    # speed-limited: d <= v_max T / 1.5 = 2.0 m; acceleration-limited: d <= a_max T^2 / 6 = 1.8 m
    for limits, d_max in (
        (CarLimits(v_max=0.5, a_max=0.4), 2.0),
        (CarLimits(v_max=0.6, a_max=0.3), 1.8),
    ):
        d = np.array([d_max - 0.02, d_max + 0.02])
        cs = build_candidates(0.0, np.column_stack([d, 0 * d, 0 * d]), limits, T, K, 1)
        assert list(cs.index) == [0]


def test_turn_rate_filter_drops_sharp_turns():
    pts = np.array(
        [[1.0, 0.0, 0.0], [0.3, 0.5, np.pi / 2], [0.1, 0.0, np.pi / 2], [0.1, 0.3, -np.pi / 2]]
    )
    states, w, a = spline_profiles(0.0, pts, T, 240)
    cs = build_candidates(0.0, pts, CarLimits(), T, K, 1)
    # speeds and accelerations stay far below their limits here: only w decides
    assert states[:, :, 2].max() < 0.3 and np.abs(a).max() < 0.2
    assert list(cs.index) == [0, 1] == [i for i in range(4) if np.abs(w[i]).max() <= 1.1]


def test_feasible_set_is_the_splines_whose_profiles_keep_every_limit():
    # the bank's multiplied-out test against the profiles' own v, w, a at every step and half step
    pts, limits, tol = WaypointGrid.default().points, CarLimits(), 1e-6
    for v0 in (0.0, 0.26, 0.6):
        states, w, a = spline_profiles(v0, pts, T, 2 * K)
        v = states[:, :, 2]
        keep = (v >= -tol) & (v <= limits.v_max + tol)
        keep &= (np.abs(w) <= limits.w_max + tol) & (np.abs(a) <= limits.a_max + tol)
        cs = build_candidates(v0, pts, limits, T, K, 4)
        assert np.array_equal(cs.index, np.flatnonzero(keep.all(axis=1)))


def test_feasible_count_from_standstill_is_near_the_papers_10_5k():
    cs = build_candidates(0.0, WaypointGrid.default().points, CarLimits(), T, K, 4)
    print(f"feasible from standstill: {len(cs)} of 21483")
    assert 9_000 < len(cs) < 14_000
    assert cs.states.shape == (len(cs), 31, 4) and cs.states.dtype == np.float32
    # nothing beyond the 2.4 m straight-line reach is feasible
    assert WaypointGrid.default().points[cs.index, 0].max() < 2.4


def test_commands_drive_the_car_along_the_spline_open_loop():
    lim = CarLimits()
    for v0, wp in ((0.0, WAYPOINTS[0]), (0.4, WAYPOINTS[1])):
        states, u = spline_plan(v0, wp, T, K)
        traj, _ = rollout(
            np.array([0, 0, v0, 0.0]),
            u,
            np.zeros((K, 0)),
            np.zeros((K, 2, 0)),
            K,
            DT,
            lim.v_max,
            lim.w_max,
            lim.a_max,
        )
        assert np.abs(traj[:, :2] - states[:, :2]).max() < 0.02


def test_cost_steps_always_include_the_last_step():
    assert list(cost_steps(120, 4)) == list(range(0, 121, 4))
    assert list(cost_steps(10, 4)) == [0, 4, 8, 10]


def test_library_bins_speeds_and_reuses_sets():
    lib = SplineLibrary(WAYPOINTS, speed_step=0.05, max_sets=2)
    a = lib.at(0.26)
    assert a.v0 == 0.25 and lib.at(0.24) is a
    lib.at(0.0), lib.at(0.5)
    assert lib.at(0.25) is not a  # evicted (LRU of 2)
    assert lib.at(0.9).v0 == CarLimits().v_max
