"""Which tasks evaluate drives: training tasks in turn from each training building."""

from pipelines.stages.common import training_sample


def _task(i: int, building: str, split: str = "train", reachable: bool = True) -> dict:
    return {
        "task_id": f"{building}-{i}",
        "building": building,
        "split": split,
        "reachable": reachable,
    }


def test_training_sample_takes_buildings_in_turn_and_only_reachable_training_tasks():
    tasks = [_task(i, "a") for i in range(4)] + [_task(i, "b") for i in range(2)]
    tasks += [_task(9, "a", reachable=False), _task(0, "t", split="test")]
    picked = [t["task_id"] for t in training_sample(tasks, 5)]
    assert picked == ["a-0", "b-0", "a-1", "b-1", "a-2"]
    assert training_sample(tasks, 0) == []
    assert len(training_sample(tasks, 100)) == 6
