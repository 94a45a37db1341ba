"""Navigation tasks and the closed-loop episode runner shared by the expert and learned planners."""

from pipelines.simulation.episode import (
    EpisodeResult,
    Plan,
    Planner,
    goal_distance,
    goal_metric,
    run_episode,
)
from pipelines.simulation.tasks import Task, TaskError, TaskRules, sample_tasks, validate_task

__all__ = [
    "EpisodeResult",
    "Plan",
    "Planner",
    "Task",
    "TaskError",
    "TaskRules",
    "goal_distance",
    "goal_metric",
    "run_episode",
    "sample_tasks",
    "validate_task",
]
