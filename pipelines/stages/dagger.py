"""`reachnav dagger`: aggregation rounds (DAgger) after train; each round relabels, then retrains.

Round r drives the model of round r - 1 (round 0: train's) on every training task at the
evaluation's replan frequency, the expert following at a share beta_r of the replans; the expert of
the model's own data labels every state (pipelines/learning/dagger.py), written as shards by the
generate stage's sample code. The retrain reads the generate shards and every round's shards so
far, warm-started from round r - 1's weights with a fresh optimiser, with the generate dataset's
normalisation (the one those weights learned under).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipelines.config import Config
from pipelines.planning.factory import replan_steps
from pipelines.stages import common
from pipelines.stages.plan import CALIBRATED, EXPERT_VARIANT, DaggerRound, Plan, replicate_name
from pipelines.stages.units import Unit, run_units, side_by_side
from pipelines.store import MODEL_FILE, Artifact, file_digest, write_json_atomic

LABELS_FILE = "labels.npz"  # per replan: episode, step, state, driver, why unlabelled
GAPS_FILE = "gaps.npy"  # per step of the network's replans: velocity gap (vx, vy, w)
GAP_REPORT = "prediction_error.json"
EPISODE_BASE = 1_000_000  # round r's episode ids start at r * this (apart from generate's)
REASONS = ("", "outside_window", "collision", "skipped")  # codes of labels.npz's `reason`


def run(session, force: bool = False):
    """Every configured round of every model of every replicate, round by round: each model's
    relabel pass (its shards over the workers), then their retrains side by side; yields
    closing lines. A replicate's rounds run under its config (its generate, train and dagger
    seeds)."""
    plan = common.plan_for(session)
    models = {}
    for (head, expert, r), rounds in plan.dagger.items():
        if EXPERT_VARIANT[expert] == CALIBRATED and not plan.train[(head, expert, r)].done:
            yield f"dagger [{replicate_name(f'{head}-{expert}', r)}]: waits for its model"
            continue
        models[(head, expert, r)] = (common.replicate_session(session, r), rounds)
    for k in range(max((len(rounds) for _, rounds in models.values()), default=0)):
        now = {m: (s, rounds[k]) for m, (s, rounds) in models.items() if k < len(rounds)}
        for model, (replicate, rnd) in now.items():
            yield relabel(replicate, plan, model, rnd, force)
        calls = [
            (retrain, s, (plan, model, rnd, force), rnd.model.done and not force)
            for model, (s, rnd) in now.items()
        ]
        yield from side_by_side(session, calls, f"dagger round {k + 1} retrain")


def beta_of(cfg: Config, round: int) -> float:
    """The share of replans that follow the expert in a round: beta * beta_decay^(round - 1)."""
    return cfg.dagger.beta * cfg.dagger.beta_decay ** (round - 1)


def _label(model: tuple[str, str, int], rnd: DaggerRound, what: str) -> str:
    """A round's name in progress and closing lines: `dagger [<head>-<expert>[-r<k>] round <n>
    data]`."""
    head, expert, r = model
    return f"dagger [{replicate_name(f'{head}-{expert}', r)} round {rnd.round} {what}]"


def relabel(session, plan: Plan, model: tuple[str, str, int], rnd: DaggerRound, force) -> str:
    """Drive the previous model on the training tasks, label its states, write the shards; the
    expert plans on the training buildings' value maps (`plan.values`)."""
    cfg = session.config
    pass_ = Pass(rnd.round, rnd.previous, rnd.data, beta_of(cfg, rnd.round), cfg.dagger.label_every)
    label = _label(model, rnd, "data")
    return drive_and_label(session, plan, model, pass_, label, force, cfg.dagger.tasks or None)


@dataclass(frozen=True)
class Pass:
    """One closed-loop pass: the model `policy` drives (the expert at a share beta of the
    replans) and `data` receives the labelled states (of every label_every-th replan), their
    records and the velocity gaps."""

    round: int
    policy: Artifact
    data: Artifact
    beta: float
    label_every: int = 1


def drive_and_label(
    session, plan: Plan, model: tuple, pass_: Pass, label: str, force, n_tasks: int | None = None
) -> str:
    """A pass over the training tasks of a model's expert: all, or `n_tasks` of them taken in
    turn from each training building (evaluation's sample of training tasks)."""
    cfg: Config = session.config
    head, expert, _ = model
    values = plan.values[EXPERT_VARIANT[expert]]
    inputs = {"policy": pass_.policy, "values": values, "tasks": plan.values["dstb"]}
    skip = common.finished(label, pass_.data, force, inputs)
    if skip:
        return skip
    common.require_intact(pass_.policy, f"the model of {label}", _how(pass_.policy))
    common.require_intact(values, "the value maps", "reachnav compute-values")
    tasks = common.training_tasks(cfg, expert, values)
    if n_tasks is not None:
        tasks = common.training_sample(tasks, n_tasks)
    start = time.perf_counter()
    with pass_.data.lock():
        units = relabel_units(cfg, head, expert, pass_, tasks, values)
        report = run_units(
            relabel_unit,
            pass_.data,
            units,
            workers=session.workers,
            scheduler=session.scheduler,
            progress=session.progress,
            desc=label,
        )
        body = _data_manifest(cfg, pass_, units, report.results)
        pass_.data.write_manifest(body, cfg.to_dict(), inputs)
    gaps = body["prediction_error"]
    xy, w = gaps["xy_norm_m_s"], gaps["w_abs_rad_s"]
    return (
        f"{report.line(label, pass_.data.key)}, {time.perf_counter() - start:.1f} s: "
        f"{body['samples']} labelled states, unlabelled {body['unlabelled']}{_skipped(body)}, "
        f"policy success {body['success']}/{body['episodes']} on training tasks; velocity gap "
        f"|xy| p50/p90/p95 {_fmt(xy)} m/s, |w| {_fmt(w)} rad/s: {pass_.data.path}"
    )


def _skipped(body: dict) -> str:
    """', <n> skipped' when the pass labelled every n-th replan only."""
    return f", {body['skipped']} skipped" if body["skipped"] else ""


def _how(art: Artifact) -> str:
    """The command that makes an artifact."""
    return f"reachnav {art.stage}"


def _fmt(p: dict) -> str:
    """p50/p90/p95 of a percentile record."""
    return "/".join("-" if p[k] is None else f"{p[k]:.3f}" for k in ("p50", "p90", "p95"))


def relabel_units(cfg, head, expert, pass_: Pass, tasks, values: Artifact) -> list[Unit]:
    """The training tasks in shards of generate.episodes_per_shard; plain-data arguments."""
    entries = common.entries_by_name(cfg)
    per = cfg.generate.episodes_per_shard
    return [
        Unit(
            f"shard-{index:05d}",
            {
                "tasks": tasks[first : first + per],
                "first_episode": pass_.round * EPISODE_BASE + first,
                "head": head,
                "expert": expert,
                "entries": {
                    t["building"]: entries[t["building"]] for t in tasks[first : first + per]
                },
                "values_dir": str(values.path),
                "model": str(pass_.policy.path / MODEL_FILE),
                "base_dir": str(cfg.base_dir),
                "config": cfg.to_dict(),
                "seed": (cfg.dagger.seed * 1009 + pass_.round) * 100003 + index,
                "label_every": pass_.label_every,
                "meta": {"round": pass_.round, "policy": pass_.policy.key, "beta": pass_.beta},
            },
        )
        for index, first in enumerate(range(0, len(tasks), per))
    ]


def relabel_unit(
    out: Path,
    tasks,
    first_episode,
    head,
    expert,
    entries,
    values_dir,
    model,
    base_dir,
    config,
    seed,
    meta,
    label_every=1,
) -> dict:
    """One shard: the policy drives its tasks, the expert labels the states; samples and records."""
    from pipelines.learning.dagger import labelled_samples
    from pipelines.samples import write_samples
    from pipelines.world.camera import FrameMemo

    cfg = Config.from_dict(config)
    k = replan_steps(cfg.generate.replan_s)
    rows, episodes, records, gaps = [], [], [], []
    for offset, task in enumerate(tasks):
        building = common.load_building(
            entries[task["building"]], base_dir, cfg.buildings.resolution, cfg.robot.radius
        )
        views = FrameMemo(common.renderer_of(cfg, building))  # the labels reuse the policy's
        run = _relabel_task(
            cfg,
            head,
            expert,
            building,
            task,
            model,
            values_dir,
            seed + offset,
            meta,
            label_every,
            views,
        )
        episode = first_episode + offset
        samples = labelled_samples(run, views, k, episode)
        if samples is not None:
            rows.append(samples)
        records.append(_label_records(run, episode))
        gaps.append(run.gaps)
        episodes.append(_episode_summary(task, run, episode, samples))
    columns = {name: np.concatenate([r[name] for r in records]) for name in records[0]}
    np.savez_compressed(out / LABELS_FILE, **columns)
    np.save(out / GAPS_FILE, np.concatenate(gaps).astype(np.float32))
    if not rows:
        return {"episodes": episodes, "samples": 0, "shard": None, "stats": None}
    attrs = {"buildings": sorted(entries), "expert": expert, "dagger": meta}
    return {"episodes": episodes, **write_samples(out / common.SHARD, rows, attrs)}


def _relabel_task(
    cfg: Config,
    head,
    expert,
    building,
    task: dict,
    model,
    values_dir,
    seed,
    meta,
    label_every,
    renderer,
):
    """The model drives one task at the evaluation's replan frequency, seeing through
    `renderer`; the expert labels it."""
    from pipelines.learning.dagger import relabel_episode
    from pipelines.simulation.tasks import Task

    steps = replan_steps(1.0 / cfg.evaluate.replan_hz)
    return relabel_episode(
        common.network_agent(cfg, head, building, model, steps, renderer),
        common.make_expert(cfg, expert, building, task, Path(values_dir)),
        building.map,
        Task.from_dict(task),
        beta=meta["beta"],
        seed=seed,
        replan_steps=steps,
        label_steps=replan_steps(cfg.generate.replan_s),
        max_time_s=cfg.generate.episode_s,
        goal_radius=cfg.generate.goal_radius,
        limits=common.limits_of(cfg),
        label_every=label_every,
    )


def _label_records(run, episode: int) -> dict:
    """labels.npz's columns for one episode: one row per replan, labelled or not."""
    labels = run.labels
    return {
        "episode": np.full(len(labels), episode, np.int64),
        "step": np.array([r["step"] for r in run.result.replans], np.int32),
        "state": np.array([lab["state"] for lab in labels], np.float32).reshape(-1, 4),
        "driver": np.array([lab["driver"] for lab in labels], np.int8),
        "reason": np.array([REASONS.index(lab["reason"] or "") for lab in labels], np.int8),
    }


def _episode_summary(task: dict, run, episode: int, samples) -> dict:
    """One episode's record in the unit summary."""
    return {
        "task_id": task["task_id"],
        "building": task["building"],
        "episode": episode,
        "outcome": run.result.outcome,
        "time_s": float(run.result.time_s),
        "replans": len(run.labels),
        "samples": 0 if samples is None else int(len(samples["step"])),
        "unlabelled": run.unlabelled,
        "skipped": run.skipped,
        "expert_replans": int(sum(lab["driver"] for lab in run.labels)),
    }


def _data_manifest(cfg: Config, pass_: Pass, units: list[Unit], results: dict) -> dict:
    """The pass's manifest: shards, statistics, counts, the policy's outcomes and the gaps."""
    from pipelines.datasets import merge_stats

    episodes = [e for u in units for e in results[u.name]["episodes"]]
    gaps = measure_prediction_error(pass_.data, [u.name for u in units])
    write_json_atomic(pass_.data.path / GAP_REPORT, gaps)
    stats = [results[u.name]["stats"] for u in units if results[u.name]["stats"]]
    return {
        "round": pass_.round,
        "policy": pass_.policy.key,
        "beta": pass_.beta,
        "replan_hz": cfg.evaluate.replan_hz,
        "shards": [common.shard_entry(pass_.data, u.name, results[u.name]) for u in units],
        "units": {u.name: {"digest": results[u.name]["digest"]} for u in units},
        "normalization": merge_stats(stats) if stats else None,
        "samples": sum(results[u.name]["samples"] for u in units),
        "episodes": len(episodes),
        "success": sum(e["outcome"] == "success" for e in episodes),
        "unlabelled": {
            r: sum(e["unlabelled"][r] for e in episodes) for r in ("outside_window", "collision")
        },
        "skipped": sum(e.get("skipped", 0) for e in episodes),
        "episode_records": episodes,
        "prediction_error": gaps,
    }


def measure_prediction_error(data: Artifact, units: list[str] | None = None) -> dict:
    """The distribution of the gap between the network's plan's velocity and the expert's from the
    same state (per step of each network replan's first interval) in a round's relabel artifact:
    median, 90th and 95th percentiles of |vx|, |vy|, |(vx, vy)| (m/s) and |w| (rad/s)."""
    from pipelines.learning.dagger import gap_percentiles

    names = units if units is not None else list(data.manifest()["units"])
    gaps = [np.load(data.unit_path(n) / GAPS_FILE) for n in names]
    return gap_percentiles(np.concatenate(gaps) if gaps else np.zeros((0, 3)))


def _intact(rnd: DaggerRound) -> dict:
    """The manifest of a round's data, checked against its digests."""
    return common.require_intact(rnd.data, f"the data of round {rnd.round}", "reachnav dagger")


def _all_shards(datasets: list[tuple[Artifact, dict]]) -> tuple[list[dict], list[str]]:
    """The manifest records and paths of the shards with samples of some datasets, in order."""
    entries = [(art, e) for art, m in datasets for e in m["shards"] if e["samples"] > 0]
    return [e for _, e in entries], [str(art.path / e["path"]) for art, e in entries]


def retrain(session, plan: Plan, model: tuple[str, str, int], rnd: DaggerRound, force) -> str:
    """Train on the generate shards and every round's so far, warm-started from the last model."""
    from pipelines.learning.training import train

    cfg: Config = session.config
    head, expert, replicate = model
    label = _label(model, rnd, "model")
    data = plan.generate[(expert, replicate)]
    rounds = plan.dagger[model][: rnd.round]
    inputs = {"generate": data, **{f"data-{r.round}": r.data for r in rounds}, "init": rnd.previous}
    skip = common.finished(label, rnd.model, force, inputs)
    if skip:
        return skip
    redone = rnd.model.damage  # a damaged manifest of a model: said in the closing line
    base = common.require_intact(data, f"the {expert} dataset", "reachnav generate")
    entries, shards = _all_shards([(data, base)] + [(r.data, _intact(r)) for r in rounds])
    split = common.train_split(cfg, entries, shards)
    start = time.perf_counter()
    with rnd.model.lock():
        summary = train(
            common.train_spec(cfg, head, session.workers, cfg.dagger.epochs),
            split.get("train_shards", shards),
            split.get("val_shards", shards),
            base["normalization"],
            rnd.model.path,
            progress=session.progress,
            split=split,
            init_from=str(rnd.previous.path / MODEL_FILE),
        )
        rnd.model.write_manifest(
            {
                "head": head,
                "expert": expert,
                "replicate": replicate,
                "round": rnd.round,
                "warm_start": rnd.previous.key,
                "model": MODEL_FILE,
                "files": {MODEL_FILE: file_digest(rnd.model.path / MODEL_FILE)},
                "summary": summary,
                "split": split,
            },
            cfg.to_dict(),
            inputs,
        )
    why = f", redone after a {redone.split(': ', 1)[-1]}" if redone else ""
    return (
        f"{label} {rnd.model.key}: {summary['steps']} steps on {summary['train_samples']} samples "
        f"(warm start from {rnd.previous.key}), val loss {summary['final_val_loss']:.4f}, "
        f"{time.perf_counter() - start:.1f} s{why}: {rnd.model.path}"
    )
