"""Issue 32: a task that starts solved, off the map, in a wall or at NaN is refused where it enters
(compute-values), naming the task and the rule, for task files and sampled tasks alike."""

import json
import math

import pytest
from click.testing import CliRunner

from pipelines.config import load_config
from pipelines.simulation import Task, TaskError
from pipelines.simulation.tasks import sample_tasks, validate_tasks
from pipelines.stages import common
from reachnav_cli.main import cli

TINY = "tests/data/tiny.yaml"
GOAL = (1.0, 1.0)


def _task(start, goal=GOAL, task_id="t-0") -> Task:
    return Task(task_id, "corridor", tuple(start), tuple(goal))


@pytest.mark.parametrize(
    "start, goal, rule",
    [
        ((1.0, 1.0, 0.0), GOAL, "lies within the goal radius"),
        ((1.2, 1.0, 0.0), GOAL, "lies within the goal radius"),
        ((1.0, 1.29, 0.0), GOAL, "lies within the goal radius"),
        ((math.nan, 1.0, 0.0), GOAL, "non-finite coordinate"),
        ((2.0, 1.0, math.inf), GOAL, "non-finite coordinate"),
        ((2.0, 1.0, 0.0), (math.nan, 1.0), "non-finite coordinate"),
        ((9.0, 1.0, 0.0), GOAL, "outside the map"),
        ((0.1, 1.0, 0.0), GOAL, "inside the obstacles"),
    ],
)
def test_a_degenerate_task_is_an_error_naming_the_task_and_the_rule(corridor, start, goal, rule):
    good = _task((3.0, 1.0, 0.0), task_id="ok-0")
    bad = _task(start, goal, task_id="bad-1")
    with pytest.raises(TaskError) as err:
        validate_tasks([good, bad], {"corridor": corridor}, 0.3, "tasks.json")
    message = str(err.value)
    assert message.startswith("tasks.json: task bad-1: ") and rule in message


def test_a_start_just_beyond_the_goal_radius_is_kept(corridor):
    validate_tasks([_task((1.4, 1.0, 0.0))], {"corridor": corridor}, 0.3, "tasks.json")


@pytest.mark.parametrize("start", [[True, 1.0, 0.0], ["1", 1, 0], [10**400, 1, 0], [[1], 1, 0]])
def test_a_start_that_is_not_three_numbers_is_refused(start):
    with pytest.raises(TaskError, match="of numbers"):
        Task.from_dict({"task_id": "t", "building": "b", "start": start, "goal": [1, 1]})


def _cli(tmp_path, *args):
    base = ["--config", TINY, "--workspace", str(tmp_path / "ws"), "--quiet", "--workers", "1"]
    return CliRunner().invoke(cli, [*base, *args])


def _normal_tasks() -> list[dict]:
    """One sampled task in each of the tiny config's buildings, as a task file writes them."""
    cfg = load_config(TINY)
    out = []
    for _, b in common.buildings_of(cfg):
        (t,) = sample_tasks(b.map, 1, seed=0, building_name=b.name)
        out.append({"building": t.building, "start": list(t.start), "goal": list(t.goal)})
    return out


def _refused(result, *needles) -> None:
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    (line,) = result.output.splitlines()  # one error line, no traceback
    assert line.startswith("reachnav: error: ") and all(n in line for n in needles), line


def test_compute_values_refuses_a_task_file_task_whose_start_is_its_goal(tmp_path):
    tasks = _normal_tasks()
    first = tasks[0]
    tasks.append(
        {"building": first["building"], "start": [*first["goal"], 0.0], "goal": first["goal"]}
    )
    path = tmp_path / "tasks.json"
    path.write_text(json.dumps(tasks))
    result = _cli(tmp_path, "--tasks", str(path), "compute-values")
    _refused(result, str(path), f"task {first['building']}-0002", "within the goal radius")
    assert not list((tmp_path / "ws").glob("compute-values/*/manifest.json"))


def test_compute_values_refuses_a_sampled_task_that_starts_solved(tmp_path, monkeypatch):
    import pipelines.simulation.tasks as tasks_module

    def solved(map, n, seed, rules, building_name, starts_per_goal):
        goal = sample_tasks(map, 1, seed, rules, building_name)[0].goal
        return [Task(f"{building_name}-0000", building_name, (*goal, 0.0), goal)]

    monkeypatch.setattr(tasks_module, "sample_tasks", solved)
    result = _cli(tmp_path, "compute-values")
    _refused(result, "tiny.yaml", "task procedural-1-0000", "within the goal radius")


def test_a_goal_radius_that_sampled_tasks_could_start_in_is_a_rule_error(tmp_path):
    result = _cli(tmp_path, "--set", "generate.goal_radius=1.5", "compute-values")
    _refused(result, "tasks.min_geodesic 1.0", "generate.goal_radius 1.5")
