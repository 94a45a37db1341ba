"""`reachnav compute-values`: the TTC map of every building once, and a TTR map per task."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from pipelines.config import Config, ConfigError
from pipelines.dynamics import CarLimits, Disturbance
from pipelines.reachability.maps import plain_stats, read_value_map, write_value_map
from pipelines.reachability.windows import GridSpec, obstacle_field, state_grid, subsample
from pipelines.stages import common
from pipelines.stages.plan import CALIBRATED
from pipelines.stages.units import Unit, run_units
from pipelines.store import TASKS, VALUES, Artifact, ttc_unit, ttr_unit, write_json_atomic


def run(session, force: bool = False):
    """Compute every value-map variant the config needs; yields closing lines."""
    cfg = session.config
    plan = common.plan_for(session)
    for variant, art in plan.values.items():
        if variant == CALIBRATED:
            yield f"compute-values [{variant}]: {art.key} made by `reachnav calibrate`"
            continue
        yield compute_variant(session, cfg, variant, "train", art, force)
    for variant, art in plan.test_values.items():
        if variant != CALIBRATED:
            yield compute_variant(session, cfg, variant, "test", art, force)


def compute_variant(
    session, cfg: Config, variant: str, split: str, art: Artifact, force: bool
) -> str:
    """One split's artifact: tasks, then units (TTC per building, TTR per goal), the manifest."""
    label = f"compute-values [{_label(variant, split)}]"
    skip = common.finished(label, art, force)
    if skip:
        return skip
    start = time.perf_counter()
    with art.lock():
        buildings = [(s, b) for s, b in common.buildings_of(cfg) if s == split]
        if not buildings:
            raise ConfigError(f"{cfg.source}: buildings.{split}: no buildings")
        check_memory(cfg, buildings, session.workers)
        tasks = _tasks(cfg, art, split)
        units = _units(cfg, variant, buildings, tasks)
        report = run_units(
            solve_unit,
            art,
            units,
            workers=session.workers,
            scheduler=session.scheduler,
            progress=session.progress,
            desc=label,
        )
        tasks, unreachable = _reachable(tasks, report.results)
        pictures = _pictures(art, [t for t in tasks if t["reachable"]][:3], buildings, cfg)
        art.write_manifest(
            {
                "variant": variant,
                "tasks": tasks,
                "unreachable_tasks": unreachable,
                "units": {u.name: report.results[u.name] for u in units},
                "buildings": {b.name: split for split, b in buildings},
                "pictures": pictures,
            },
            cfg.to_dict(),
            {},
        )
    wall = time.perf_counter() - start
    return _closing_line(art, label, report, len(tasks), len(unreachable), wall)


def _label(variant: str, split: str) -> str:
    """A value-map artifact's name in lines and bars: the variant, `test:` before held-out ones."""
    return variant if split == "train" else f"test:{variant}"


def _units(cfg: Config, variant: str, buildings, tasks: list[dict]) -> list[Unit]:
    """A TTC unit per building, then a TTR unit per goal."""
    entries = common.entries_by_name(cfg)
    units = [
        Unit(ttc_unit(b.name), _unit_args(cfg, variant, entries[b.name], None))
        for _, b in buildings
    ]
    return units + [
        Unit(name, _unit_args(cfg, variant, entries[group["building"]], group))
        for name, group in goal_groups(tasks).items()
    ]


def _closing_line(art: Artifact, label: str, report, n_tasks: int, n_unreachable: int, wall):
    """What was solved, how many tasks the maps call unreachable, and any unconverged map."""
    capped = [n for n, r in report.results.items() if not r["stats"]["converged"]]
    line = (
        report.line(label, art.key)
        + f", {n_tasks} tasks, {n_unreachable} of them unreachable by the value maps"
        f" (kept in evaluation, left out of training), {wall:.1f} s: {art.path}"
    )
    if capped:  # the solver stopped at its iteration limit: say so rather than hide it
        line += (
            f"\n  {len(capped)} value maps stopped at the iteration limit before converging "
            f"(e.g. {capped[0]}); see their solver statistics in the manifest"
        )
    return line


def _tasks(cfg: Config, art: Artifact, split: str) -> list[dict]:
    """One split's tasks, sampled once per artifact (or read from the task files), kept in it."""
    path = art.path / TASKS
    if path.is_file():
        return json.loads(path.read_text())
    from pipelines.simulation.tasks import Task, validate_tasks

    buildings = common.buildings_of(cfg)
    by_name = {b.name: (s, b) for s, b in buildings}
    file = _task_file(cfg, split)
    if file:
        tasks = read_task_file(file, by_name)
        if split == "test" and cfg.tasks.test_file:
            _only_held_out(file, tasks, by_name)
        tasks = [t for t in tasks if by_name[t.building][0] == split]
    else:
        tasks = _sampled(cfg, [b for s, b in buildings if s == split], split)
    where = str(file) if file else cfg.source
    validate_tasks(
        tasks, {n: b.map for n, (_, b) in by_name.items()}, cfg.generate.goal_radius, where
    )
    data = [{**Task.to_dict(task), "split": split} for task in tasks]
    write_json_atomic(path, data)
    return data


def _task_file(cfg: Config, split: str) -> Path | None:
    """The file a split's tasks come from: tasks.test_file for held-out ones, else tasks.file."""
    file = cfg.tasks.test_file if split == "test" and cfg.tasks.test_file else cfg.tasks.file
    return Path(cfg.base_dir) / file if file else None


def _only_held_out(path: Path, tasks: list, by_name: dict) -> None:
    """tasks.test_file names held-out buildings only."""
    for i, task in enumerate(tasks):
        if by_name[task.building][0] != "test":
            raise ConfigError(
                f"{path}: task {i}: building {task.building!r} is a training building; "
                "tasks.test_file holds tasks of the held-out buildings (buildings.test)"
            )


def _sampled(cfg: Config, buildings: list, split: str) -> list:
    """Tasks sampled by the paper's rules in each building of a split; held-out buildings draw
    from seeds of their own, so adding a training building leaves the test tasks as they are."""
    from pipelines.simulation.tasks import TaskRules, sample_tasks

    t = cfg.tasks
    rules = TaskRules(
        start_clearance=t.start_clearance,
        goal_clearance=t.goal_clearance,
        max_geodesic=t.max_geodesic,
        min_geodesic=t.min_geodesic,
        detour_max=t.detour_max,
        goal_radius=cfg.generate.goal_radius,
    )
    n = t.train_per_building if split == "train" else t.test_per_building
    offset = 0 if split == "train" else TEST_SEED_OFFSET
    tasks = []
    for i, b in enumerate(buildings):
        tasks += sample_tasks(
            b.map,
            n,
            seed=t.seed * 1000 + offset + i,
            rules=rules,
            building_name=b.name,
            starts_per_goal=t.starts_per_goal if split == "train" else 1,
        )
    return tasks


def read_task_file(path: Path, by_name: dict) -> list:
    """Tasks from a JSON list of {building, start: [x, y, phi], goal: [x, y]}.

    Optional `task_id` and `goal_id` are names (pipelines.config.check_name): they become folder
    names, so a bad or repeated task_id is a ConfigError naming the file, the field and the value.
    """
    from pipelines.config import task_file_names
    from pipelines.simulation.tasks import Task, TaskError

    if not path.is_file():
        raise ConfigError(f"tasks.file: {path} not found")
    try:
        items = json.loads(path.read_text())
    except ValueError as err:  # JSONDecodeError, or bytes that are not UTF-8
        raise ConfigError(f"{path}: not valid JSON: {err}") from None
    if not isinstance(items, list):
        raise ConfigError(f"{path}: expected a JSON list of tasks")
    tasks = []
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise ConfigError(
                f"{path}: task {i}: expected an object like "
                '{"building": ..., "start": [x, y, phi], "goal": [x, y]}'
            )
        missing = [k for k in ("building", "start", "goal") if k not in item]
        if missing:
            raise ConfigError(f"{path}: task {i}: missing field {missing[0]!r}")
        if not isinstance(item["building"], str) or item["building"] not in by_name:
            raise ConfigError(
                f"{path}: task {i}: unknown building {item['building']!r} "
                f"(configured: {', '.join(by_name)})"
            )
        if (
            not isinstance(item["start"], list)
            or not isinstance(item["goal"], list)
            or len(item["start"]) != 3
            or len(item["goal"]) != 2
        ):
            raise ConfigError(f"{path}: task {i}: start must be [x, y, phi] and goal [x, y]")
    ids = task_file_names(items, str(path))
    for i, item in enumerate(items):
        goal_id = item.get("goal_id") or ""
        try:
            tasks.append(Task.from_dict({**item, "task_id": ids[i], "goal_id": goal_id}))
        except (TaskError, TypeError, ValueError) as err:
            raise ConfigError(f"{path}: task {i}: {err}") from None
    return tasks


def goal_groups(tasks: list[dict]) -> dict[str, dict]:
    """TTR unit name -> {building, goal, starts, task_ids}: the tasks that share each goal."""
    groups: dict[str, dict] = {}
    for t in tasks:
        g = groups.setdefault(
            ttr_unit(t),
            {"building": t["building"], "goal": t["goal"], "starts": [], "task_ids": []},
        )
        if (g["building"], list(g["goal"])) != (t["building"], list(t["goal"])):
            raise ConfigError(
                f"task {t['task_id']}: goal_id {t.get('goal_id')!r} is shared by "
                "tasks with different goals or buildings"
            )
        g["starts"].append(list(t["start"]))
        g["task_ids"].append(t["task_id"])
    return groups


def _unit_args(cfg: Config, variant: str, entry: dict, task: dict | None) -> dict:
    """Plain-data arguments of a value unit, so it runs unchanged in a worker or on Dask."""
    return {
        "entry": entry,
        "base_dir": str(cfg.base_dir),
        "resolution": cfg.buildings.resolution,
        "robot": cfg.section("robot"),
        "values": cfg.section("values"),
        "variant": variant,
        "task": task,
    }


TEST_SEED_OFFSET = 500  # task seeds of held-out building i: tasks.seed * 1000 + 500 + i
BYTES_PER_NODE = 16  # float32 values, the stored copy, the solver's per-node scratch


def check_memory(cfg: Config, buildings: list, workers: int, available: int | None = None) -> None:
    """ConfigError naming the building and the size when its TTC solve (the largest value map)
    on every worker at once would not fit in the memory available, before any is allocated."""
    available = available_memory() if available is None else available
    for _, b in buildings:
        shape = value_grid(b.map, cfg.values, None, cfg.values.ttc_spacing).shape
        need = int(np.prod(shape)) * BYTES_PER_NODE * max(1, workers)
        if need > available:
            raise ConfigError(
                f"{cfg.source}: building {b.name}: its TTC value map has "
                f"{' x '.join(map(str, shape))} nodes, {need / 2**30:.1f} GiB on {workers} "
                "workers, more than the "
                f"{available / 2**30:.1f} GiB of memory available; raise values.ttc_spacing, lower "
                "values.phi_cells or values.v_cells, or run with fewer --workers"
            )


def available_memory() -> int:
    """Bytes of memory available to new allocations (MemAvailable; total memory elsewhere)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def solve_unit(out: Path, entry, base_dir, resolution, robot, values, variant, task) -> dict:
    """Solve one value map (TTC of a building, or TTR of a task) into out/values.zarr."""
    from pipelines.config import RobotConfig, ValuesConfig
    from pipelines.reachability import solve_ttc, solve_ttr

    building = common.load_building(entry, base_dir, resolution, robot["radius"])
    rcfg, vcfg = RobotConfig(**robot), ValuesConfig(**values)
    limits = CarLimits(rcfg.v_max, rcfg.w_max, rcfg.a_max)
    dist = (
        Disturbance.none()
        if variant == "nodstb"
        else Disturbance(rcfg.disturbance_xy, rcfg.disturbance_phi)
    )
    grid = value_grid(building.map, vcfg, None if task is None else task)
    if task is None:  # solved finer, stored on the TTR lattice as the paper's code did (or not)
        factor = ttc_factor(vcfg)
        fine = value_grid(building.map, vcfg, None, vcfg.ttc_spacing)
        free, clearance = obstacle_field(building.map, fine)
        vf = solve_ttc(fine, free, limits, dist, vcfg.cap, clearance=clearance)
        if vcfg.ttc_resample:
            vf = subsample(vf, factor, grid)
    else:
        free, clearance = obstacle_field(building.map, grid)
        vf = solve_ttr(
            grid, free, task["goal"], vcfg.goal_radius, limits, dist, vcfg.cap, clearance=clearance
        )
    kind = "ttc" if task is None else "ttr"
    write_value_map(out / VALUES, vf, kind, building.name, variant)
    result = {
        "kind": kind,
        "building": building.name,
        "stats": plain_stats(vf.stats),
        "shape": list(grid.shape),
        "cap": float(vf.cap),
    }
    if task is not None:
        s = np.asarray(task["starts"], float)
        at_rest = np.column_stack([s[:, 0], s[:, 1], np.zeros(len(s)), s[:, 2]])
        result["start_ttr"] = dict(zip(task["task_ids"], map(float, vf.interpolate(at_rest))))
    return result


def ttc_factor(vcfg) -> int:
    """How many TTC solve cells make one stored cell; the spacings must divide evenly."""
    factor = vcfg.xy_spacing / vcfg.ttc_spacing
    if abs(factor - round(factor)) > 1e-6 or factor < 1 - 1e-6:
        raise ConfigError(
            f"values.ttc_spacing {vcfg.ttc_spacing} must divide values.xy_spacing {vcfg.xy_spacing}"
        )
    return int(round(factor))


def value_grid(occ, vcfg, task: dict | None, xy_spacing: float | None = None):
    """The grid of a value unit: the building for TTC, the task's window for TTR."""
    spec = GridSpec.of(vcfg, xy_spacing)
    if task is None:
        return state_grid(occ, spec)
    return state_grid(occ, spec, task["starts"], task["goal"])


def value_map_path(art: Artifact, unit: str) -> Path:
    """Where a value unit's array lives."""
    return art.unit_path(unit) / VALUES


def _reachable(tasks: list[dict], results: dict) -> tuple[list[dict], list[dict]]:
    """Every task with its TTR at the start and whether the value maps say it is reachable,
    and the unreachable ones with a reason (training leaves them out; evaluation keeps them)."""
    flagged, unreachable = [], []
    for task in tasks:
        res = results[ttr_unit(task)]
        ttr = res["start_ttr"][task["task_id"]]
        reachable = ttr < 0.999 * res["cap"]
        flagged.append({**task, "start_ttr": ttr, "reachable": reachable})
        if not reachable:
            unreachable.append(
                {**task, "reason": "the goal is unreachable from the start (TTR at cap)"}
            )
    return flagged, unreachable


def _pictures(art: Artifact, tasks, buildings, cfg) -> list[str]:
    """TTR and TTC slices (v = 0.3, phi of the start) over the map for a few tasks."""
    from pipelines.evaluation.value_plots import value_slices

    by_name = {b.name: b for _, b in buildings}
    out = art.path / "pictures"
    out.mkdir(exist_ok=True)
    names = []
    for task in tasks:
        b = by_name[task["building"]]
        ttr = read_value_map(value_map_path(art, ttr_unit(task)))
        ttc = read_value_map(value_map_path(art, ttc_unit(b.name)))
        png = out / f"values-{task['task_id']}.png"
        value_slices(b.map, ttr, ttc, task, png)
        names.append(str(png.relative_to(art.path)))
    return names
