"""Which training tasks evaluate drives: shared among the buildings, spread over each."""

from pipelines.stages.common import training_sample


def _task(i: int, building: str, split: str = "train", reachable: bool = True) -> dict:
    return {
        "task_id": f"{building}-{i}",
        "building": building,
        "split": split,
        "reachable": reachable,
    }


def test_training_sample_spreads_over_each_building_and_keeps_only_reachable_training_tasks():
    tasks = [_task(i, "a") for i in range(8)] + [_task(i, "b") for i in range(2)]
    tasks += [_task(9, "a", reachable=False), _task(0, "t", split="test")]
    picked = [t["task_id"] for t in training_sample(tasks, 3)]
    assert picked == ["a-0", "a-4", "b-0"]
    assert [t["task_id"] for t in training_sample(tasks, 5)] == ["a-0", "a-2", "a-5", "b-0", "b-1"]
    assert training_sample(tasks, 0) == []
    assert len(training_sample(tasks, 100)) == 10
