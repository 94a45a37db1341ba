"""What the stages share: the buildings of a config, the artifact plan, value-map loading."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import pickle
from pathlib import Path

from pipelines.config import Config, ConfigError
from pipelines.dynamics import CarLimits
from pipelines.stages.plan import POLICY, Plan, make_plan, replicate_config
from pipelines.store import UNITS, VALUES, Artifact, Store, StoreError, ttc_unit, ttr_unit
from pipelines.world.camera_model import CameraSpec

SHARD = "shard.zarr"  # a dataset shard in a unit (generate, dagger)


def building_entries(cfg: Config) -> list[tuple[str, dict]]:
    """(split, entry) for every configured building, train first."""
    return [("train", e) for e in cfg.buildings.train] + [("test", e) for e in cfg.buildings.test]


@functools.lru_cache(maxsize=8)
def _load(entry_json: str, base_dir: str, resolution: float, radius: float):
    import dataclasses

    from pipelines.world.buildings import load_building

    entry = json.loads(entry_json)
    if "procedural" in entry:
        entry["procedural"] = {
            "resolution": resolution,
            "robot_radius": radius,
            **(entry["procedural"] or {}),
        }
    building = load_building(entry, Path(base_dir))
    if building.map.robot_radius != radius:
        building = dataclasses.replace(
            building, map=dataclasses.replace(building.map, robot_radius=radius)
        )
    return building


def load_building(entry: dict, cfg_base: str, resolution: float, radius: float):
    """A building from its config entry, cached per process (workers rebuild it once)."""
    return _load(json.dumps(entry, sort_keys=True), str(cfg_base), resolution, radius)


def buildings_of(cfg: Config) -> list[tuple[str, object]]:
    """(split, Building) for the config, names checked unique."""
    out = [
        (split, load_building(e, cfg.base_dir, cfg.buildings.resolution, cfg.robot.radius))
        for split, e in building_entries(cfg)
    ]
    names = [b.name for _, b in out]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ConfigError(
            f"{cfg.source}: buildings: the name {dupes[0]!r} is used twice; "
            "give entries distinct `name`s"
        )
    return out


def entries_by_name(cfg: Config) -> dict[str, dict]:
    """Every configured building's entry by the building's name."""
    return {b.name: e for (_, b), (_, e) in zip(buildings_of(cfg), building_entries(cfg))}


def fingerprints(cfg: Config) -> dict:
    """Content hashes of what the artifacts read from outside the workspace: the building
    entries, each split's tasks of the task files, and the policy files evaluation drives."""
    from pipelines.world.buildings import building_fingerprint

    prints = {
        f"{split}:{i}": building_fingerprint(e, cfg.base_dir)
        for i, (split, e) in enumerate(building_entries(cfg))
    }
    if cfg.tasks.file:
        prints.update(_split_file_prints(_input_file(cfg, "tasks.file", cfg.tasks.file), cfg))
    if cfg.tasks.test_file:
        path = _input_file(cfg, "tasks.test_file", cfg.tasks.test_file)
        prints["tasks.test_file"] = hashlib.sha256(path.read_bytes()).hexdigest()
    for name, file in cfg.evaluate.models.items():
        path = _input_file(cfg, f"evaluate.models.{name}", file)
        prints[f"{POLICY}:{name}"] = hashlib.sha256(path.read_bytes()).hexdigest()
    return prints


def _input_file(cfg: Config, field: str, file: str) -> Path:
    """A file the config names, resolved against its folder; ConfigError when it is missing."""
    path = Path(cfg.base_dir) / file
    if not path.is_file():
        raise ConfigError(f"{cfg.source}: {field}: {path} not found")
    return path


def _split_file_prints(path: Path, cfg: Config) -> dict:
    """Hashes of a task file's training and held-out tasks apart, so that a change to one split's
    tasks re-keys only its value maps (a file that is not a JSON list hashes whole for both)."""
    from pipelines.config import building_entry_name

    data = path.read_bytes()
    try:
        items = json.loads(data)
    except ValueError:
        items = None
    if not isinstance(items, list):
        digest = hashlib.sha256(data).hexdigest()
        return {"tasks.file:train": digest, "tasks.file:test": digest}
    out = {}
    for split in ("train", "test"):
        known = {building_entry_name(e) for e in getattr(cfg.buildings, split)}
        mine = [i for i in items if not isinstance(i, dict) or i.get("building") in known]
        out[f"tasks.file:{split}"] = hashlib.sha256(
            json.dumps(mine, sort_keys=True).encode()
        ).hexdigest()
    return out


def plan_for(session) -> Plan:
    """The artifact plan of a CLI session."""
    return make_plan(session.config, Store(session.workspace), fingerprints(session.config))


def replicate_session(session, replicate: int):
    """The session with one replicate's config (its generate and train seeds)."""
    return dataclasses.replace(session, config=replicate_config(session.config, replicate))


def limits_of(cfg: Config) -> CarLimits:
    """The car's limits from the config."""
    return CarLimits(cfg.robot.v_max, cfg.robot.w_max, cfg.robot.a_max)


def make_expert(cfg: Config, expert: str, building, task: dict, values_dir: Path):
    """The MPC expert of the given kind for one task, on a compute-values artifact's value maps."""
    from pipelines.planning.costs import HeuristicCost

    if expert == "heuristic":
        return tracker_of(cfg, HeuristicCost(building.map, task["goal"]))
    maps = [values_dir / UNITS / u / VALUES for u in (ttr_unit(task), ttc_unit(building.name))]
    return tracker_of(cfg, _reachability_cost(*map(_stamped, maps), cfg.generate.alpha))


def _stamped(path: Path) -> tuple[str, int]:
    """A value map's path and the time its metadata was written (a rewritten map is a new key;
    a missing one is left to the reader's error)."""
    meta = path / "zarr.json"
    return str(path), meta.stat().st_mtime_ns if meta.is_file() else 0


@functools.lru_cache(maxsize=2)
def _reachability_cost(ttr: tuple, ttc: tuple, alpha: float):
    """The cost of one goal's value maps, (path, stamp) each, with their own caps; built once for
    the tasks that share the goal (refining the TTR onto the TTC lattice is most of the set-up)."""
    from pipelines.planning.costs import ReachabilityCost
    from pipelines.reachability.maps import read_value_map

    (ttr_path, _), (ttc_path, _) = ttr, ttc
    return ReachabilityCost(read_value_map(Path(ttr_path)), read_value_map(Path(ttc_path)), alpha)


def tracker_of(cfg: Config, cost=None):
    """The config's planner for a cost (without one, a waypoint tracker)."""
    from pipelines.planning.factory import waypoint_tracker

    return waypoint_tracker(camera_of(cfg), limits_of(cfg), cfg.generate.horizon_s, cost)


def network_agent(
    cfg: Config, kind: str | None, building, model_path: str, steps: int, renderer=None
):
    """A trained network as a planner for one building: WayPtNav ('wayptnav') or 'e2e' (None:
    the model's own head, for a policy file); it sees through `renderer` (default: the
    building's)."""
    from pipelines.evaluation.agents import ControlAgent, WaypointAgent

    net = load_model(model_path, kind)
    renderer = renderer or renderer_of(cfg, building)
    if net.config.head == "e2e":
        return ControlAgent(net, renderer, steps)
    return WaypointAgent(net, renderer, steps, tracker_of(cfg))


_MODELS: dict = {}


def load_model(path: str, kind: str | None):
    """An exported model or its TorchScript export, loaded once per process, checked to be of
    the agent's kind (a policy agent takes the model's own)."""
    if path not in _MODELS:
        from pipelines.evaluation.agents import load_network

        try:
            _MODELS[path] = load_network(path)
        except (
            ValueError,
            KeyError,
            TypeError,
            RuntimeError,
            EOFError,
            pickle.UnpicklingError,
        ) as err:
            raise StoreError(f"{path}: not a reachnav model export ({err})") from None
    net = _MODELS[path]
    if kind is not None and net.config.head != kind:
        raise StoreError(f"{path}: a {net.config.head} model, but the agent needs a {kind} model")
    return net


def training_tasks(cfg: Config, expert: str, values: Artifact) -> list[dict]:
    """The training tasks the value maps call reachable; clear errors when there are none."""
    if not cfg.buildings.train:
        raise ConfigError(
            f"{cfg.source}: buildings.train is empty: generate drives the experts "
            "in the training buildings"
        )
    how = "reachnav compute-values"
    require(values, f"the value maps for the {expert} expert", how)
    tasks = [
        t
        for t in require(values, "the tasks", how)["tasks"]
        if t["split"] == "train" and t["reachable"]
    ]
    if not tasks:
        raise StoreError(
            f"{values.path}: every training task is unreachable by the value maps; "
            "see unreachable_tasks in its manifest"
        )
    return tasks


def training_sample(tasks: list[dict], n: int) -> list[dict]:
    """n training tasks the value maps call reachable: shared out among the training buildings in
    turn, spread evenly over each building's tasks (so over its goals), in the tasks' order."""
    by_building: dict[str, list[int]] = {}
    for i, t in enumerate(tasks):
        if t["split"] == "train" and t["reachable"]:
            by_building.setdefault(t["building"], []).append(i)
    queues = list(by_building.values())
    shares, left = [0] * len(queues), min(n, sum(map(len, queues)))
    while left:
        for k, q in enumerate(queues):
            if left and shares[k] < len(q):
                shares[k], left = shares[k] + 1, left - 1
    picked = {q[j * len(q) // c] for q, c in zip(queues, shares) for j in range(c)}
    return [tasks[i] for i in sorted(picked)]


def train_spec(cfg: Config, head: str, workers: int, epochs: int | None = None):
    """The training arguments of one model (`epochs` instead of train.epochs when given)."""
    from pipelines.learning.training import TrainSpec

    t = cfg.train
    return TrainSpec(
        head=head,
        backbone=t.backbone,
        image_size=t.image_size,
        batch_size=t.batch_size,
        lr=t.lr,
        weight_decay=t.weight_decay,
        epochs=epochs or t.epochs,
        seed=t.seed,
        augment_prob=t.augment_prob,
        precision=t.precision,
        num_workers=max(0, workers - 1),
        backbone_weights=t.backbone_weights or None,
    )


def train_split(cfg: Config, entries: list[dict], shards: list[str]) -> dict:
    """Train/validation split by episode, or by building (the last training building validates);
    `entries` are the manifest records of `shards` (their buildings)."""
    from pipelines.learning.data import shard_episodes, split_by_building, split_by_episode

    if cfg.train.split_by == "episode":
        return split_by_episode(shard_episodes(shards), cfg.train.val_fraction, cfg.train.seed)
    by_shard = {s: e["buildings"] for s, e in zip(shards, entries)}
    buildings = sorted({b for names in by_shard.values() for b in names})
    return split_by_building(by_shard, buildings[-1:])


def renderer_of(cfg: Config, building):
    """The process's renderer of a building's scene with the config's camera."""
    from pipelines.world.camera import renderer_for

    return renderer_for(building.name, building.scene, camera_of(cfg))


def camera_of(cfg: Config) -> CameraSpec:
    """The camera from the config."""
    c = cfg.camera
    return CameraSpec(c.height_m, c.tilt_deg, c.fov_deg, c.width, c.height)


def require(art: Artifact, what: str, how: str) -> dict:
    """The manifest of an upstream artifact, or a clear error saying which stage to run."""
    if not art.done:
        damage = art.damage
        if damage:
            raise StoreError(f"{what}: {damage}; run `{how}` again to redo it")
        raise StoreError(
            f"{what} ({art.stage}/{art.key}) is not computed: run `{how}` first "
            "with the same --config and --set options"
        )
    return art.manifest()


def require_intact(art: Artifact, what: str, how: str) -> dict:
    """require(), and the artifact's units and files still match their digests: a stage never
    reads damaged input (a deleted chunk reads as zeros); the error names what and how to redo."""
    from pipelines.stages.units import damaged

    manifest = require(art, what, how)
    bad = damaged(art, manifest)
    if bad:
        shown = ", ".join(bad[:4]) + (f" and {len(bad) - 4} more" if len(bad) > 4 else "")
        raise StoreError(
            f"{what} ({art.path}): damaged since written: {shown}; run `{how}` to redo them"
        )
    return manifest


def finished(stage: str, art: Artifact, force: bool, upstream: dict | None = None) -> str | None:
    """The closing line when an artifact is done and intact; None when there is work to do.

    `--force` forgets the artifact; damaged units of a finished one are dropped so they are redone;
    one made from upstream content that has changed since (a repair with other bytes) is redone.
    """
    from pipelines.stages.units import repair

    if force:
        with art.lock():  # never delete what another process is writing
            art.reset()
    if not art.done:
        return None
    changed = art.changed_upstream(upstream or {})
    if changed:
        print(f"{stage} {art.key}: {', '.join(changed)} changed since it was made, redoing it")
        with art.lock():
            art.reset()
        return None
    bad = repair(art)
    if bad:
        print(
            f"{stage} {art.key}: {len(bad)} damaged units ({', '.join(bad[:3])}...), redoing them"
        )
        return None
    return f"{stage} {art.key}: done already (use --force to recompute): {art.path}"


def shard_entry(art: Artifact, name: str, result: dict) -> dict:
    """The manifest's record of one shard unit (a unit without samples has no shard)."""
    eps = [e["episode"] for e in result["episodes"]]
    shard = result["shard"]
    return {
        "path": str((art.unit_path(name) / SHARD).relative_to(art.path)) if shard else None,
        "samples": result["samples"],
        "episodes": [min(eps), max(eps)],
        "buildings": sorted({e["building"] for e in result["episodes"]}),
        "digest": shard["digest"] if shard else None,
    }
