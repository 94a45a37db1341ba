"""Task sampling rules, determinism, JSON form and validation errors."""

import json

import numpy as np
import pytest

from pipelines.simulation import Task, TaskError, TaskRules, sample_tasks, validate_task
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
