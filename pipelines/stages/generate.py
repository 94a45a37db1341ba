"""`reachnav generate`: MPC experts drive the robot on every task; each replan becomes a sample."""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path

import numpy as np

from pipelines.config import Config
from pipelines.planning.factory import replan_steps
from pipelines.stages import common
from pipelines.stages.calibrate import WAITING
from pipelines.stages.plan import CALIBRATED, EXPERT_VARIANT, replicate_name
from pipelines.stages.units import Unit, run_units
from pipelines.store import EPISODES, Artifact

TRAJECTORIES = "trajectories.npz"


def run(session, force: bool = False):
    """Generate one dataset per configured expert; yields closing lines."""
    plan = common.plan_for(session)
    for (expert, r), art in plan.generate.items():
        values = plan.values[EXPERT_VARIANT[expert]]
        if EXPERT_VARIANT[expert] == CALIBRATED and not values.done:
            yield f"generate [{replicate_name(expert, r)}]: {WAITING}"
            continue
        replicate = common.replicate_session(session, r)
        yield generate_dataset(replicate, expert, art, values, plan.values["dstb"], force, r)
    first = {e: a for (e, r), a in plan.generate.items() if r == 0 and a.done}
    if len(first) > 1:
        png = _comparison_path(first)
        if force or not png.is_file():  # drawn once: a rerun of finished datasets writes nothing
            compare_experts(session.config, first)
        yield f"experts side by side: {png}"


def _comparison_path(datasets: dict[str, Artifact]) -> Path:
    """Where the picture of the experts side by side goes (named by their keys)."""
    name = "compare-" + "-".join(a.key for a in datasets.values()) + ".png"
    return next(iter(datasets.values())).path.parent / name


def compare_experts(cfg: Config, datasets: dict[str, Artifact], n_tasks: int = 6) -> Path:
    """The same training tasks driven by every expert, over the first building's map."""
    records = {}
    for expert, art in datasets.items():
        episodes = [json.loads(line) for line in (art.path / EPISODES).read_text().splitlines()]
        records[f"expert-{expert}"] = _episode_records(art, list(art.manifest()["units"]), episodes)
    return plot_first_tasks(cfg, records, _comparison_path(datasets), n_tasks)


def plot_first_tasks(cfg: Config, records: dict[str, list[dict]], png: Path, n_tasks: int) -> Path:
    """Every agent's episodes of the first agent's first tasks in its first building, on the map."""
    from pipelines.evaluation.metrics import metrics_document
    from pipelines.evaluation.plots import plot_trajectories
    from pipelines.world.pictures import occupancy_picture

    first = next(iter(records.values()))
    building = first[0]["task"]["building"]
    ids = [r["task"]["task_id"] for r in first if r["task"]["building"] == building][:n_tasks]
    occ = {b.name: b for _, b in common.buildings_of(cfg)}[building].map
    doc = metrics_document(
        {a: [r for r in rs if r["task"]["task_id"] in ids] for a, rs in records.items()}
    )
    return plot_trajectories(doc, ids, occupancy_picture(occ), occ.extent, png)


def _episode_records(art: Artifact, units: list[str], episodes: list[dict]) -> list[dict]:
    """Episode summaries with their states, in episode order, as metrics_document reads them."""
    trajs = {}
    for name in units:
        trajs.update(load_trajectories(art, name))
    return [
        {
            "task": {k: e[k] for k in ("task_id", "building", "start", "goal")},
            "outcome": e["outcome"],
            "time_s": e["time_s"],
            "replans": [],
            "states": trajs[e["episode"]][0].tolist(),
            "min_obstacle_distance_m": e["min_obstacle_distance_m"],
        }
        for e in sorted(episodes, key=lambda e: e["episode"])
    ]


def generate_dataset(
    session,
    expert: str,
    art: Artifact,
    values: Artifact,
    tasks_art: Artifact,
    force: bool,
    replicate: int = 0,
) -> str:
    """Roll one expert out over the training tasks into shards, then write the manifest."""
    cfg: Config = session.config
    tasks = common.training_tasks(cfg, expert, values)
    inputs = {"values": values, "tasks": tasks_art}
    label = f"generate [{replicate_name(expert, replicate)}]"
    skip = common.finished(label, art, force, inputs)
    if skip:
        return skip
    for upstream in dict.fromkeys([values, tasks_art]):
        common.require_intact(upstream, "the value maps", "reachnav compute-values")
    start = time.perf_counter()
    with art.lock():
        units = shard_units(cfg, expert, tasks, values)
        report = run_units(
            shard_unit,
            art,
            units,
            workers=session.workers,
            scheduler=session.scheduler,
            progress=session.progress,
            desc=label,
        )
        body = _manifest_body(cfg, art, expert, units, report.results)
        art.write_manifest(body, cfg.to_dict(), inputs)
    wall = time.perf_counter() - start
    line = report.line(label, art.key)
    rate = f"{body['samples']} samples ({body['samples'] / max(wall, 1e-9):.1f}/s)"
    lines = [f"{line}, {rate}, {wall:.1f} s: {art.path}"]
    lines += [
        f"  {b}: {s['success']}/{s['episodes']} success, {s['collision']} collisions, "
        f"{s['timeout']} timeouts"
        for b, s in body["outcomes"].items()
    ]
    return "\n".join(lines)


def _manifest_body(cfg: Config, art: Artifact, expert: str, units, results: dict) -> dict:
    """The dataset's manifest from its finished shards; writes episodes.jsonl and the pictures."""
    shards = [common.shard_entry(art, u.name, results[u.name]) for u in units]
    episodes = [e for u in units for e in results[u.name]["episodes"]]
    _write_episodes(art.path / EPISODES, episodes)
    return {
        "expert": expert,
        "features": _features(cfg),
        "shards": shards,
        "units": {u.name: {"digest": results[u.name]["digest"]} for u in units},
        "normalization": _merge([results[u.name]["stats"] for u in units]),
        "samples": sum(s["samples"] for s in shards),
        "episodes": len(episodes),
        "outcomes": outcome_summary(episodes),
        "pictures": _pictures(art, cfg, units, episodes),
    }


def shard_units(cfg: Config, expert: str, tasks: list[dict], values: Artifact) -> list[Unit]:
    """Consecutive episodes grouped into shards; each shard is a unit with plain-data arguments."""
    entries = common.entries_by_name(cfg)
    per = cfg.generate.episodes_per_shard
    units = []
    for index, first in enumerate(range(0, len(tasks), per)):
        chunk = tasks[first : first + per]
        units.append(
            Unit(
                f"shard-{index:05d}",
                {
                    "tasks": chunk,
                    "first_episode": first,
                    "expert": expert,
                    "entries": {t["building"]: entries[t["building"]] for t in chunk},
                    "values_dir": str(values.path),
                    "base_dir": str(cfg.base_dir),
                    "config": cfg.to_dict(),
                    "seed": cfg.generate.seed * 100003 + index,
                },
            )
        )
    return units


def shard_unit(
    out: Path, tasks, first_episode, expert, entries, values_dir, base_dir, config, seed
) -> dict:
    """Run the expert on a shard's tasks, render every replan, write the shard and trajectories."""
    from pipelines.samples import episode_samples, write_samples

    cfg = Config.from_dict(config)
    k = replan_steps(cfg.generate.replan_s)
    rows, episodes, trajectories = [], [], {}
    for offset, task in enumerate(tasks):
        episode_id = first_episode + offset
        building = common.load_building(
            entries[task["building"]], base_dir, cfg.buildings.resolution, cfg.robot.radius
        )
        result = run_expert_episode(cfg, expert, building, task, Path(values_dir), seed + offset)
        samples = episode_samples(result, common.renderer_of(cfg, building), k, episode_id)
        keep = result.outcome == "success" or cfg.generate.keep_failures
        if keep:
            rows.append(samples)
        trajectories[f"{episode_id}_states"] = result.states.astype(np.float32)
        trajectories[f"{episode_id}_controls"] = result.controls.astype(np.float32)
        episodes.append(
            {
                **_summary(task, result),
                "episode": episode_id,
                "seed": seed + offset,
                "samples": len(samples["step"]) if keep else 0,
                "waypoints": [
                    r["waypoint"].tolist() if r["waypoint"] is not None else None
                    for r in result.replans
                ],
            }
        )
    np.savez_compressed(out / TRAJECTORIES, **trajectories)
    if not rows:  # every episode failed: summaries and trajectories only, no samples
        return {"episodes": episodes, "samples": 0, "shard": None, "stats": None}
    attrs = {"buildings": sorted(entries), "expert": expert}
    return {"episodes": episodes, **write_samples(out / common.SHARD, rows, attrs)}


def run_expert_episode(cfg: Config, expert: str, building, task: dict, values_dir: Path, seed: int):
    """One closed-loop expert episode."""
    from pipelines.planning.exploration import Exploring
    from pipelines.simulation.episode import run_episode
    from pipelines.simulation.tasks import Task

    planner = common.make_expert(cfg, expert, building, task, values_dir)
    g = cfg.generate
    if g.explore_p > 0:
        rng = np.random.default_rng([seed, 1])
        planner = Exploring(planner, g.explore_p, g.explore_slack, rng)
    return run_episode(
        planner,
        building.map,
        Task.from_dict(task),
        replan_steps=replan_steps(cfg.generate.replan_s),
        max_time_s=cfg.generate.episode_s,
        goal_radius=cfg.generate.goal_radius,
        limits=common.limits_of(cfg),
        seed=seed,
    )


def _summary(task: dict, result) -> dict:
    """The episodes.jsonl fields of one episode."""
    return {
        "task_id": task["task_id"],
        "building": task["building"],
        "start": task["start"],
        "goal": task["goal"],
        "outcome": result.outcome,
        "time_s": float(result.time_s),
        "min_obstacle_distance_m": float(result.min_obstacle_distance_m),
    }


def outcome_summary(episodes: list[dict]) -> dict:
    """Success, collisions and timeouts per building."""
    out = {}
    for b in sorted({e["building"] for e in episodes}):
        counts = Counter(e["outcome"] for e in episodes if e["building"] == b)
        out[b] = {
            "episodes": sum(counts.values()),
            "success": counts["success"],
            "collision": counts["collision"],
            "timeout": counts["timeout"],
        }
    return out


def _merge(parts: list) -> dict | None:
    """Normalisation statistics over all shards."""
    from pipelines.datasets import merge_stats

    parts = [p for p in parts if p]
    return merge_stats(parts) if parts else None


def _features(cfg: Config) -> dict:
    """The dataset schema at this config's image size and control horizon."""
    from pipelines.samples import feature_table

    return feature_table(cfg.camera.height, cfg.camera.width, replan_steps(cfg.generate.replan_s))


def _write_episodes(path: Path, episodes: list[dict]) -> None:
    """episodes.jsonl: one line per episode, in episode order."""
    tmp = path.with_name(path.name + ".partial")
    fields = (
        "task_id",
        "building",
        "start",
        "goal",
        "outcome",
        "time_s",
        "min_obstacle_distance_m",
        "samples",
        "episode",
        "seed",
    )
    with open(tmp, "w") as fh:
        for e in sorted(episodes, key=lambda e: e["episode"]):
            fh.write(json.dumps({k: e[k] for k in fields}) + "\n")
    tmp.replace(path)


def load_trajectories(art: Artifact, unit: str) -> dict:
    """States and controls of a shard's episodes, keyed by episode id."""
    data = np.load(art.unit_path(unit) / TRAJECTORIES)
    ids = sorted({int(k.split("_")[0]) for k in data.files})
    return {i: (data[f"{i}_states"], data[f"{i}_controls"]) for i in ids}


def _pictures(art: Artifact, cfg: Config, units: list[Unit], episodes: list[dict]) -> list[str]:
    """Top-down plots of the first expert episodes of the first building over its map."""
    if not episodes:
        return []
    out = art.path / "pictures"
    out.mkdir(exist_ok=True)
    records = {f"expert-{art.key}": _episode_records(art, [u.name for u in units], episodes)}
    png = plot_first_tasks(cfg, records, out / "episodes.png", 6)
    return [str(Path(png).relative_to(art.path))]
