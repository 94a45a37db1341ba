"""Metric definitions against hand-computed values; the common-success rule; bins; intervals; paired
comparisons; documents."""

import json
import math

import numpy as np
import pytest

from pipelines.evaluation import paper
from pipelines.evaluation.metrics import (
    aggregate,
    check_document,
    difficulty_bin,
    episode_metrics,
    mean_abs_acceleration,
    mean_abs_jerk,
    metrics_document,
    network_agents,
    sweep,
)
from pipelines.evaluation.stats import wilson_interval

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


@pytest.mark.parametrize(
    "d, expected",
    [
        (0.0, "hard"),
        (0.1999, "hard"),
        (0.2, "medium"),
        (0.25, "medium"),
        (0.3, "medium"),
        (0.3001, "easy"),
        (2.0, "easy"),
        (None, None),
        (float("nan"), None),
    ],
)
def test_difficulty_bin_edges(d, expected):
    assert difficulty_bin(d) == expected


def test_smoothness_over_common_successes_only(three_agents):
    agg = aggregate(three_agents)
    assert agg["common_success_tasks"] == 2 and agg["common_task_ids"] == ["2", "3"]
    assert agg["common_success_agents"] == ["A", "B", "C"]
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
    one_of_one = pytest.approx([20.6549, 100.0], abs=1e-3)  # Wilson 95%, 1 of 1
    assert c["hard"] == {"success_pct": 100.0, "n": 1, "n_success": 1, "ci95_pct": one_of_one}
    # task 1 collided, task 2 solved
    assert c["medium"] == {
        "success_pct": 50.0,
        "n": 2,
        "n_success": 1,
        "ci95_pct": pytest.approx([9.4531, 90.5469], abs=1e-3),
    }
    assert c["easy"] == {"success_pct": 100.0, "n": 1, "n_success": 1, "ci95_pct": one_of_one}
    assert c["unbinned"] == 1
    assert agg["agents"]["B"]["by_difficulty"]["hard"] == {
        "success_pct": 0.0,
        "n": 1,
        "n_success": 0,
        "ci95_pct": pytest.approx([0.0, 79.3451], abs=1e-3),
    }


def test_empty_bin_has_no_rate_and_no_interval(three_agents):
    agg = aggregate(three_agents, {0: 0.5, 1: 0.5, 2: 0.5, 3: 0.5, 4: 0.5})
    assert agg["agents"]["A"]["by_difficulty"]["hard"] == {
        "success_pct": None,
        "n": 0,
        "n_success": 0,
        "ci95_pct": None,
    }
    assert agg["agents"]["A"]["by_difficulty"]["easy"]["n"] == 5


def test_rates_count_every_task_given(episode):
    # 8 successes, 1 collision, 1 timeout: 80 % of 10, not 8 of 8 (or of 9) finished episodes.
    outcomes = ["success"] * 8 + ["collision", "timeout"]
    agg = aggregate({"A": [episode(t, o) for t, o in enumerate(outcomes)]})
    a = agg["agents"]["A"]
    assert (a["n_episodes"], a["n_success"], a["success_pct"]) == (10, 8, 80.0)
    assert (a["collision_pct"], a["timeout_pct"]) == (10.0, 10.0)
    assert a["success_ci95_pct"] == pytest.approx([49.02, 94.33], abs=5e-3)  # published, 4 d.p.
    assert a["success_ci95_pct"] == pytest.approx([100 * x for x in wilson_interval(8, 10)])


def test_agent_without_episodes_has_no_rate(episode):
    a = aggregate({"A": [episode(1)], "B": []})["agents"]["B"]
    assert (a["n_episodes"], a["n_success"], a["success_pct"]) == (0, 0, None)
    assert a["success_ci95_pct"] is None


def test_network_agents():
    assert network_agents(["expert-reachability", "N1", "expert-heuristic", "N2"]) == ["N1", "N2"]
    assert network_agents(["expert-a", "expert-b"]) == ["expert-a", "expert-b"]
    assert network_agents([]) == []


def test_smoothness_set_excludes_experts(episode):
    # The networks both solve tasks 1 and 2; the expert fails task 2 and solves 3, 4 that the
    # networks failed. Intersecting over all agents would leave only task 1.
    runs = {
        "N1": [
            episode(1, "success", 10.0),
            episode(2, "success", 20.0),
            episode(3, "collision", 5.0),
            episode(4, "success", 40.0),
        ],
        "N2": [
            episode(1, "success", 12.0),
            episode(2, "success", 22.0),
            episode(3, "timeout", 80.0),
            episode(4, "collision", 3.0),
        ],
        "expert-reachability": [
            episode(1, "success", 8.0),
            episode(2, "timeout", 80.0),
            episode(3, "success", 9.0),
            episode(4, "success", 9.5),
        ],
    }
    agg = aggregate(runs)
    assert agg["common_success_agents"] == ["N1", "N2"]
    assert agg["common_task_ids"] == ["1", "2"] and agg["common_success_tasks"] == 2
    assert agg["agents"]["N1"]["time_s"] == pytest.approx({"mean": 15.0, "std": 5.0, "n": 2})
    assert agg["agents"]["N2"]["time_s"] == pytest.approx({"mean": 17.0, "std": 5.0, "n": 2})
    # the expert's timeout on task 2 is not averaged in: only task 1, which it solved
    assert agg["agents"]["expert-reachability"]["time_s"] == pytest.approx(
        {"mean": 8.0, "std": 0.0, "n": 1}
    )


def test_smoothness_set_of_experts_only(episode):
    runs = {
        "expert-a": [episode(1, "success", 10.0), episode(2, "success", 30.0)],
        "expert-b": [episode(1, "success", 20.0), episode(2, "collision", 2.0)],
    }
    agg = aggregate(runs)
    assert agg["common_success_agents"] == ["expert-a", "expert-b"]
    assert agg["common_task_ids"] == ["1"]
    assert agg["agents"]["expert-a"]["time_s"] == pytest.approx({"mean": 10.0, "std": 0.0, "n": 1})


def test_smoothness_when_an_expert_skipped_a_common_task(episode):
    runs = {"N": [episode(1), episode(2)], "expert-a": [episode(2, "success", 7.0)]}
    agg = aggregate(runs)
    assert agg["common_task_ids"] == ["1", "2"]
    assert agg["agents"]["expert-a"]["time_s"] == pytest.approx({"mean": 7.0, "std": 0.0, "n": 1})


@pytest.fixture
def paired_runs(episode):
    """Reference R and baselines H, X on tasks 1-6 (X ran 1-5 only; 7 is R's alone)."""
    spec = {  # task: outcome per agent
        "R": "S S S C T S S",
        "H": "S C C S T C -",
        "X": "C S S S C - -",
    }
    return {
        a: [
            episode(t + 1, {"S": "success", "C": "collision", "T": "timeout"}[o])
            for t, o in enumerate(row.split())
            if o != "-"
        ]
        for a, row in spec.items()
    }


def test_paired_counts(paired_runs):
    expert = {1: 0.1, 2: 0.1, 3: 0.25, 4: 0.25, 5: 0.5, 6: 0.5, 7: 0.5}
    agg = aggregate(paired_runs, expert, reference="R")
    pairs = agg["paired"]
    assert pairs["reference"] == "R" and list(pairs["against"]) == ["H", "X"]
    h, x = pairs["against"]["H"], pairs["against"]["X"]
    # R vs H on tasks 1-6: both {1}, R only {2, 3, 6}, H only {4}, neither {5}
    assert {k: h[k] for k in ("n_tasks", "both", "reference_only", "other_only", "neither")} == {
        "n_tasks": 6,
        "both": 1,
        "reference_only": 3,
        "other_only": 1,
        "neither": 1,
    }
    assert h["difference_pct"] == pytest.approx(100 * (4 / 6 - 2 / 6))
    assert h["p_value"] == pytest.approx(2 * (1 + 4) / 2**4)  # b=3, c=1: 0.625
    # R vs X on tasks 1-5 only: both {2, 3}, R only {1}, X only {4}, neither {5}
    assert {k: x[k] for k in ("n_tasks", "both", "reference_only", "other_only", "neither")} == {
        "n_tasks": 5,
        "both": 2,
        "reference_only": 1,
        "other_only": 1,
        "neither": 1,
    }
    assert x["difference_pct"] == pytest.approx(0.0) and x["p_value"] == 1.0
    # per bin: hard {1, 2}, medium {3, 4}, easy {5, 6} (7 is not shared)
    hb = h["by_difficulty"]
    assert hb["hard"] == {
        "n_tasks": 2,
        "both": 1,
        "reference_only": 1,
        "other_only": 0,
        "neither": 0,
        "difference_pct": 50.0,
        "p_value": 1.0,
    }
    assert hb["medium"] == {
        "n_tasks": 2,
        "both": 0,
        "reference_only": 1,
        "other_only": 1,
        "neither": 0,
        "difference_pct": 0.0,
        "p_value": 1.0,
    }
    assert hb["easy"] == {
        "n_tasks": 2,
        "both": 0,
        "reference_only": 1,
        "other_only": 0,
        "neither": 1,
        "difference_pct": 50.0,
        "p_value": 1.0,
    }
    assert hb["unbinned"] == 0
    assert x["by_difficulty"]["easy"] == {
        "n_tasks": 1,
        "both": 0,
        "reference_only": 0,
        "other_only": 0,
        "neither": 1,
        "difference_pct": 0.0,
        "p_value": 1.0,
    }


def test_paired_significant_difference(episode):
    # 10 shared tasks: the reference alone solves 9, the baseline alone 1: p = 0.021484375.
    ref = [episode(t, "success" if t < 9 else "collision") for t in range(10)]
    other = [episode(t, "success" if t == 9 else "timeout") for t in range(10)]
    pair = aggregate({"R": ref, "B": other}, reference="R")["paired"]["against"]["B"]
    assert (pair["reference_only"], pair["other_only"]) == (9, 1)
    assert pair["difference_pct"] == pytest.approx(80.0)
    assert pair["p_value"] == pytest.approx(0.021484375)
    assert pair["by_difficulty"]["hard"]["n_tasks"] == 0
    assert pair["by_difficulty"]["hard"]["difference_pct"] is None
    assert pair["by_difficulty"]["unbinned"] == 10


def test_paired_default_reference_and_absent_reference(three_agents, episode):
    assert aggregate(three_agents)["paired"] is None  # no WayPtNav-ReachabilityCost
    runs = {
        paper.REACHABILITY: [episode(1), episode(2, "collision")],
        "other": [episode(1, "timeout"), episode(2, "collision")],
    }
    pairs = aggregate(runs)["paired"]
    assert pairs["reference"] == paper.REACHABILITY
    assert pairs["against"]["other"]["reference_only"] == 1
    assert aggregate(three_agents, reference="B")["paired"]["against"]["A"]["n_tasks"] == 5


def test_no_common_success_gives_no_means(episode):
    agg = aggregate({"A": [episode(1, "success")], "B": [episode(1, "collision")]})
    assert agg["common_success_tasks"] == 0
    assert agg["agents"]["A"]["time_s"] == {"mean": None, "std": None, "n": 0}


def test_duplicate_task_is_an_error(episode):
    with pytest.raises(ValueError, match="more than once"):
        aggregate({"A": [episode(1), episode(1)]})


def test_sweep_success_per_frequency(episode):
    runs = {
        4.0: {"R": [episode(1), episode(2, "collision")], "H": [episode(1, "timeout")]},
        0.67: {"R": [episode(1), episode(2)]},
    }
    s = sweep(runs)
    assert s["frequencies_hz"] == [0.67, 4.0]
    assert s["agents"]["R"]["success_pct"] == [100.0, 50.0]
    assert s["agents"]["H"] == {
        "success_pct": [None, 0.0],
        "n_episodes": [0, 1],
        "n_success": [0, 0],
        "success_ci95_pct": [None, pytest.approx([0.0, 79.3451], abs=1e-3)],
    }
    assert s["agents"]["R"]["n_success"] == [2, 1]


def test_document_is_strict_json_and_self_consistent(three_agents):
    doc = metrics_document(
        three_agents,
        {0: 0.1, 1: 0.25, 2: 0.3, 3: 0.35, 4: float("nan")},
        {4.0: three_agents},
        meta={"building": "synthetic"},
    )
    loaded = json.loads(json.dumps(doc, allow_nan=False))
    check_document(loaded)
    assert loaded["agents"] == ["A", "B", "C"]
    assert loaded["difficulty"] == {
        "0": "hard",
        "1": "medium",
        "2": "medium",
        "3": "easy",
        "4": None,
    }
    record = loaded["episodes"]["A"][0]
    assert len(record["path"]) == 9  # samples 0, 5, ..., 40 of 41
    assert record["path"][-1][0] == pytest.approx(three_agents["A"][0]["states"][-1][0], abs=1e-3)
    # aggregating the stored records reproduces the stored aggregate
    assert aggregate(loaded["episodes"], loaded["expert_min_distance_m"]) == loaded["aggregate"]
    assert loaded["sweep"]["agents"]["C"]["success_pct"] == [60.0]
    assert loaded["sweep"]["agents"]["C"]["n_success"] == [3]
    assert loaded["sweep"]["agents"]["C"]["success_ci95_pct"] == [
        pytest.approx([100 * x for x in wilson_interval(3, 5)])
    ]
    assert loaded["version"] == 2 and loaded["aggregate"]["paired"] is None


def test_document_paired_reference_keyword(three_agents):
    doc = metrics_document(three_agents, reference="A")
    pairs = json.loads(json.dumps(doc, allow_nan=False))["aggregate"]["paired"]
    # A vs C on tasks 0-4: both {0, 2, 3}, A only {1}, C only {}, neither {4}
    assert pairs["against"]["C"] == {
        "n_tasks": 5,
        "both": 3,
        "reference_only": 1,
        "other_only": 0,
        "neither": 1,
        "difference_pct": 20.0,
        "p_value": 1.0,
        "by_difficulty": {
            b: {
                "n_tasks": 0,
                "both": 0,
                "reference_only": 0,
                "other_only": 0,
                "neither": 0,
                "difference_pct": None,
                "p_value": 1.0,
            }
            for b in ("hard", "medium", "easy")
        }
        | {"unbinned": 5},
    }


@pytest.mark.parametrize("version", [1, 99])
def test_check_document_rejects_other_formats(version):
    with pytest.raises(ValueError, match="version"):
        check_document({"format": "reachnav.metrics", "version": version})
    assert check_document({"format": "reachnav.metrics", "version": 2})
