"""Metric definitions against hand-computed values; the common-success rule; bins; documents."""

import json
import math

import numpy as np
import pytest

from pipelines.evaluation.metrics import (
    aggregate,
    check_document,
    difficulty_bin,
    episode_metrics,
    mean_abs_acceleration,
    mean_abs_jerk,
    metrics_document,
    sweep,
)

DT = 0.05


def test_ramp_then_constant():
    # 30 steps at 0.4 m/s^2 (0.02 m/s per step) to 0.6 m/s, then 70 steps constant: 101 samples.
    v = np.r_[np.arange(31) * 0.02, np.full(70, 0.6)]
    assert mean_abs_acceleration(v, DT) == pytest.approx(30 * 0.02 / 100 / DT)  # 0.12
    assert mean_abs_jerk(v, DT) == pytest.approx(0.02 / 99 / DT**2)  # one kink


def test_piecewise_linear_up_hold_down():
    v = np.r_[np.arange(11) * 0.02, np.full(10, 0.2), 0.2 - np.arange(1, 11) * 0.02]
    assert len(v) == 31
    assert mean_abs_acceleration(v, DT) == pytest.approx(20 * 0.02 / 30 / DT)
    assert mean_abs_jerk(v, DT) == pytest.approx(2 * 0.02 / 29 / DT**2)


def test_sinusoid_matches_continuous_means():
    # v = 0.3 + A sin(w t) over 4 whole periods: mean |v'| = 2 A w / pi, mean |v''| = 2 A w^2 / pi.
    a, w = 0.2, 2 * np.pi * 0.25
    v = 0.3 + a * np.sin(w * np.arange(321) * DT)
    assert mean_abs_acceleration(v, DT) == pytest.approx(2 * a * w / np.pi, rel=5e-3)
    assert mean_abs_jerk(v, DT) == pytest.approx(2 * a * w**2 / np.pi, rel=5e-3)


def test_short_profiles_are_undefined(episode):
    assert math.isnan(mean_abs_acceleration([0.3], DT))
    assert math.isnan(mean_abs_jerk([0.3, 0.4], DT))
    m = episode_metrics(episode(7, "collision", 0.05, speeds=[0.0, 0.02]))
    assert m["acceleration"] == pytest.approx(0.4) and m["jerk"] is None


def test_episode_metrics_use_state_speed(episode):
    ep = episode("t1", "timeout", 80.0, speeds=np.arange(21) * 0.02, min_dist=0.12)
    ep["controls"] = np.zeros((20, 2)).tolist()  # documented: the state speed is measured
    m = episode_metrics(ep)
    assert m["acceleration"] == pytest.approx(0.4)
    assert m["jerk"] == pytest.approx(0.0, abs=1e-9)
    assert (m["task_id"], m["outcome"], m["time_s"]) == ("t1", "timeout", 80.0)
    assert m["min_obstacle_distance_m"] == pytest.approx(0.12)


def test_episode_errors_name_the_field(episode):
    ep = episode(3)
    del ep["time_s"]
    with pytest.raises(ValueError, match="time_s"):
        episode_metrics(ep)
    ep = episode(3, outcome="crashed")
    with pytest.raises(ValueError, match="outcome"):
        episode_metrics(ep)


@pytest.mark.parametrize("d, expected", [(0.0, "hard"), (0.1999, "hard"), (0.2, "medium"),
                                         (0.25, "medium"), (0.3, "medium"), (0.3001, "easy"),
                                         (2.0, "easy"), (None, None), (float("nan"), None)])
def test_difficulty_bin_edges(d, expected):
    assert difficulty_bin(d) == expected


def test_smoothness_over_common_successes_only(three_agents):
    agg = aggregate(three_agents)
    assert agg["common_success_tasks"] == 2 and agg["common_task_ids"] == ["2", "3"]
    a, b, c = (agg["agents"][k] for k in "ABC")
    assert a["time_s"] == pytest.approx({"mean": 35.0, "std": 5.0, "n": 2})
    assert b["time_s"] == pytest.approx({"mean": 38.0, "std": 7.0, "n": 2})
    assert c["time_s"] == pytest.approx({"mean": 35.0, "std": 6.0, "n": 2})
    assert a["acceleration"]["mean"] == pytest.approx(0.2)  # tasks 2, 3: 0.1 and 0.3
    assert a["acceleration"]["std"] == pytest.approx(0.1)
    assert c["acceleration"]["mean"] == pytest.approx(0.1)  # 0.05 and 0.15
    assert a["jerk"]["mean"] == pytest.approx(0.0, abs=1e-9)
    assert (a["success_pct"], a["collision_pct"], a["timeout_pct"]) == (80.0, 20.0, 0.0)
    assert (c["success_pct"], c["collision_pct"], c["timeout_pct"]) == (60.0, 20.0, 20.0)


def test_success_by_difficulty(three_agents):
    expert = {0: 0.1, 1: 0.25, "2": 0.3, 3: 0.35, 4: None}
    agg = aggregate(three_agents, expert)
    c = agg["agents"]["C"]["by_difficulty"]
    assert c["hard"] == {"success_pct": 100.0, "n": 1}
    assert c["medium"] == {"success_pct": 50.0, "n": 2}  # task 1 collided, task 2 solved
    assert c["easy"] == {"success_pct": 100.0, "n": 1}
    assert c["unbinned"] == 1
    assert agg["agents"]["B"]["by_difficulty"]["hard"] == {"success_pct": 0.0, "n": 1}


def test_no_common_success_gives_no_means(episode):
    agg = aggregate({"A": [episode(1, "success")], "B": [episode(1, "collision")]})
    assert agg["common_success_tasks"] == 0
    assert agg["agents"]["A"]["time_s"] == {"mean": None, "std": None, "n": 0}


def test_duplicate_task_is_an_error(episode):
    with pytest.raises(ValueError, match="more than once"):
        aggregate({"A": [episode(1), episode(1)]})


def test_sweep_success_per_frequency(episode):
    runs = {4.0: {"R": [episode(1), episode(2, "collision")], "H": [episode(1, "timeout")]},
            0.67: {"R": [episode(1), episode(2)]}}
    s = sweep(runs)
    assert s["frequencies_hz"] == [0.67, 4.0]
    assert s["agents"]["R"]["success_pct"] == [100.0, 50.0]
    assert s["agents"]["H"] == {"success_pct": [None, 0.0], "n_episodes": [0, 1]}


def test_document_is_strict_json_and_self_consistent(three_agents):
    doc = metrics_document(three_agents, {0: 0.1, 1: 0.25, 2: 0.3, 3: 0.35, 4: float("nan")},
                           {4.0: three_agents}, meta={"building": "synthetic"})
    loaded = json.loads(json.dumps(doc, allow_nan=False))
    check_document(loaded)
    assert loaded["agents"] == ["A", "B", "C"]
    assert loaded["difficulty"] == {"0": "hard", "1": "medium", "2": "medium", "3": "easy",
                                    "4": None}
    record = loaded["episodes"]["A"][0]
    assert len(record["path"]) == 9  # samples 0, 5, ..., 40 of 41
    assert record["path"][-1][0] == pytest.approx(three_agents["A"][0]["states"][-1][0], abs=1e-3)
    # aggregating the stored records reproduces the stored aggregate
    assert aggregate(loaded["episodes"], loaded["expert_min_distance_m"]) == loaded["aggregate"]
    assert loaded["sweep"]["agents"]["C"]["success_pct"] == [60.0]


def test_check_document_rejects_other_formats():
    with pytest.raises(ValueError, match="version"):
        check_document({"format": "reachnav.metrics", "version": 99})
