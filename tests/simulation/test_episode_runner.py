"""The closed-loop runner against hand-computed kinematics on hand-made maps."""

import json
import math

import numpy as np
import pytest

from pipelines.dynamics import DT, Disturbance, wrap_angle
from pipelines.simulation import EpisodeResult, Plan, Task, goal_distance, run_episode

A_DT = 0.4 * DT  # speed gained per step at a_max


def x_after(k: int) -> float:
    """Distance from rest after k steps commanding 0.6 m/s: v_i = min(0.02 i, 0.6), x += v_i dt."""
    ramp = min(k, 30)
    return DT * (A_DT * ramp * (ramp + 1) / 2 + 0.6 * max(k - 30, 0))


def first_step_reaching(distance: float) -> int:
    """Smallest k with x_after(k) >= distance."""
    return next(k for k in range(100000) if x_after(k) >= distance)


class Constant:
    """Open-loop constant (v, w) commands; records its calls."""

    def __init__(self, v, w, k=40):
        self.u, self.k, self.calls = (v, w), k, []

    def plan(self, state, goal_xy):
        self.calls.append(state.copy())
        return Plan.open_loop(np.tile(self.u, (self.k, 1)), waypoint=np.array([1.0, 0.0, 0.0]))


class Pursuit:
    """Drive at full speed, turning in proportion to the bearing error to the goal."""

    def plan(self, state, goal_xy):
        bearing = math.atan2(goal_xy[1] - state[1], goal_xy[0] - state[0])
        return Plan.open_loop([[0.6, 2.0 * wrap_angle(bearing - state[3])]])


def test_straight_drive_succeeds_at_the_analytic_time(corridor):
    task = Task("c-0", "corridor", (0.6, 1.025, 0.0), (4.6, 1.025))
    res = run_episode(Constant(0.6, 0.0), corridor, task)
    expected = first_step_reaching(4.0 - 0.3)  # geodesic = straight distance along the corridor
    assert res.outcome == "success"
    assert abs(len(res.controls) - expected) <= 1
    assert res.time_s == pytest.approx(len(res.controls) * DT)
    assert res.states.shape == (len(res.controls) + 1, 4)
    np.testing.assert_allclose(res.states[:, 0], [0.6 + x_after(k) for k in range(len(res.states))])
    np.testing.assert_allclose(res.controls[:31, 0], np.minimum(A_DT * np.arange(1, 32), 0.6))


def test_wall_collision_at_the_analytic_step(corridor):
    # the right wall's face is at x = 5.95 (cells 119+); a cell is free when its centre is more
    # than 0.18 m from that face, so column 115 (x >= 5.75) is the first inside the dilated wall
    task = Task("c-1", "corridor", (2.0, 1.025, 0.0), (1.0, 1.025))
    res = run_episode(Constant(0.6, 0.0), corridor, task)
    steps = first_step_reaching(5.75 - 2.0)
    assert res.outcome == "collision"
    assert len(res.controls) == steps
    assert res.time_s == pytest.approx(steps * DT)
    assert res.states[-1, 0] >= 5.75 > res.states[-2, 0]
    assert res.min_obstacle_distance_m < corridor.resolution / 2  # collisions are decided per cell


def test_circling_times_out_with_truncated_replans(corridor):
    task = Task("c-2", "corridor", (3.0, 0.7, 0.0), (5.0, 1.025))
    planner = Constant(0.3, 1.0)
    res = run_episode(planner, corridor, task, max_time_s=10.0)
    assert res.outcome == "timeout"
    assert res.time_s == pytest.approx(10.0)
    assert res.states.shape == (201, 4) and res.controls.shape == (200, 2)
    assert [r["step"] for r in res.replans] == [0, 30, 60, 90, 120, 150, 180]
    assert [len(r["controls"]) for r in res.replans] == [30] * 6 + [20]
    np.testing.assert_array_equal(
        np.concatenate([r["controls"] for r in res.replans]), res.controls
    )
    for r, called in zip(res.replans, planner.calls, strict=True):
        np.testing.assert_array_equal(r["state"], res.states[r["step"]])
        np.testing.assert_array_equal(called, r["state"])
        np.testing.assert_array_equal(r["waypoint"], [1.0, 0.0, 0.0])


@pytest.mark.parametrize("replan_steps", [1, 7, 30, 45])
def test_replan_count_is_ceil_of_steps(corridor, replan_steps):
    seen = []
    task = Task("c-3", "corridor", (0.6, 1.025, 0.0), (3.6, 1.025))
    res = run_episode(
        Constant(0.6, 0.0, k=3),
        corridor,
        task,
        replan_steps=replan_steps,
        on_replan=lambda step, state, plan: seen.append(step),
    )
    n = len(res.controls)
    assert res.outcome == "success"
    assert len(res.replans) == math.ceil(n / replan_steps)
    assert seen == list(range(0, n, replan_steps))
    # the same commands whatever the replan period: the trajectory does not depend on it
    assert abs(n - first_step_reaching(3.0 - 0.3)) <= 1


@pytest.mark.parametrize("y0", [0.5, 0.51, 0.733])
def test_min_obstacle_distance_beside_a_wall(corridor, y0):
    # the floor wall's face lies at y = 0.05: distance y0 - 0.05, less the 0.18 m dilation
    task = Task("c-4", "corridor", (1.0, y0, 0.0), (4.0, y0))
    res = run_episode(Constant(0.6, 0.0), corridor, task)
    assert res.outcome == "success"
    np.testing.assert_allclose(res.states[:, 1], y0)
    assert res.min_obstacle_distance_m == pytest.approx(y0 - 0.05 - 0.18, abs=1e-9)


def test_pursuit_through_a_door_and_a_start_at_the_goal(two_rooms):
    res = run_episode(Pursuit(), two_rooms, Task("t-0", "two_rooms", (1.0, 2.5, -1.5), (2.0, 2.5)))
    assert res.outcome == "success"
    assert np.hypot(*(res.states[-1, :2] - [2.0, 2.5])) <= 0.3 + 0.6 * DT
    done = run_episode(Pursuit(), two_rooms, Task("t-1", "two_rooms", (1.0, 2.5, 0.0), (1.2, 2.5)))
    assert (done.outcome, done.time_s, done.states.shape, done.replans) == (
        "success",
        0.0,
        (1, 4),
        [],
    )


def test_feedback_plan_tracks_its_reference(corridor):
    class Track:
        def plan(self, state, goal_xy):
            k = 30
            x_ref = np.column_stack([np.zeros(k), np.full(k, 1.025), np.zeros(k)])
            gains = np.zeros((k, 2, 3))
            gains[:, 1, 1], gains[:, 1, 2] = 3.0, 3.0  # w = 3 e_y + 3 e_phi
            return Plan(np.tile([0.6, 0.0], (k, 1)), x_ref, gains, None)

    res = run_episode(Track(), corridor, Task("c-5", "corridor", (0.6, 1.3, 0.0), (5.0, 1.025)))
    assert res.outcome == "success"
    assert abs(res.states[-1, 1] - 1.025) < 0.02
    assert all(r["waypoint"] is None for r in res.replans)


def test_malformed_plan_is_rejected(corridor):
    class Bad:
        def plan(self, state, goal_xy):
            return Plan(np.zeros((5, 2)), np.zeros((5, 3)), np.zeros((5, 3, 2)))

    with pytest.raises(ValueError, match=r"plan: expected u_ref \(K, 2\)"):
        run_episode(Bad(), corridor, Task("c-6", "corridor", (1.0, 1.0, 0.0), (4.0, 1.0)))


def test_actuation_noise_stays_within_its_bounds(corridor):
    bounds = Disturbance(0.05, 0.15)
    task = Task("c-7", "corridor", (3.0, 0.9, 0.0), (5.0, 1.025))
    runs = [
        run_episode(Constant(0.2, 0.8), corridor, task, max_time_s=20.0, noise=bounds, seed=s)
        for s in (1, 1, 2)
    ]
    res = runs[0]
    s, u = res.states, res.controls
    # what the undisturbed step would have done, removed from each step
    dxy = (s[1:, :2] - s[:-1, :2]) / DT - u[:, :1] * np.column_stack(
        [np.cos(s[:-1, 3]), np.sin(s[:-1, 3])]
    )
    dphi = wrap_angle(s[1:, 3] - s[:-1, 3]) / DT - u[:, 1]
    r = np.hypot(dxy[:, 0], dxy[:, 1])
    assert r.max() <= 0.05 + 1e-9 and np.abs(dphi).max() <= 0.15 + 1e-9
    assert r.max() > 0.045 and np.abs(dphi).max() > 0.14 and np.abs(dphi).min() < 0.01
    np.testing.assert_allclose(s[1:, 2], u[:, 0])  # speed is not disturbed
    np.testing.assert_array_equal(runs[1].states, res.states)
    assert not np.array_equal(runs[2].states, res.states)
    clean = run_episode(Constant(0.2, 0.8), corridor, task, max_time_s=20.0)
    no_dstb = run_episode(
        Constant(0.2, 0.8), corridor, task, max_time_s=20.0, noise=Disturbance.none()
    )
    np.testing.assert_array_equal(clean.states, no_dstb.states)


def test_result_json_round_trip(corridor):
    task = Task("c-8", "corridor", (3.0, 0.7, 0.0), (5.0, 1.025))
    res = run_episode(Constant(0.3, 1.0), corridor, task, max_time_s=2.0)
    back = EpisodeResult.from_dict(json.loads(json.dumps(res.to_dict())))
    assert (back.task, back.outcome, back.time_s) == (task, "timeout", res.time_s)
    assert back.min_obstacle_distance_m == res.min_obstacle_distance_m
    np.testing.assert_array_equal(back.states, res.states)
    np.testing.assert_array_equal(back.controls, res.controls)
    for a, b in zip(back.replans, res.replans, strict=True):
        assert a["step"] == b["step"]
        np.testing.assert_array_equal(a["controls"], b["controls"])
        np.testing.assert_array_equal(a["waypoint"], b["waypoint"])


def test_goal_distance_is_the_straight_distance_in_a_corridor(corridor):
    x = np.linspace(1.0, 4.0, 61)
    d = goal_distance(corridor, np.array([4.6, 1.025]), np.column_stack([x, np.full_like(x, 1.0)]))
    np.testing.assert_allclose(d, np.hypot(4.6 - x, 0.025), atol=0.01)
    walls = goal_distance(corridor, np.array([4.6, 1.025]), np.array([[0.05, 1.0], [7.0, 1.0]]))
    assert np.isinf(walls).all()
