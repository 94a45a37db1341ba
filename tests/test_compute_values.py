"""compute-values' task handling: TTR windows over the paths, goals shared by starts, flags."""

import numpy as np
import pytest

from pipelines.config import ConfigError, ValuesConfig
from pipelines.reachability import solve_ttr
from pipelines.reachability.windows import GridSpec, state_grid
from pipelines.stages.compute_values import _reachable, goal_groups
from pipelines.world.occupancy import OccupancyMap


@pytest.fixture(scope="module")
def u_corridor():
    """A U of 1 m corridors: start and goal at the feet of its arms, 2.5 m apart, the way 6.5 m."""
    occ = np.ones((80, 80), bool)
    occ[5:75, 5:25] = False
    occ[5:75, 55:75] = False
    occ[55:75, 5:75] = False
    return OccupancyMap(occ, 0.05, robot_radius=0.18, name="u")


def test_ttr_window_holds_the_way_round_and_the_task_stays_reachable(u_corridor):
    vcfg = ValuesConfig(v_cells=5, v_lo=-0.15, v_hi=0.75, phi_cells=12, window_margin=0.3)
    group = {"goal": [3.25, 0.75], "starts": [[0.75, 0.75, np.pi / 2]], "task_ids": ["u-0"]}
    grid = state_grid(u_corridor, GridSpec.of(vcfg), group["starts"], group["goal"])
    assert grid.hi[1] >= 3.5  # a start-goal box plus margin would end at y = 1.05
    xy = np.stack(grid.xy_nodes(), axis=-1)
    vf = solve_ttr(
        grid,
        u_corridor.is_free(xy),
        group["goal"],
        0.1,
        cap=100.0,
        clearance=u_corridor.distance_to_obstacles(xy),
    )
    ttr = float(vf.interpolate(np.array([[0.75, 0.75, 0.0, np.pi / 2]]))[0])
    assert 6.0 / 0.55 < ttr < 30.0  # at least the 6 m way at top speed less the disturbance


def test_goal_groups_share_one_unit_and_reject_conflicting_goals():
    tasks = [
        {
            "task_id": f"b-{i}",
            "building": "b",
            "start": [i, 0.0, 0.0],
            "goal": [5.0, 5.0],
            "goal_id": "b-g0",
        }
        for i in range(3)
    ]
    tasks.append({"task_id": "b-3", "building": "b", "start": [1.0, 1.0, 0.0], "goal": [2.0, 2.0]})
    groups = goal_groups(tasks)
    assert list(groups) == ["ttr-b-g0", "ttr-b-3"]
    assert groups["ttr-b-g0"]["task_ids"] == ["b-0", "b-1", "b-2"]
    tasks[1] = {**tasks[1], "goal": [4.0, 5.0]}
    with pytest.raises(ConfigError, match="b-1"):
        goal_groups(tasks)


def test_unreachable_tasks_are_flagged_not_dropped():
    tasks = [
        {"task_id": "a", "building": "b", "start": [0, 0, 0], "goal": [1, 1]},
        {"task_id": "c", "building": "b", "start": [0, 0, 0], "goal": [2, 2]},
    ]
    results = {
        "ttr-a": {"start_ttr": {"a": 7.5}, "cap": 50.0},
        "ttr-c": {"start_ttr": {"c": 50.0}, "cap": 50.0},
    }
    flagged, unreachable = _reachable(tasks, results)
    assert [t["task_id"] for t in flagged] == ["a", "c"]
    assert [t["reachable"] for t in flagged] == [True, False]
    assert [t["task_id"] for t in unreachable] == ["c"] and "unreachable" in unreachable[0][
        "reason"
    ]


def test_a_value_map_too_large_for_memory_is_refused_before_allocation(u_corridor):
    from types import SimpleNamespace

    from pipelines.stages.compute_values import BYTES_PER_NODE, check_memory

    vcfg = ValuesConfig(xy_spacing=0.1, ttc_spacing=0.05, v_cells=7, phi_cells=16)
    cfg = SimpleNamespace(values=vcfg, source="big.yaml")
    building = SimpleNamespace(name="u", map=u_corridor)
    nodes = 81 * 81 * 7 * 16  # 4 x 4 m at 0.05 m
    check_memory(cfg, [("train", building)], workers=2, available=2 * nodes * BYTES_PER_NODE)
    with pytest.raises(
        ConfigError,
        match=r"big.yaml: building u: its TTC value map has "
        r"81 x 81 x 7 x 16 nodes, .* on 2 workers",
    ):
        check_memory(cfg, [("train", building)], workers=2, available=nodes * BYTES_PER_NODE)
