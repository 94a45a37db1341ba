"""Navigation tasks: a start pose and a goal in a building, sampled by the paper's rules."""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from pipelines.config import GenerateConfig, TasksConfig
from pipelines.errors import ReachnavError
from pipelines.world.occupancy import OccupancyMap


class TaskError(ReachnavError, ValueError):
    """A task that cannot be sampled or used on its map."""


@dataclass(frozen=True)
class Task:
    """Start pose (x, y, phi) and goal (x, y) in a building's world frame; starts at rest.

    Tasks with the same `goal_id` share one goal, and so one TTR map; empty means its own.
    """

    task_id: str
    building: str
    start: tuple[float, float, float]
    goal: tuple[float, float]
    goal_id: str = ""

    def start_state(self) -> np.ndarray:
        """The initial car state (x, y, v = 0, phi)."""
        x, y, phi = self.start
        return np.array([x, y, 0.0, phi])

    def to_dict(self) -> dict:
        """As JSON: {task_id, building, start: [x, y, phi], goal: [x, y]} (+ goal_id if shared)."""
        out = {
            "task_id": self.task_id,
            "building": self.building,
            "start": [float(v) for v in self.start],
            "goal": [float(v) for v in self.goal],
        }
        return {**out, "goal_id": self.goal_id} if self.goal_id else out

    @classmethod
    def from_dict(cls, d: dict) -> Task:
        """Inverse of to_dict; names the missing or malformed field."""
        for key in ("task_id", "building", "start", "goal"):
            if key not in d:
                raise TaskError(f"task {d.get('task_id', '?')}: missing field '{key}'")
        start, goal = d["start"], d["goal"]
        if not (_numbers(start, 3) and _numbers(goal, 2)):
            raise TaskError(
                f"task {d['task_id']}: expected start [x, y, phi] and goal [x, y] of numbers, "
                f"got start {start!r} and goal {goal!r}"
            )
        return cls(
            str(d["task_id"]),
            str(d["building"]),
            tuple(float(v) for v in start),
            tuple(float(v) for v in goal),
            str(d.get("goal_id") or ""),
        )


def _numbers(values, n: int) -> bool:
    """True for a list or tuple of n numbers a float holds (NaN, inf: left to validate_task)."""
    if not isinstance(values, (list, tuple)) or len(values) != n:
        return False
    return all(
        isinstance(v, float)
        or (isinstance(v, int) and not isinstance(v, bool) and abs(v) <= sys.float_info.max)
        for v in values
    )


@dataclass(frozen=True)
class TaskRules:
    """Sampling rules (docs/paper.md): clearances are signed distances to the dilated obstacles (m).

    A goal is kept when its geodesic distance g from the start lies in [min_geodesic, max_geodesic]
    and g - |goal - start| > u with u ~ U(0, detour_max) drawn per task (the path must bend).
    min_geodesic keeps tasks from starting inside the goal_radius success disc.
    """

    start_clearance: float = TasksConfig.start_clearance
    goal_clearance: float = TasksConfig.goal_clearance
    max_geodesic: float = TasksConfig.max_geodesic
    min_geodesic: float = TasksConfig.min_geodesic
    detour_max: float = TasksConfig.detour_max
    goal_radius: float = GenerateConfig.goal_radius
    attempts_per_task: int = 20

    def __post_init__(self):
        if not 0.0 <= self.min_geodesic < self.max_geodesic:
            raise TaskError(
                f"task rules: need 0 <= min_geodesic < max_geodesic, got "
                f"{self.min_geodesic} and {self.max_geodesic}"
            )
        if self.min_geodesic <= self.goal_radius:
            raise TaskError(
                f"task rules: tasks.min_geodesic {self.min_geodesic} must exceed "
                f"generate.goal_radius {self.goal_radius}, else a task may start solved"
            )
        if self.detour_max < 0 or self.attempts_per_task < 1:
            raise TaskError(
                f"task rules: need detour_max >= 0 and attempts_per_task >= 1, got "
                f"{self.detour_max} and {self.attempts_per_task}"
            )


def sample_tasks(
    map: OccupancyMap,
    n: int,
    seed: int,
    rules: TaskRules = TaskRules(),
    building_name: str | None = None,
    starts_per_goal: int = 1,
) -> list[Task]:
    """n tasks on the map, deterministic for the seed; starts and goals are cell centres.

    Each attempt draws a start cell with clearance and a uniform heading in [-pi, pi) (as the
    paper), fast-marches once from the start (over the window that max_geodesic can reach) and
    draws the goal uniformly among the cells that satisfy the rules; a start with none is dropped.
    With starts_per_goal > 1, each goal gets up to that many starts drawn by the same rules
    (sharing a goal_id, so one TTR map serves them all).
    Raises TaskError after n * rules.attempts_per_task attempts.
    """
    if starts_per_goal < 1:
        raise TaskError(f"starts_per_goal must be >= 1, got {starts_per_goal}")
    name = building_name or map.name
    rng = np.random.default_rng(seed)
    starts = np.flatnonzero(map.signed_distance.ravel() > rules.start_clearance)
    if starts.size == 0:
        raise TaskError(
            f"{name}: no cell is more than {rules.start_clearance} m from the dilated "
            f"obstacles, so no task can start there"
        )
    attempts = n * rules.attempts_per_task
    cells = rng.choice(starts, size=attempts)
    headings = rng.uniform(-np.pi, np.pi, size=attempts)
    detours = rng.uniform(0.0, rules.detour_max, size=attempts)
    xs, ys = map.cell_centers()
    tasks: list[Task] = []
    for cell, phi, u in zip(cells, headings, detours, strict=True):
        if len(tasks) == n:
            break
        iy, ix = np.unravel_index(cell, map.shape)
        start = (float(xs[ix]), float(ys[iy]))
        goal = _draw_goal(map, start, u, rules, rng)
        if goal is None:
            continue
        group = f"{name}-g{len(tasks):04d}" if starts_per_goal > 1 else ""
        starts = [(*start, float(phi))]
        starts += _more_starts(map, goal, min(starts_per_goal, n - len(tasks)) - 1, rules, rng)
        for s in starts:
            tasks.append(Task(f"{name}-{len(tasks):04d}", name, s, goal, group))
    if len(tasks) < n:
        raise TaskError(
            f"{name}: found only {len(tasks)} of {n} tasks after {attempts} start "
            f"attempts; the map has too little room for the rules {rules}"
        )
    return tasks


def _draw_goal(
    map: OccupancyMap, start, u: float, rules: TaskRules, rng
) -> tuple[float, float] | None:
    """A goal cell centre satisfying the rules from this start, or None when there is none."""
    rows, cols = _window(map, start, rules.max_geodesic)
    geo = _local_geodesic(map, start, rows, cols)
    xs, ys = map.cell_centers()
    gx, gy = np.meshgrid(xs[cols], ys[rows])
    straight = np.hypot(gx - start[0], gy - start[1])
    ok = (
        (map.signed_distance[rows, cols] > rules.goal_clearance)
        & (geo >= rules.min_geodesic)
        & (geo <= rules.max_geodesic)
        & (geo - straight > u)
    )
    candidates = np.flatnonzero(ok)
    if candidates.size == 0:
        return None
    pick = candidates[rng.integers(candidates.size)]
    return float(gx.flat[pick]), float(gy.flat[pick])


def _more_starts(map: OccupancyMap, goal, k: int, rules: TaskRules, rng) -> list[tuple]:
    """Up to k more start poses for a goal, drawn by the rules that drew the first one."""
    if k <= 0:
        return []
    geo = map.geodesic_distance(goal)
    xs, ys = map.cell_centers()
    straight = np.hypot(xs[None, :] - goal[0], ys[:, None] - goal[1])
    ok = (
        (map.signed_distance > rules.start_clearance)
        & (geo >= rules.min_geodesic)
        & (geo <= rules.max_geodesic)
    )
    out = []
    for u in rng.uniform(0.0, rules.detour_max, size=k):
        cells = np.flatnonzero(ok & (geo - straight > u))
        if cells.size == 0:
            continue
        iy, ix = np.unravel_index(cells[rng.integers(cells.size)], map.shape)
        out.append((float(xs[ix]), float(ys[iy]), float(rng.uniform(-np.pi, np.pi))))
    return out


def path_box(map: OccupancyMap, start, goal, slack_m: float = 0.2) -> tuple[float, ...]:
    """(x0, x1, y0, y1) around every cell on a path from start to goal at most slack_m longer
    than the shortest one; the cells of both ends when the goal cannot be reached."""
    pts = np.array([start[:2], goal[:2]], float)
    best = map.geodesic_at(np.asarray(goal, float), pts[0])
    if np.isfinite(best):
        total = map.geodesic_distance(goal) + map.geodesic_distance(pts[0])
        iy, ix = np.nonzero(total <= best + slack_m)
        xs, ys = map.cell_centers()
        pts = np.vstack([pts, np.column_stack([xs[ix], ys[iy]])])
    return pts[:, 0].min(), pts[:, 0].max(), pts[:, 1].min(), pts[:, 1].max()


def _local_geodesic(map: OccupancyMap, start, rows: slice, cols: slice) -> np.ndarray:
    """Geodesic distance from the start over a window of the map, exact up to its half-width.

    Paths that short never leave the window, so fast marching on it alone gives the same values,
    without solving (and caching in the map) one full-map field per sampled start.
    """
    x0, y0 = map.origin
    local = OccupancyMap(
        ~map.free[rows, cols],
        map.resolution,
        robot_radius=0.0,
        name=map.name,
        origin=(x0 + cols.start * map.resolution, y0 + rows.start * map.resolution),
    )
    return local.geodesic_distance(start)


def _window(map: OccupancyMap, xy, radius: float) -> tuple[slice, slice]:
    """Row and column slices of the cells within `radius` (a box) of a point."""
    iy, ix = map.to_cell(np.asarray(xy, float))
    r = int(np.ceil(radius / map.resolution)) + 1
    ny, nx = map.shape
    return slice(max(iy - r, 0), min(iy + r + 1, ny)), slice(max(ix - r, 0), min(ix + r + 1, nx))


def check_task_names(task: Task) -> None:
    """Raise TaskError unless the task id and goal id are safe names (they become folder names)."""
    from pipelines.config import SAFE_NAME, SAFE_NAME_RULE

    for field_name, value in (("task_id", task.task_id), ("goal_id", task.goal_id)):
        if field_name == "goal_id" and not value:
            continue
        if not isinstance(value, str) or not SAFE_NAME.fullmatch(value):
            raise TaskError(
                f"task {task.task_id!r}: {field_name} {value!r} is not a valid name "
                f"(use only {SAFE_NAME_RULE})"
            )


def validate_task(map: OccupancyMap, task: Task) -> None:
    """Raise TaskError (a ValueError) naming the task if its names, start or goal are unusable."""
    check_task_names(task)
    for what, values in (("start", task.start), ("goal", task.goal)):
        if not np.all(np.isfinite(np.asarray(values, float))):
            raise TaskError(
                f"task {task.task_id}: {what} {list(values)} has a non-finite coordinate "
                "(need finite numbers)"
            )
    start, goal = np.asarray(task.start[:2], float), np.asarray(task.goal, float)
    for what, xy in (("start", start), ("goal", goal)):
        if not map.inside(xy):
            x0, x1, y0, y1 = map.extent
            raise TaskError(
                f"task {task.task_id}: {what} ({xy[0]:.3f}, {xy[1]:.3f}) is outside the "
                f"map {map.name} (x in [{x0:.2f}, {x1:.2f}], y in [{y0:.2f}, {y1:.2f}])"
            )
        if not map.is_free(xy):
            raise TaskError(
                f"task {task.task_id}: {what} ({xy[0]:.3f}, {xy[1]:.3f}) is inside the "
                f"obstacles of {map.name} dilated by {map.robot_radius} m"
            )
    if not np.isfinite(map.geodesic_at(goal, start)):
        raise TaskError(
            f"task {task.task_id}: no collision-free path in {map.name} from the start "
            f"({start[0]:.3f}, {start[1]:.3f}) to the goal ({goal[0]:.3f}, {goal[1]:.3f})"
        )


def check_start_outside_goal(map: OccupancyMap, task: Task, goal_radius: float) -> None:
    """TaskError unless the start lies beyond the goal's success radius, by the straight-line
    and by the episode runner's geodesic distance: a task solved at its start has no steps."""
    from pipelines.simulation.episode import goal_metric

    start, goal = np.asarray(task.start[:2], float), np.asarray(task.goal, float)
    straight = float(np.hypot(*(start - goal)))
    geodesic = float(goal_metric(map, goal)(start[None])[0])
    if min(straight, geodesic) <= goal_radius:
        raise TaskError(
            f"task {task.task_id}: the start ({start[0]:.3f}, {start[1]:.3f}) lies within the "
            f"goal radius (generate.goal_radius {goal_radius} m) of the goal "
            f"({goal[0]:.3f}, {goal[1]:.3f}): {min(straight, geodesic):.3f} m away; "
            f"a task must start outside it"
        )


def validate_tasks(tasks: list[Task], maps: dict, goal_radius: float, where: str) -> None:
    """Check every task where it enters (names, finite, on its map, free, reachable, not solved at
    its start); the first bad one is a TaskError naming `where` (a file or config) and the task."""
    for task in tasks:
        try:
            validate_task(maps[task.building], task)
            check_start_outside_goal(maps[task.building], task, goal_radius)
        except TaskError as err:
            raise TaskError(f"{where}: {err}") from None
