"""`reachnav train`: a WayPtNav (waypoint) or end-to-end (controls) network per head and expert."""

from __future__ import annotations

import contextlib
import os
import time

from pipelines.config import Config, ConfigError
from pipelines.stages import common
from pipelines.stages.calibrate import WAITING
from pipelines.stages.plan import CALIBRATED, EXPERT_VARIANT, replicate_name
from pipelines.stages.units import side_by_side
from pipelines.store import MODEL_FILE, Artifact, StoreError, file_digest


def run(session, force: bool = False):
    """Train every model the config asks for; yields closing lines."""
    plan = common.plan_for(session)
    calls = []
    for (head, expert, r), art in plan.train.items():
        if EXPERT_VARIANT[expert] == CALIBRATED and not plan.generate[(expert, r)].done:
            yield f"train [{replicate_name(f'{head}-{expert}', r)}]: {WAITING}"
            continue
        replicate = common.replicate_session(session, r)
        args = (head, expert, art, plan.generate[(expert, r)], force, r)
        calls.append((train_model, replicate, args, art.done and not force))
    yield from side_by_side(session, calls, "train")


def train_model(
    session, head: str, expert: str, art: Artifact, data: Artifact, force: bool, replicate=0
) -> str:
    """Train one model from one generate artifact, resuming from its last checkpoint."""
    from pipelines.learning.training import train

    cfg: Config = session.config
    label = f"train [{replicate_name(f'{head}-{expert}', replicate)}]"
    common.require(data, f"the {expert} dataset", "reachnav generate")
    skip = common.finished(label, art, force, {"generate": data})
    if skip:
        return skip
    redone = art.damage  # a damaged manifest of a model: said in the closing line
    manifest = common.require_intact(data, f"the {expert} dataset", "reachnav generate")
    shards = _shards(data, expert, manifest)
    split = common.train_split(cfg, [e for e in manifest["shards"] if e["samples"] > 0], shards)
    _check_world(cfg)
    start = time.perf_counter()
    leader = int(os.environ.get("RANK", "0")) == 0  # under torchrun only rank 0 owns the artifact
    with art.lock() if leader else contextlib.nullcontext():
        train_shards, val_shards = (
            split.get("train_shards", shards),
            split.get("val_shards", shards),
        )
        summary = train(
            common.train_spec(cfg, head, session.workers),
            train_shards,
            val_shards,
            manifest["normalization"],
            art.path,
            progress=session.progress,
            split=split,
        )
        if leader:
            art.write_manifest(
                {
                    "head": head,
                    "expert": expert,
                    "model": MODEL_FILE,
                    "files": {MODEL_FILE: file_digest(art.path / MODEL_FILE)},
                    "summary": summary,
                    "split": split,
                },
                cfg.to_dict(),
                {"generate": data},
            )
    wall = time.perf_counter() - start
    why = f", redone after a {redone.split(': ', 1)[-1]}" if redone else ""
    return (
        f"{label} {art.key}: {summary['steps']} steps, val loss {summary['final_val_loss']:.4f} "
        f"(mean baseline {summary['val_loss_mean_baseline']:.4f}), {wall:.1f} s{why}: {art.path}"
    )


def _shards(data: Artifact, expert: str, manifest: dict) -> list[str]:
    """The dataset's shard paths that hold samples; an error naming it when none does."""
    shards = [str(data.path / s["path"]) for s in manifest["shards"] if s["samples"] > 0]
    if not shards:
        raise StoreError(
            f"{data.path}: the {expert} dataset has no samples (every episode failed?); "
            "see its episodes.jsonl"
        )
    return shards


def _check_world(cfg: Config) -> None:
    """The global batch divides evenly among the torchrun processes."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if cfg.train.batch_size % world:
        raise ConfigError(
            f"{cfg.source}: train.batch_size {cfg.train.batch_size} is the global "
            f"batch: it must divide evenly among the {world} torchrun processes"
        )
