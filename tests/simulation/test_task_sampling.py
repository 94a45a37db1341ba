"""Task sampling rules, determinism, JSON form and validation errors."""

import json

import numpy as np
import pytest

from pipelines.simulation import Task, TaskError, TaskRules, sample_tasks, validate_task
from pipelines.simulation.tasks import path_box
from pipelines.world.occupancy import OccupancyMap


def brute_clearance(map: OccupancyMap, xy) -> float:
    """Distance from a point to the nearest occupied cell centre less the robot radius, by hand."""
    iy, ix = np.nonzero(map.occupied)
    cx, cy = (ix + 0.5) * map.resolution, (iy + 0.5) * map.resolution
    return float(np.hypot(cx - xy[0], cy - xy[1]).min()) - map.robot_radius


@pytest.fixture(scope="module")
def tasks(two_rooms):
    return sample_tasks(two_rooms, 40, seed=3)


def test_tasks_respect_clearance_and_distance_rules(two_rooms, tasks):
    rules = TaskRules()
    for t in tasks:
        assert brute_clearance(two_rooms, t.start[:2]) > rules.start_clearance
        assert brute_clearance(two_rooms, t.goal) > rules.goal_clearance
        straight = np.hypot(t.goal[0] - t.start[0], t.goal[1] - t.start[1])
        # geodesic >= straight line, so the 6 m cap bounds the straight distance exactly
        assert straight <= rules.max_geodesic
        geo = two_rooms.geodesic_at(t.goal, np.array(t.start[:2]))  # solved from the goal side
        assert rules.min_geodesic - 0.05 <= geo <= rules.max_geodesic + 0.05
        assert geo - straight > 0.0
        assert -np.pi <= t.start[2] < np.pi
        validate_task(two_rooms, t)


def test_detour_rule_rejects_straight_tasks(pillar_room):
    # detour > u with u ~ U(0, 0.5) means P(detour < 0.1) <= P(u < 0.1) = 0.2; without the rule
    # most pairs in this room see each other (detour ~ 0)
    def short_detours(ts):
        d = [
            pillar_room.geodesic_at(t.goal, np.array(t.start[:2]))
            - np.hypot(t.goal[0] - t.start[0], t.goal[1] - t.start[1])
            for t in ts
        ]
        return np.mean(np.array(d) < 0.1)

    assert short_detours(sample_tasks(pillar_room, 40, seed=3)) <= 0.35
    assert (
        short_detours(sample_tasks(pillar_room, 40, seed=3, rules=TaskRules(detour_max=0.0))) >= 0.5
    )


def test_headings_cover_the_circle(tasks):
    phi = np.array([t.start[2] for t in tasks])
    assert phi.min() < -2.0 and phi.max() > 2.0


def test_sampling_is_deterministic_per_seed(two_rooms, tasks):
    assert sample_tasks(two_rooms, 40, seed=3) == tasks
    assert sample_tasks(two_rooms, 40, seed=4) != tasks


def test_task_ids_and_building_name(two_rooms, tasks):
    assert [t.task_id for t in tasks[:3]] == ["two_rooms-0000", "two_rooms-0001", "two_rooms-0002"]
    named = sample_tasks(two_rooms, 2, seed=0, building_name="area1")
    assert [t.task_id for t in named] == ["area1-0000", "area1-0001"]
    assert all(t.building == "area1" for t in named)


def test_no_room_for_tasks_is_a_clear_error(room_map):
    tiny = room_map(20, 20, "closet")  # 1 m square: nothing 0.68 m from walls
    with pytest.raises(TaskError, match="closet: no cell"):
        sample_tasks(tiny, 3, seed=0)
    small = room_map(34, 34, "box")  # free core ~0.3 m across < min_geodesic
    with pytest.raises(TaskError, match=r"box: found only 0 of 3 tasks after 60 start attempts"):
        sample_tasks(small, 3, seed=0)


def test_rules_are_validated():
    with pytest.raises(TaskError, match="min_geodesic"):
        TaskRules(min_geodesic=7.0)
    with pytest.raises(TaskError, match="goal_radius"):
        TaskRules(min_geodesic=0.2)


def test_task_json_round_trip():
    t = Task("b-0007", "b", (1.025, 2.5, -0.3), (4.0, 0.75))
    d = json.loads(json.dumps(t.to_dict()))
    assert d == {
        "task_id": "b-0007",
        "building": "b",
        "start": [1.025, 2.5, -0.3],
        "goal": [4.0, 0.75],
    }
    assert Task.from_dict(d) == t
    np.testing.assert_array_equal(t.start_state(), [1.025, 2.5, 0.0, -0.3])
    with pytest.raises(TaskError, match="b-0007: missing field 'goal'"):
        Task.from_dict({"task_id": "b-0007", "building": "b", "start": [0, 0, 0]})


@pytest.mark.parametrize(
    "start, goal, reason",
    [
        ((-1.0, 1.0, 0.0), (1.0, 1.0), "start .* is outside the map"),
        ((3.05, 1.0, 0.0), (1.0, 1.0), "start .* is inside the obstacles"),
        ((1.0, 1.0, 0.0), (1.0, 0.1), "goal .* is inside the obstacles"),
        ((1.0, 1.0, 0.0), (9.0, 1.0), "goal .* is outside the map"),
        ((1.0, 1.0, 0.0), (5.0, 1.0), "no collision-free path"),
    ],
)
def test_validate_task_names_the_task(sealed_rooms, start, goal, reason):
    with pytest.raises(ValueError, match=f"task sealed-0042: {reason}"):
        validate_task(sealed_rooms, Task("sealed-0042", "sealed", start, goal))


def test_windowed_geodesic_equals_the_full_map_field(two_rooms):
    from pipelines.simulation.tasks import _local_geodesic, _window

    start = (1.025, 1.025)
    rows, cols = _window(two_rooms, start, 3.0)
    local = _local_geodesic(two_rooms, start, rows, cols)
    full = two_rooms.geodesic_distance(start)[rows, cols]
    near = full <= 3.0
    assert near.sum() > 1000
    np.testing.assert_allclose(local[near], full[near], atol=1e-9)


def test_starts_per_goal_share_a_goal_and_obey_the_rules(two_rooms):
    rules = TaskRules()
    tasks = sample_tasks(two_rooms, 12, seed=5, starts_per_goal=4)
    assert len(tasks) == 12 and len({t.task_id for t in tasks}) == 12
    groups = {}
    for t in tasks:
        groups.setdefault(t.goal_id, []).append(t)
    assert all(t.goal_id for t in tasks) and len(groups) <= 6  # up to 4 starts a goal
    assert max(len(g) for g in groups.values()) == 4
    for group in groups.values():
        assert len({t.goal for t in group}) == 1 and len({t.start for t in group}) == len(group)
        for t in group:
            geo = float(two_rooms.geodesic_at(np.array(t.goal), np.array(t.start[:2])))
            assert brute_clearance(two_rooms, t.start[:2]) > rules.start_clearance
            assert rules.min_geodesic <= geo <= rules.max_geodesic + 0.05
    assert sample_tasks(two_rooms, 12, seed=5, starts_per_goal=4) == tasks


def test_one_start_per_goal_keeps_the_old_tasks(two_rooms, tasks):
    again = sample_tasks(two_rooms, 40, seed=3, starts_per_goal=1)
    assert again == tasks and not any(t.goal_id for t in again)
    assert "goal_id" not in again[0].to_dict()
    shared = Task("b-1", "b", (1.0, 1.0, 0.0), (2.0, 2.0), "b-g0")
    assert Task.from_dict(json.loads(json.dumps(shared.to_dict()))) == shared


def test_path_box_holds_a_path_that_leaves_the_start_goal_box():
    # a U-shaped corridor: start and goal at the bottom of its two arms, the way round at the top
    occ = np.ones((80, 80), bool)
    occ[5:75, 5:25] = False  # left arm, x 0.25 to 1.25 m, y 0.25 to 3.75 m
    occ[5:75, 55:75] = False  # right arm
    occ[55:75, 5:75] = False  # the bend at the top, y 2.75 to 3.75 m
    u = OccupancyMap(occ, 0.05, name="u")
    x0, x1, y0, y1 = path_box(u, (0.75, 0.75, 0.0), (3.25, 0.75))
    assert x0 <= 0.75 and x1 >= 3.25 and y0 <= 0.75
    assert y1 > 3.0  # the path climbs to the bend, far outside the start-goal box (y = 0.75)


@pytest.mark.parametrize(
    "task_id, goal_id, field",
    [
        ("../../../../x", "", "task_id"),
        ("a/b", "", "task_id"),
        ("ok", "../g", "goal_id"),
        (".hidden", "", "task_id"),
    ],
)
def test_validate_task_refuses_ids_that_are_paths(sealed_rooms, task_id, goal_id, field):
    task = Task(task_id, "sealed", (1.0, 1.0, 0.0), (2.0, 1.0), goal_id)
    with pytest.raises(TaskError, match=f"{field} .* is not a valid name"):
        validate_task(sealed_rooms, task)


def test_validate_task_accepts_safe_ids(sealed_rooms):
    validate_task(
        sealed_rooms, Task("sealed-0042.v2_x", "sealed", (1.0, 1.0, 0.0), (2.0, 1.0), "sealed-g7")
    )
