"""`reachnav compute-values`: the TTC map of every building once, and a TTR map per navigation task."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import zarr

from pipelines.config import Config, ConfigError
from pipelines.stages import common
from pipelines.stages.units import Unit, run_units
from pipelines.store import TASKS, Artifact, write_json_atomic

VALUES = "values.zarr"


def run(session, force: bool = False):
    """Compute every value-map variant the config needs; yields closing lines."""
    cfg = session.config
    plan = common.plan_for(session)
    for variant, art in plan.values.items():
        yield compute_variant(session, cfg, variant, art, force)


def compute_variant(session, cfg: Config, variant: str, art: Artifact, force: bool) -> str:
    """One artifact: tasks, then units (TTC per building, TTR per task), then the manifest."""
    skip = common.finished("compute-values", art, force)
    if skip:
        return skip
    start = time.perf_counter()
    with art.lock():
        buildings = common.buildings_of(cfg)
        tasks = _tasks(cfg, art, buildings)
        entries = {b.name: e for (_, b), (_, e) in zip(buildings, common.building_entries(cfg))}
        units = [Unit(f"ttc-{b.name}", _unit_args(cfg, variant, entries[b.name], None))
                 for _, b in buildings]
        units += [Unit(f"ttr-{t['task_id']}", _unit_args(cfg, variant, entries[t["building"]], t))
                  for t in tasks]
        report = run_units(solve_unit, art, units, workers=session.workers,
                           scheduler=session.scheduler, progress=session.progress,
                           desc=f"compute-values [{variant}]")
        kept, dropped = _reachable(tasks, report.results)
        pictures = _pictures(art, kept[:3], buildings, cfg)
        art.write_manifest({
            "variant": variant, "tasks": kept, "dropped_tasks": dropped,
            "units": {u.name: report.results[u.name] for u in units},
            "buildings": {b.name: split for split, b in buildings}, "pictures": pictures,
        }, cfg.to_dict(), {})
    wall = time.perf_counter() - start
    capped = [n for n, r in report.results.items() if not r["stats"]["converged"]]
    line = (report.line(f"compute-values [{variant}]", art.key)
            + f", {len(kept)} tasks kept, {len(dropped)} unreachable, {wall:.1f} s: {art.path}")
    if capped:  # the solver stopped at its iteration limit: say so rather than hide it
        line += (f"\n  {len(capped)} value maps stopped at the iteration limit before converging "
                 f"(e.g. {capped[0]}); see their solver statistics in the manifest")
    return line


def _tasks(cfg: Config, art: Artifact, buildings) -> list[dict]:
    """The task list, sampled once per artifact (or read from tasks.file) and kept in the artifact."""
    path = art.path / TASKS
    if path.is_file():
        return json.loads(path.read_text())
    from pipelines.simulation.tasks import Task, TaskRules, sample_tasks, validate_task

    by_name = {b.name: (split, b) for split, b in buildings}
    if cfg.tasks.file:
        tasks = read_task_file(Path(cfg.base_dir) / cfg.tasks.file, by_name)
    else:
        t = cfg.tasks
        rules = TaskRules(start_clearance=t.start_clearance, goal_clearance=t.goal_clearance,
                          max_geodesic=t.max_geodesic, min_geodesic=t.min_geodesic,
                          detour_max=t.detour_max)
        tasks = []
        for i, (split, b) in enumerate(buildings):
            n = t.train_per_building if split == "train" else t.test_per_building
            tasks += sample_tasks(b.map, n, seed=t.seed * 1000 + i, rules=rules, building_name=b.name)
    for task in tasks:
        validate_task(by_name[task.building][1].map, task)
    data = [{**Task.to_dict(task), "split": by_name[task.building][0]} for task in tasks]
    write_json_atomic(path, data)
    return data


def read_task_file(path: Path, by_name: dict) -> list:
    """Tasks from a JSON list of {building, start: [x, y, phi], goal: [x, y]}."""
    from pipelines.simulation.tasks import Task

    if not path.is_file():
        raise ConfigError(f"tasks.file: {path} not found")
    try:
        items = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"{path}: not valid JSON: {err}") from None
    if not isinstance(items, list):
        raise ConfigError(f"{path}: expected a JSON list of tasks")
    tasks = []
    for i, item in enumerate(items):
        missing = [k for k in ("building", "start", "goal") if k not in item]
        if missing:
            raise ConfigError(f"{path}: task {i}: missing field {missing[0]!r}")
        if item["building"] not in by_name:
            raise ConfigError(f"{path}: task {i}: unknown building {item['building']!r} "
                              f"(configured: {', '.join(by_name)})")
        if len(item["start"]) != 3 or len(item["goal"]) != 2:
            raise ConfigError(f"{path}: task {i}: start must be [x, y, phi] and goal [x, y]")
        tasks.append(Task.from_dict({"task_id": item.get("task_id", f"{item['building']}-{i:04d}"),
                                     **item}))
    return tasks


def _unit_args(cfg: Config, variant: str, entry: dict, task: dict | None) -> dict:
    """Plain-data arguments of a value unit, so it runs unchanged in a worker or on Dask."""
    return {"entry": entry, "base_dir": str(cfg.base_dir), "resolution": cfg.buildings.resolution,
            "robot": cfg.section("robot"), "values": cfg.section("values"), "variant": variant,
            "task": task}


def solve_unit(out: Path, entry, base_dir, resolution, robot, values, variant, task) -> dict:
    """Solve one value map (TTC of a building, or TTR of a task) into out/values.zarr."""
    from pipelines.config import RobotConfig, ValuesConfig
    from pipelines.reachability import solve_ttc, solve_ttr

    building = common.load_building(entry, base_dir, resolution, robot["radius"])
    rcfg, vcfg = RobotConfig(**robot), ValuesConfig(**values)
    limits = common.CarLimits(rcfg.v_max, rcfg.w_max, rcfg.a_max)
    dist = common.Disturbance.none() if variant == "nodstb" else common.Disturbance(
        rcfg.disturbance_xy, rcfg.disturbance_phi)
    grid = value_grid(building.map, vcfg, None if task is None else task)
    if task is None:  # solved finer, stored on the TTR lattice (as the paper's code did)
        factor = ttc_factor(vcfg)
        fine = value_grid(building.map, dataclasses.replace(vcfg, xy_spacing=vcfg.ttc_spacing), None)
        free, clearance = _obstacles(building.map, fine)
        vf = solve_ttc(fine, free, limits, dist, vcfg.cap, clearance=clearance)
        vf = subsample(vf, factor, grid)
    else:
        free, clearance = _obstacles(building.map, grid)
        vf = solve_ttr(grid, free, task["goal"], vcfg.goal_radius, limits, dist, vcfg.cap,
                       clearance=clearance)
    kind = "ttc" if task is None else "ttr"
    write_value_map(out / VALUES, vf, kind, building.name, variant)
    result = {"kind": kind, "building": building.name, "stats": _plain(vf.stats),
              "shape": list(grid.shape)}
    if task is not None:
        s = task["start"]
        result["start_ttr"] = float(vf.interpolate(np.array([[s[0], s[1], 0.0, s[2]]]))[0])
    return result


def _obstacles(occ, grid):
    """Free (x, y) nodes of a grid and their signed distance to the dilated obstacles."""
    xy = np.stack(grid.xy_nodes(), axis=-1)
    return occ.is_free(xy), occ.distance_to_obstacles(xy)


def ttc_factor(vcfg) -> int:
    """How many TTC solve cells make one stored cell; the spacings must divide evenly."""
    factor = vcfg.xy_spacing / vcfg.ttc_spacing
    if abs(factor - round(factor)) > 1e-6 or factor < 1 - 1e-6:
        raise ConfigError(f"values.ttc_spacing {vcfg.ttc_spacing} must divide values.xy_spacing "
                          f"{vcfg.xy_spacing}")
    return int(round(factor))


def subsample(vf, factor: int, grid):
    """A value function on every factor-th x, y node (same origin, speed and heading axes)."""
    from pipelines.reachability import ValueFunction

    nx, ny = grid.shape[:2]
    values = np.ascontiguousarray(vf.values[::factor, ::factor][:nx, :ny])
    return ValueFunction(grid, values, vf.cap, {**vf.stats, "solved_shape": list(vf.values.shape)})


def value_grid(occ, vcfg, task: dict | None):
    """The state grid: the whole building for TTC, the start/goal box plus a margin for TTR."""
    from pipelines.reachability import StateGrid

    x0, x1, y0, y1 = occ.extent
    h = vcfg.xy_spacing
    if task is not None:  # the window's nodes lie on the building's TTC lattice
        pts = np.array([task["start"][:2], task["goal"]])
        m = vcfg.window_margin
        wx0 = x0 + np.floor(max(0.0, pts[:, 0].min() - m - x0) / h) * h
        wy0 = y0 + np.floor(max(0.0, pts[:, 1].min() - m - y0) / h) * h
        x0, x1 = wx0, min(x1, pts[:, 0].max() + m)
        y0, y1 = wy0, min(y1, pts[:, 1].max() + m)
    nx, ny = int(np.floor((x1 - x0) / h + 1e-9)) + 1, int(np.floor((y1 - y0) / h + 1e-9)) + 1
    if nx < 4 or ny < 4:
        raise ValueError(f"{occ.name}: the value grid ({nx} x {ny}) is too small for the window; "
                         "lower values.xy_spacing")
    lo = [x0, y0, vcfg.v_lo, -np.pi]
    hi = [x0 + (nx - 1) * h, y0 + (ny - 1) * h, vcfg.v_hi, np.pi]
    return StateGrid(lo, hi, (nx, ny, vcfg.v_cells, vcfg.phi_cells))


def write_value_map(path: Path, vf, kind: str, building: str, variant: str) -> None:
    """A self-describing zarr array: axis names, units, origin, spacing, cap and solver statistics."""
    arr = zarr.create_array(str(path), shape=vf.values.shape, dtype="float32",
                            chunks=vf.values.shape[:2] + (1, vf.values.shape[3]), overwrite=True)
    arr[...] = vf.values
    arr.attrs.update({
        "kind": kind, "building": building, "variant": variant, "units": "s",
        "axes": ["x", "y", "v", "phi"], "axis_units": ["m", "m", "m/s", "rad"],
        "origin": [float(v) for v in vf.grid.lo], "spacing": [float(v) for v in vf.grid.spacing],
        "shape": list(vf.values.shape), "phi_periodic": True, "cap": float(vf.cap),
        "solver": _plain(vf.stats),
    })


def read_value_map(path: Path):
    """A ValueFunction back from its zarr array."""
    from pipelines.reachability import StateGrid, ValueFunction

    arr = zarr.open_array(str(path), mode="r")
    a = arr.attrs
    lo = np.array(a["origin"])
    shape = tuple(a["shape"])
    hi = lo + np.array(a["spacing"]) * (np.array(shape) - 1)
    hi[3] = np.pi
    return ValueFunction(StateGrid(lo, hi, shape), np.asarray(arr[...]), float(a["cap"]))


def value_map_path(art: Artifact, unit: str) -> Path:
    """Where a value unit's array lives."""
    return art.unit_path(unit) / VALUES


def _reachable(tasks: list[dict], results: dict) -> tuple[list[dict], list[dict]]:
    """Split tasks into those whose start can reach the goal and those left out, with a reason."""
    kept, dropped = [], []
    for task in tasks:
        res = results[f"ttr-{task['task_id']}"]
        cap = res["stats"].get("cap", 100.0)
        if res["start_ttr"] >= 0.999 * cap:
            dropped.append({**task, "reason": "the goal is unreachable from the start (TTR at cap)"})
        else:
            kept.append({**task, "start_ttr": res["start_ttr"]})
    return kept, dropped


def _plain(stats: dict) -> dict:
    """Solver statistics as JSON-safe numbers."""
    return {k: (v if isinstance(v, bool) else float(v) if isinstance(v, (np.floating, float)) else
                int(v) if isinstance(v, (np.integer, int)) else v) for k, v in stats.items()}


def _pictures(art: Artifact, tasks, buildings, cfg) -> list[str]:
    """TTR and TTC slices (v = 0.3, phi of the start) over the map for a few tasks."""
    from pipelines.evaluation.value_plots import value_slices

    by_name = {b.name: b for _, b in buildings}
    out = art.path / "pictures"
    out.mkdir(exist_ok=True)
    names = []
    for task in tasks:
        b = by_name[task["building"]]
        ttr = read_value_map(value_map_path(art, f"ttr-{task['task_id']}"))
        ttc = read_value_map(value_map_path(art, f"ttc-{b.name}"))
        png = out / f"values-{task['task_id']}.png"
        value_slices(b.map, ttr, ttc, task, png)
        names.append(str(png.relative_to(art.path)))
    return names
