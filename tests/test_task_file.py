"""Issue 13: task ids from a tasks file are names, not paths, and unique in the file."""

import json

import pytest

from pipelines.config import ConfigError
from pipelines.stages.compute_values import read_task_file

BY_NAME = {"b": ("train", None)}


def _file(tmp_path, tasks):
    path = tmp_path / "tasks.json"
    path.write_text(json.dumps(tasks))
    return path


def _task(**fields):
    return {"building": "b", "start": [1, 1, 0], "goal": [2, 2], **fields}


@pytest.mark.parametrize(
    "tasks, needle",
    [
        ([_task(task_id="../../../../x")], "task 0: task_id: '../../../../x' is not a valid name"),
        ([_task(task_id="a/b")], "task 0: task_id: 'a/b' is not a valid name"),
        ([_task(task_id=".x")], "task 0: task_id: '.x' is not a valid name"),
        ([_task(task_id=None)], "task 0: task_id: None is not a valid name"),
        ([_task(task_id="a", goal_id="../../g")], "task 0: goal_id: '../../g' is not a valid name"),
        ([_task(task_id="a"), _task(task_id="a")], "task 1: task_id 'a' is already used by task 0"),
        ([_task(), _task(task_id="b-0000")], "task 1: task_id 'b-0000' is already used by task 0"),
        (["oops"], "task 0: expected an object"),
    ],
)
def test_bad_task_ids_name_the_file_field_and_value(tmp_path, tasks, needle):
    path = _file(tmp_path, tasks)
    with pytest.raises(ConfigError) as err:
        read_task_file(path, BY_NAME)
    assert needle in str(err.value) and str(path) in str(err.value)


def test_safe_ids_and_defaults_are_read(tmp_path):
    path = _file(tmp_path, [_task(), _task(task_id="t.1", goal_id="g_1"), _task(task_id=7)])
    tasks = read_task_file(path, BY_NAME)
    assert [(t.task_id, t.goal_id) for t in tasks] == [("b-0000", ""), ("t.1", "g_1"), ("7", "")]
