"""`reachnav evaluate`: every agent drives the held-out tasks; metrics, table, plots and report."""

from __future__ import annotations

import json
import time
from pathlib import Path

from pipelines.config import Config, ConfigError
from pipelines.planning.factory import replan_steps
from pipelines.stages import common
from pipelines.stages.calibrate import calibrated_config
from pipelines.stages.compute_values import compute_variant
from pipelines.stages.plan import (
    CALIBRATED,
    EXPERT_VARIANT,
    NETWORKS,
    POLICY,
    ROUND_MARK,
    Plan,
    evaluate_upstream,
    replicate_name,
    round_name,
)
from pipelines.stages.units import Unit, run_units
from pipelines.store import METRICS, MODEL_FILE, Artifact, StoreError, write_json_atomic

EPISODES_FILE = "episodes.json"
REPORT = "report.md"
TRAIN_SUFFIX = "-train"  # units that drive training tasks, reported apart from the held-out ones
CHUNK = 3  # tasks per unit: an agent whose episodes are slow still spreads over the workers


def run(session, force: bool = False, replot: bool = False):
    """Evaluate every configured agent on the test tasks; yields closing lines."""
    plan = common.plan_for(session)
    art = plan.evaluate
    if replot:
        yield redraw(session.config, art)
        return
    for variant, values in plan.test_values.items():
        if not values.done:  # held-out buildings new to this workspace: their value maps first
            cfg = session.config
            if variant == CALIBRATED:
                cfg = calibrated_config(cfg, plan)
            yield compute_variant(session, cfg, variant, "test", values, False)
    skip = common.finished("evaluate", art, force, _upstream(session.config, plan))
    if skip:
        yield f"{skip}\nreport: {art.path / REPORT}"
        return
    yield evaluate_agents(session, plan, art)


def agent_label(agent: str) -> str:
    """The paper's name of an agent where it has one."""
    from pipelines.evaluation.paper import NAMES

    return NAMES.get(agent, agent)


def frequencies(cfg: Config) -> list[float]:
    """The replan frequency of the table first, then the sweep's others."""
    return list(dict.fromkeys([cfg.evaluate.replan_hz] + [float(h) for h in cfg.evaluate.sweep_hz]))


def evaluate_agents(session, plan: Plan, art: Artifact) -> str:
    """Run the units (agent x frequency), then metrics, pictures and the report."""
    cfg: Config = session.config
    held_out = plan.test_values["dstb"]
    tasks = common.require(held_out, "the test tasks", "reachnav compute-values")["tasks"]
    if not tasks:  # the unreachable ones count too
        raise ConfigError(f"{cfg.source}: buildings.test: no test tasks to evaluate on")
    _check_inputs(cfg, plan)
    units = _all_units(cfg, plan, tasks, _training_sample(cfg, plan))
    start = time.perf_counter()
    with art.lock():
        report = run_units(
            evaluate_unit,
            art,
            units,
            workers=session.workers,
            scheduler=session.scheduler,
            progress=session.progress,
            desc="evaluate",
        )
        doc = _metrics(cfg, art, units, tasks)
        if plan.calibration:
            doc["calibration"] = _calibration(cfg, plan, doc)
        write_json_atomic(art.path / METRICS, doc)
        pictures = draw(cfg, art, doc)
        art.write_manifest(
            {
                "agents": cfg.evaluate.agents,
                "metrics": METRICS,
                "report": REPORT,
                "pictures": pictures,
                "units": {u.name: {"digest": report.results[u.name]["digest"]} for u in units},
            },
            cfg.to_dict(),
            _upstream(cfg, plan),
        )
    wall = time.perf_counter() - start
    lines = [report.line("evaluate", art.key) + f", {wall:.1f} s", *_outcome_lines(doc)]
    return "\n".join([*lines, f"report: {art.path / REPORT}"])


def _check_inputs(cfg: Config, plan: Plan) -> None:
    """Every value map and model the agents read is intact (one hash per artifact)."""
    checked = set()
    for what, upstream in _inputs(cfg, plan).items():
        if upstream.key not in checked:
            common.require_intact(upstream, what, f"reachnav {upstream.stage}")
            checked.add(upstream.key)


def drivers(cfg: Config) -> list[tuple[str, int]]:
    """(agent, replicate) of every driver: each network agent once per replicate."""
    out = []
    for agent in cfg.evaluate.agents:
        kind = agent.partition("-")[0]
        out += [(agent, r) for r in range(cfg.train.replicates if kind in NETWORKS else 1)]
    return out


def driver_label(cfg: Config, agent: str, replicate: int) -> str:
    """A driver's name in the metrics: the agent's, with `-r<k>` when its arm is replicated."""
    label = agent_label(agent)
    replicated = agent.partition("-")[0] in NETWORKS and cfg.train.replicates > 1
    return f"{label}-r{replicate}" if replicated else label


def _all_units(cfg: Config, plan: Plan, tasks: list[dict], train: list[dict]) -> list[Unit]:
    """Every driver on the test tasks at each frequency, then on the training sample at the
    first."""
    units = [
        unit
        for hz in frequencies(cfg)
        for agent, r in drivers(cfg)
        for unit in _units(cfg, plan, (agent, r), hz, tasks, "")
    ]
    units += [
        unit
        for agent, r in drivers(cfg)
        for unit in _units(cfg, plan, (agent, r), cfg.evaluate.replan_hz, train, TRAIN_SUFFIX)
    ]
    return units + _round_units(cfg, plan, tasks, train)


def _outcome_lines(doc: dict) -> list[str]:
    """Each agent's success [interval], collisions and timeouts, held-out then training tasks."""
    lines = []
    for split, d in (("held-out", doc), ("training", doc.get("training_tasks"))):
        if d is None:
            continue
        lines.append(f"  on {d['meta']['tasks']} {split} tasks:")
        for agent, agg in d["aggregate"]["agents"].items():
            lo, hi = agg["success_ci95_pct"]
            lines.append(
                f"  {agent:34s} success {agg['success_pct']:5.1f} % [{lo:4.1f}, {hi:5.1f}]"
                f" ({agg['n_success']}/{agg['n_episodes']})  collision "
                f"{agg['collision_pct']:5.1f} %  timeout {agg['timeout_pct']:5.1f} %"
            )
        for arm, est in d.get("replicates", {}).get("arms", {}).items():
            lo, hi = est["interval_pct"]
            lines.append(
                f"  {arm:34s} success {est['success_pct']:5.1f} % [{lo:4.1f}, {hi:5.1f}]"
                f" over {est['replicates']} replicates x {est['n_tasks']} tasks"
            )
    return lines


def _training_sample(cfg: Config, plan: Plan) -> list[dict]:
    """The training tasks driven beside the held-out ones (evaluate.train_tasks of them)."""
    if not cfg.evaluate.train_tasks:
        return []
    how = "reachnav compute-values"
    return common.training_sample(
        common.require(plan.values["dstb"], "the training tasks", how)["tasks"],
        cfg.evaluate.train_tasks,
    )


def _upstream(cfg: Config, plan: Plan) -> dict:
    """The artifacts evaluation reads."""
    return evaluate_upstream(cfg, plan)


def _units(cfg: Config, plan: Plan, driver, hz: float, tasks: list[dict], suffix: str):
    """One driver's units at one frequency, CHUNK tasks each, so that every worker keeps busy."""
    name = _driver_name(*driver)
    split = "train" if suffix else "test"
    return [
        Unit(
            f"{name}@{hz:g}Hz-{i // CHUNK:03d}{suffix}",
            _unit_args(cfg, plan, driver, hz, tasks[i : i + CHUNK], split),
        )
        for i in range(0, len(tasks), CHUNK)
    ]


def _inputs(cfg: Config, plan: Plan) -> dict:
    """What the agents read, by description: the value maps of each expert, each network."""
    out = {"the test tasks": plan.test_values["dstb"]}
    for agent, r in drivers(cfg):
        kind, _, expert = agent.partition("-")
        if kind == "expert":
            out[f"the held-out value maps of {agent}"] = plan.test_values[EXPERT_VARIANT[expert]]
            if cfg.evaluate.train_tasks:
                out[f"the value maps of {agent}"] = plan.values[EXPERT_VARIANT[expert]]
        elif (kind, expert, r) in plan.train:
            out[f"the model {replicate_name(agent, r)}"] = plan.model(kind, expert, r)
    for agent, r in _round_drivers(cfg, plan):
        out[f"the model {_driver_name(agent, r)}"] = _round_model(plan, agent, r)
    return out


def _unit_args(cfg: Config, plan: Plan, driver, hz: float, tasks: list[dict], split: str) -> dict:
    """Plain-data arguments of one (driver, frequency) unit; checks the upstream artifacts exist."""
    agent, r = driver
    kind, _, expert = agent.partition("-")
    base, mark, after = agent.partition(ROUND_MARK)
    args = {
        "agent": agent,
        "label": driver_label(cfg, base, r) + mark + after,
        "hz": hz,
        "tasks": tasks,
        "config": cfg.to_dict(),
        "entries": common.entries_by_name(cfg),
        "base_dir": str(cfg.base_dir),
        "model": None,
        "values_dir": None,
    }
    if kind == "expert":
        values = (plan.test_values if split == "test" else plan.values)[EXPERT_VARIANT[expert]]
        common.require(values, f"the value maps of {agent}", "reachnav compute-values")
        args["values_dir"] = str(values.path)
    elif kind in NETWORKS:
        model = _round_model(plan, agent, r)
        common.require(model, f"the model {_driver_name(agent, r)}", f"reachnav {model.stage}")
        args["model"] = str(model.path / MODEL_FILE)
    elif kind == POLICY:
        args["model"] = str(Path(cfg.base_dir) / cfg.evaluate.models[expert])
    else:
        raise ConfigError(
            f"{cfg.source}: evaluate.agents: {agent!r} is not wayptnav-<expert>, "
            "e2e-<expert> or expert-<expert>"
        )
    return args


def evaluate_unit(
    out: Path, agent, label, hz, tasks, config, entries, base_dir, model, values_dir
) -> dict:
    """Every test task driven by one agent at one replan frequency; episodes into episodes.json."""
    cfg = Config.from_dict(config)
    steps = replan_steps(1.0 / hz)
    episodes = []
    for task in tasks:
        building = common.load_building(
            entries[task["building"]], base_dir, cfg.buildings.resolution, cfg.robot.radius
        )
        planner = make_agent(cfg, agent, building, task, model, values_dir, steps)
        episodes.append(drive(cfg, planner, building, task, steps).to_dict())
    (out / EPISODES_FILE).write_text(json.dumps(episodes))
    return {
        "agent": agent,
        "label": label,
        "hz": hz,
        "episodes": len(episodes),
        "success": sum(e["outcome"] == "success" for e in episodes),
    }


def drive(cfg: Config, planner, building, task: dict, steps: int, on_replan=None):
    """One evaluation episode of a task under a planner, replanning every `steps` steps."""
    from pipelines.simulation.episode import run_episode
    from pipelines.simulation.tasks import Task

    return run_episode(
        planner,
        building.map,
        Task.from_dict(task),
        replan_steps=steps,
        max_time_s=cfg.evaluate.episode_s,
        goal_radius=cfg.generate.goal_radius,
        limits=common.limits_of(cfg),
        on_replan=on_replan,
    )


def make_agent(cfg: Config, agent: str, building, task: dict, model_path, values_dir, steps: int):
    """The planner of an agent for one task."""
    kind, _, expert = agent.partition("-")
    if kind == "expert":
        return common.make_expert(cfg, expert, building, task, Path(values_dir))
    return common.network_agent(cfg, None if kind == POLICY else kind, building, model_path, steps)


def _metrics(cfg: Config, art: Artifact, units: list[Unit], tasks: list[dict]) -> dict:
    """metrics.json: per-episode records and aggregates at the table frequency, and the sweep."""
    from pipelines.evaluation.metrics import metrics_document

    by_hz: dict = {}
    on_train: dict = {}
    for u in units:  # in task order within each agent and frequency
        if ROUND_MARK in u.kwargs["agent"]:
            continue  # an earlier DAgger round's model: the learning curve only
        eps = json.loads((art.unit_path(u.name) / EPISODES_FILE).read_text())
        where = on_train if u.name.endswith(TRAIN_SUFFIX) else by_hz.setdefault(u.kwargs["hz"], {})
        where.setdefault(u.kwargs["label"], []).extend(eps)
    table = by_hz[cfg.evaluate.replan_hz]
    sweep = by_hz if len(by_hz) > 1 else None
    meta = {
        "replan_hz": cfg.evaluate.replan_hz,
        "tasks": len(tasks),
        "difficulty_from": _difficulty_reference(table),
        "unreachable_by_value_maps": [t["task_id"] for t in tasks if not t.get("reachable", True)],
    }
    doc = metrics_document(table, _difficulty(table), sweep, meta=meta)
    _add_replicates(cfg, doc, table)
    if on_train:
        doc["training_tasks"] = metrics_document(
            on_train,
            _difficulty(on_train),
            meta={
                "replan_hz": cfg.evaluate.replan_hz,
                "tasks": len(next(iter(on_train.values()))),
                "split": "train",
                "difficulty_from": _difficulty_reference(on_train),
            },
        )
        _add_replicates(cfg, doc["training_tasks"], on_train)
    curve = _learning_curve(art, units, table, on_train)
    if curve:
        doc["dagger_curve"] = curve
    return doc


# --- DAgger: each network's model of every replicate after every round on the same tasks
def _driver_name(agent: str, replicate: int) -> str:
    """A driver's name in unit names: `<agent>[-r<k>]`, then `@r<round>` for an earlier round."""
    base, mark, after = agent.partition(ROUND_MARK)
    return round_name(base, replicate, int(after)) if mark else replicate_name(base, replicate)


def _round_drivers(cfg: Config, plan: Plan) -> list[tuple[str, int]]:
    """('<agent>@r<k>', replicate) for the model of each round before the last (0: train's)."""
    out = []
    for agent, r in drivers(cfg):
        kind, _, expert = agent.partition("-")
        rounds = plan.dagger.get((kind, expert, r), []) if kind in NETWORKS else []
        out += [(f"{agent}{ROUND_MARK}{rnd.round - 1}", r) for rnd in rounds]
    return out


def _round_model(plan: Plan, agent: str, replicate: int) -> Artifact:
    """The model a network driver drives: after its round when named, else after the last."""
    kind, _, rest = agent.partition("-")
    expert, _, after = rest.partition(ROUND_MARK)
    return plan.model(kind, expert, replicate, int(after) if after else None)


def _round_units(cfg: Config, plan: Plan, tasks: list[dict], train: list[dict]) -> list[Unit]:
    """The models of the rounds before the last on the training sample and (unless
    evaluate.curve_held_out is false) the test tasks."""
    hz = cfg.evaluate.replan_hz
    splits = (("", tasks),) if cfg.evaluate.curve_held_out else ()
    return [
        unit
        for suffix, chosen in (*splits, (TRAIN_SUFFIX, train))
        for driver in _round_drivers(cfg, plan)
        for unit in _units(cfg, plan, driver, hz, chosen, suffix)
    ]


def _learning_curve(art: Artifact, units: list[Unit], table: dict, on_train: dict) -> dict:
    """Per driver with rounds (each replicate apart): success [interval] on held-out ('test') and
    training tasks after every round, round 0 on; the last round is the driver's own row."""
    from pipelines.evaluation.metrics import learning_curve

    rounds: dict = {}
    for u in units:
        label, mark, after = u.kwargs["label"].partition(ROUND_MARK)
        if mark:
            split = "train" if u.name.endswith(TRAIN_SUFFIX) else "test"
            eps = json.loads((art.unit_path(u.name) / EPISODES_FILE).read_text())
            by_round = rounds.setdefault(label, {}).setdefault(int(after), {})
            by_round.setdefault(split, []).extend(eps)
    curve = {}
    for label, by_round in rounds.items():
        last = {"test": table[label], **({"train": on_train[label]} if label in on_train else {})}
        curve[label] = learning_curve([by_round[r] for r in sorted(by_round)] + [last])
    return curve


# --- end DAgger


def _add_replicates(cfg: Config, doc: dict, table: dict) -> None:
    """doc["replicates"]: each replicated arm's success and the paired effects against the
    first, with intervals over tasks and training seeds (pipelines.evaluation.replicates)."""
    from pipelines.evaluation.replicates import replicate_metrics

    arms = [a for a in cfg.evaluate.agents if a.partition("-")[0] in NETWORKS]
    if cfg.train.replicates < 2 or not arms:
        return
    outcomes = {
        agent_label(a): {
            f"r{r}": {
                e["task"]["task_id"]: e["outcome"] == "success"
                for e in table[driver_label(cfg, a, r)]
            }
            for r in range(cfg.train.replicates)
        }
        for a in arms
    }
    doc["replicates"] = replicate_metrics(outcomes, doc["difficulty"], agent_label(arms[0]))


def _calibration(cfg: Config, plan: Plan, doc: dict) -> dict:
    """doc["calibration"]: the measured errors, the bounds and each reachability arm's success
    against its value maps' bound."""
    from pipelines.evaluation.calibration import disturbance_curve
    from pipelines.learning.dagger import gap_percentiles
    from pipelines.stages.calibrate import measured_bound, pooled_gaps

    measured = measured_bound(cfg, plan)
    bounds = {
        "none": {"xy": 0.0, "phi": 0.0},
        "paper": {"xy": cfg.robot.disturbance_xy, "phi": cfg.robot.disturbance_phi},
        "calibrated": {"xy": measured["xy"], "phi": measured["phi"]},
    }
    arms = {
        agent_label(a): a.partition("-")[2]
        for a in cfg.evaluate.agents
        if a.partition("-")[0] == cfg.calibrate.arm.partition("-")[0]
    }
    return {
        "arm": cfg.calibrate.arm,
        "quantile": cfg.calibrate.quantile,
        "tasks": cfg.calibrate.tasks,
        "replicates": len(plan.calibration),
        "prediction_error": gap_percentiles(pooled_gaps(plan)),
        "bounds": bounds,
        "curve": disturbance_curve(doc, arms, bounds),
    }


def _difficulty_reference(table: dict) -> str | None:
    """The expert whose trajectories bin the tasks by difficulty: the reachability one if run."""
    experts = [a for a in table if a.startswith("expert-")]
    return "expert-reachability" if "expert-reachability" in experts else (experts or [None])[0]


def _difficulty(table: dict) -> dict | None:
    """task_id -> the reference expert's minimum distance to obstacles (None without experts)."""
    ref = _difficulty_reference(table)
    if ref is None:
        return None
    return {e["task"]["task_id"]: e["min_obstacle_distance_m"] for e in table[ref]}


def draw(cfg: Config, art: Artifact, doc: dict) -> list[str]:
    """Plots from metrics.json only, and the report that puts them together."""
    from pipelines.evaluation.plots import (
        plot_success_by_difficulty,
        plot_success_vs_frequency,
        plot_trajectories,
    )
    from pipelines.evaluation.report import write_report
    from pipelines.world.pictures import occupancy_picture

    out = art.path / "pictures"
    out.mkdir(exist_ok=True)
    pictures = {"Success by difficulty": plot_success_by_difficulty(doc, out / "difficulty.png")}
    if doc.get("dagger_curve"):
        from pipelines.evaluation.plots import plot_dagger_curve

        pictures["Success by DAgger round"] = plot_dagger_curve(doc, out / "dagger.png")
    if doc.get("calibration", {}).get("curve"):
        from pipelines.evaluation.calibration import plot_disturbance_curve

        pictures["Success against the disturbance bound"] = plot_disturbance_curve(
            doc, out / "disturbance.png"
        )
    if doc.get("sweep"):
        pictures["Success against replan frequency"] = plot_success_vs_frequency(
            doc, out / "frequency.png"
        )
    buildings = {b.name: b for split, b in common.buildings_of(cfg) if split == "test"}
    for name, b in buildings.items():
        ids = sorted(
            {e["task_id"] for eps in doc["episodes"].values() for e in eps if e["building"] == name}
        )
        if ids and cfg.evaluate.plot_tasks:
            pictures[f"Trajectories in {name}"] = plot_trajectories(
                doc,
                ids[: cfg.evaluate.plot_tasks],
                occupancy_picture(b.map),
                b.map.extent,
                out / f"trajectories-{name}.png",
            )
    write_report(doc, art.path, pictures)
    return [str(Path(p).relative_to(art.path)) for p in pictures.values()]


def redraw(cfg: Config, art: Artifact) -> str:
    """--replot: redraw the plots and the report from the saved metrics.json."""
    path = art.path / METRICS
    if not path.is_file():
        raise StoreError(f"{path}: no metrics to redraw; run `reachnav evaluate` first")
    draw(cfg, art, json.loads(path.read_text()))
    return f"evaluate {art.key}: redrew the plots and {art.path / REPORT}"
