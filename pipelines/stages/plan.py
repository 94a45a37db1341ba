"""The artifacts a config asks for and their keys: config -> values -> data -> models -> metrics."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from pipelines.config import Config
from pipelines.store import Artifact, Store

# Format versions, part of every key: bump a stage's when its output changes for the same config
# (tests/test_code_versions.py fails when a stage's code changes until its version is reviewed)
# (compute-values 4: value maps as xarray groups, TTR windows over the paths, one map per goal;
# generate 3: scenes drawn as one mesh (bit-identical frames); generate 4, evaluate 5: one
# combined lookup on a finer TTC lattice (costs equal to rounding, near-ties may flip);
# compute-values 5: value functions at the true worst case of the disturbance; generate 5,
# evaluate 6: the expert's cost kernel with fused multiply-adds (costs move by ~1e-12: near-ties
# may flip); compute-values 6: sweeps skip the v rows (not whole columns) whose inputs are
# unchanged (values move by under the 0.01 s tolerance); compute-values 7: a sweep's second
# phase sees the first phase's changes (values move by under 0.005 s); evaluate 7: units of 3
# tasks (were 10); compute-values 9: speeds outside [0, v_max] that no update reads are not
# swept and take the nearest speed's values (the others move by under the 0.01 s tolerance);
# compute-values 10: rows wake only for changes ahead of their quadrant's headings, headings
# split by half-open quarter turns (values move by about the tolerance), and no push along an
# axis where the value falls both ways (up to 0.07 s lower at ridges); compute-values 11: cells
# found by multiplying by 1 / spacing, not dividing (the same where the spacing is a power of
# two; at 0.1 m wall checks may flip, values move by 2e-4 s mean, up to 0.64 s at one node).
# compute-values 12, evaluate 9: the training buildings' value maps apart from the held-out
# buildings' (test tasks sampled per held-out building, with seeds of their own), replicates;
# dagger 1: DAgger rounds (generate, train and evaluate give the same output without rounds).
# calibrate 1: the measured errors of a trained network, the calibrated value maps' bound;
# calibrate 2: measured on tasks taken in turn from each training building (were the first).
# calibrate 3, evaluate 10: the sample of training tasks spread evenly over each building's
# tasks, so over its goals (were its first ones), driven in the tasks' order (were interleaved by
# building: every task rebuilt its goal's cost, a 96-task pass took 3 min).
VERSIONS = {
    "compute-values": 12,
    "generate": 6,
    "train": 2,
    "evaluate": 11,
    "dagger": 2,
    "calibrate": 4,
}

# Settings of the generate section that evaluation uses too: the experts' cost, the trackers'
# horizon and the success radius (a key without them reuses an evaluation when they change).
EVALUATE_USES_OF_GENERATE = ("alpha", "horizon_s", "goal_radius")

# Which value maps each expert plans with: with the paper's disturbance, without (NoDstb), or
# with a bound measured from a trained network's errors (pipelines/stages/calibrate.py).
CALIBRATED = "calibrated"
EXPERT_VARIANT = {
    "reachability": "dstb",
    "heuristic": "dstb",
    "reachability-nodstb": "nodstb",
    "reachability-calibrated": CALIBRATED,
}

# The task settings a split's tasks do not depend on (the task files enter through fingerprints).
NOT_READ_BY = {
    "train": ("test_per_building", "file", "test_file"),
    "test": ("train_per_building", "starts_per_goal", "file", "test_file"),
}

POLICY = "policy"  # agents `policy-<name>` drive the model file `evaluate.models[name]`
NETWORKS = ("wayptnav", "e2e")  # agent kinds that drive a trained model of every replicate


@dataclass(frozen=True)
class Plan:
    """Every artifact of a run, keyed by what distinguishes it.

    `values` are the training buildings' value maps, `test_values` the held-out buildings' (by
    variant); `generate` is keyed by (expert, replicate), `train` and the DAgger rounds of
    `dagger` by (head, expert, replicate); `calibration` (by replicate) measures the errors of
    calibrate.arm's networks that the calibrated variant's bound comes from.
    """

    values: dict[str, Artifact]
    test_values: dict[str, Artifact]
    generate: dict[tuple[str, int], Artifact]
    train: dict[tuple[str, str, int], Artifact]
    evaluate: Artifact
    dagger: dict[tuple[str, str, int], list[DaggerRound]] = field(default_factory=dict)
    calibration: dict[int, Artifact] = field(default_factory=dict)

    def rows(self) -> list[tuple[str, str, Artifact]]:
        """(stage, variant, artifact) for every artifact, in pipeline order."""
        out = [("compute-values", v, a) for v, a in self.values.items()]
        out += [("compute-values", f"test:{v}", a) for v, a in self.test_values.items()]
        out += [("generate", replicate_name(e, r), a) for (e, r), a in self.generate.items()]
        out += [("train", replicate_name(f"{h}-{e}", r), a) for (h, e, r), a in self.train.items()]
        out += [("calibrate", f"errors, replicate {r}", a) for r, a in self.calibration.items()]
        for (h, e, r), rounds in self.dagger.items():
            for rnd in rounds:
                name = f"{replicate_name(f'{h}-{e}', r)} round {rnd.round}"
                out += [
                    ("dagger", f"{name} data", rnd.data),
                    ("dagger", f"{name} model", rnd.model),
                ]
        return out + [("evaluate", "", self.evaluate)]

    def model(self, head: str, expert: str, replicate: int = 0, round: int | None = None):
        """The model of a (head, expert, replicate) after a DAgger round (None: the last; 0:
        train's)."""
        rounds = self.dagger.get((head, expert, replicate), [])
        if round == 0 or not rounds:
            return self.train[(head, expert, replicate)]
        return rounds[-1 if round is None else round - 1].model


def replicate_name(name: str, replicate: int) -> str:
    """An arm's name for one replicate: the name itself for replicate 0, else `name-r<k>`."""
    return name if replicate == 0 else f"{name}-r{replicate}"


def replicate_config(cfg: Config, replicate: int) -> Config:
    """The config of one replicate: generate.seed, train.seed and dagger.seed moved on by its
    number."""
    return dataclasses.replace(
        cfg,
        generate=dataclasses.replace(cfg.generate, seed=cfg.generate.seed + replicate),
        train=dataclasses.replace(cfg.train, seed=cfg.train.seed + replicate),
        dagger=dataclasses.replace(cfg.dagger, seed=cfg.dagger.seed + replicate),
    )


# --- DAgger (pipelines/stages/dagger.py): rounds after train, each keyed by the model before it
@dataclass(frozen=True)
class DaggerRound:
    """One aggregation round: the states `previous` visited, labelled, and the model retrained."""

    round: int
    previous: Artifact
    data: Artifact
    model: Artifact


def dagger_rounds(cfg: Config, store: Store, values: dict, generate: dict, train: dict) -> dict:
    """The rounds of every (head, expert, replicate) model with a head in dagger.heads: each
    replicate's own, from its own model and dataset, relabelled on the training value maps."""
    out = {}
    if not cfg.dagger.rounds:
        return out
    for (head, expert, rep), previous in train.items():
        if head not in cfg.dagger.heads:
            continue
        rcfg = replicate_config(cfg, rep)
        knobs = rcfg.section("dagger")
        knobs.pop("rounds"), knobs.pop("heads")
        if knobs["label_every"] == 1:  # the keys of the rounds made before the option
            knobs.pop("label_every")
        gen_cfg = rcfg.section("generate")
        gen_cfg.pop("experts")
        train_cfg = rcfg.section("train")
        for name in ("heads", "replicates"):
            train_cfg.pop(name)
        drive = {
            "generate": gen_cfg,
            "camera": rcfg.section("camera"),
            "hz": cfg.evaluate.replan_hz,
        }
        maps = {"values": values[EXPERT_VARIANT[expert]].key, "tasks": values["dstb"].key}
        upstream, rounds = {"generate": generate[(expert, rep)].key}, []
        for r in range(1, cfg.dagger.rounds + 1):
            semantic = {**knobs, "round": r, "head": head, "expert": expert}
            data = store.artifact(
                "dagger",
                {**semantic, **drive, "kind": "data"},
                {"policy": previous.key, **maps},
                VERSIONS["dagger"],
            )
            upstream = {**upstream, f"data-{r}": data.key}
            model = store.artifact(
                "dagger",
                {**semantic, "train": train_cfg, "kind": "model"},
                {**upstream, "init": previous.key},
                VERSIONS["dagger"],
            )
            rounds.append(DaggerRound(r, previous, data, model))
            previous = model
        out[(head, expert, rep)] = rounds
    return out


ROUND_MARK = "@r"  # '<agent>@r<k>': the agent's model after round k (0: train's)


def round_name(agent: str, replicate: int, round: int) -> str:
    """A network agent's model of one replicate after a DAgger round: `<agent>[-r<k>]@r<round>`."""
    return f"{replicate_name(agent, replicate)}{ROUND_MARK}{round}"


def round_upstream(cfg: Config, plan: Plan) -> dict:
    """What evaluation reads for the learning curve: each evaluated network's model of every
    replicate after every round before its last ('model:<agent>[-r<k>]@r<round>'; round 0 is
    train's)."""
    out = {}
    for agent in cfg.evaluate.agents:
        head, _, expert = agent.partition("-")
        for rep in range(cfg.train.replicates):
            for rnd in plan.dagger.get((head, expert, rep), []):
                out[f"model:{round_name(agent, rep, rnd.round - 1)}"] = rnd.previous
    return out


def final_models(train: dict, dagger: dict) -> dict:
    """The model evaluation drives for each (head, expert, replicate): its last DAgger round's,
    or train's."""
    return {k: (dagger[k][-1].model if dagger.get(k) else a) for k, a in train.items()}


# --- end DAgger


def evaluated_experts(cfg: Config) -> list[str]:
    """Experts named by the evaluate agents, e.g. 'expert-heuristic' -> 'heuristic'."""
    return [a.split("-", 1)[1] for a in cfg.evaluate.agents if a.startswith("expert-")]


def trained_models(cfg: Config) -> list[tuple[str, str]]:
    """(head, expert) for every model the evaluate agents name, e.g. 'e2e-heuristic'."""
    out = []
    for agent in cfg.evaluate.agents:
        head, _, expert = agent.partition("-")
        if head in NETWORKS and (head, expert) not in out:
            out.append((head, expert))
    for expert in cfg.generate.experts:
        for head in cfg.train.heads:
            if (head, expert) not in out:
                out.append((head, expert))
    arm = tuple(cfg.calibrate.arm.split("-", 1))
    uses = cfg.generate.experts + [e for _, e in out] + evaluated_experts(cfg)
    if CALIBRATED in {EXPERT_VARIANT[e] for e in uses} and arm not in out:
        out.append(arm)  # the calibrated bound is measured on this network
    return out


def test_variants(cfg: Config) -> list[str]:
    """The value-map variants of the held-out buildings: 'dstb' (its expert bins the tasks by
    difficulty) and those of the evaluated experts."""
    return sorted({"dstb"} | {EXPERT_VARIANT[e] for e in evaluated_experts(cfg)})


def evaluate_upstream(cfg: Config, plan: Plan) -> dict:
    """What evaluation reads: every replicate of the models its network agents drive (after the
    last DAgger round), each earlier round's for the learning curve, the held-out buildings'
    value maps, the training ones when it drives training tasks, and the measured errors the
    calibrated bound came from."""
    out = {f"calibration:r{r}": a for r, a in plan.calibration.items()}
    models = final_models(plan.train, plan.dagger)
    for agent in cfg.evaluate.agents:
        head, _, expert = agent.partition("-")
        if head in NETWORKS:
            for r in range(cfg.train.replicates):
                out[f"model:{replicate_name(agent, r)}"] = models[(head, expert, r)]
    out.update(round_upstream(cfg, plan))
    out.update({f"test-values:{v}": plan.test_values[v] for v in test_variants(cfg)})
    if cfg.evaluate.train_tasks:
        out.update({f"values:{v}": plan.values[v] for v in test_variants(cfg)})
    return out


def split_prints(fingerprints: dict, split: str) -> dict:
    """The content hashes one split's value maps read: its buildings and its task file."""
    files = {"train": ["tasks.file:train"], "test": ["tasks.test_file", "tasks.file:test"]}
    prints = {k: v for k, v in fingerprints.items() if k.startswith(f"{split}:")}
    task_file = next((k for k in files[split] if k in fingerprints), None)
    if task_file:
        prints["tasks"] = fingerprints[task_file]
    return prints


def values_semantic(cfg: Config, variant: str, split: str, fingerprints: dict) -> dict:
    """What one split's value maps depend on."""
    robot = cfg.section("robot")
    if variant == "nodstb":
        robot.update(disturbance_xy=0.0, disturbance_phi=0.0)
    if variant == CALIBRATED:  # the bound comes from the measurement (an upstream key)
        robot.pop("disturbance_xy"), robot.pop("disturbance_phi")
        robot["calibrate"] = cfg.section("calibrate")
    tasks = {k: v for k, v in cfg.section("tasks").items() if k not in NOT_READ_BY[split]}
    return {
        "split": split,
        "robot": robot,
        "buildings": split_prints(fingerprints, split),
        "resolution": cfg.buildings.resolution,
        "tasks": tasks,
        "values": cfg.section("values"),
    }


def calibrated(cfg: Config) -> bool:
    """Whether some expert of the config plans on the calibrated value maps."""
    experts = cfg.generate.experts + evaluated_experts(cfg) + [e for _, e in trained_models(cfg)]
    return any(EXPERT_VARIANT[e] == CALIBRATED for e in experts)


def make_plan(cfg: Config, store: Store, fingerprints: dict) -> Plan:
    """All artifact keys for a config; `fingerprints` are the building entries', task files' and
    policy files' content hashes (pipelines.stages.common.fingerprints)."""
    experts = list(dict.fromkeys(cfg.generate.experts + [e for _, e in trained_models(cfg)]))
    variants = sorted({EXPERT_VARIANT[e] for e in experts + evaluated_experts(cfg)} | {"dstb"})

    def values_of(split: str, names, upstream=None) -> dict[str, Artifact]:
        return {
            v: store.artifact(
                "compute-values",
                values_semantic(cfg, v, split, fingerprints),
                upstream or {},
                VERSIONS["compute-values"],
            )
            for v in names
        }

    plain = [e for e in experts if EXPERT_VARIANT[e] != CALIBRATED]
    values = values_of("train", [v for v in variants if v != CALIBRATED])
    test_values = values_of("test", [v for v in test_variants(cfg) if v != CALIBRATED])
    generate, train = _networks(cfg, store, values, plain)
    dagger = dagger_rounds(cfg, store, values, generate, train)
    calibration = {}
    if calibrated(cfg):
        calibration = _calibration(cfg, store, values, final_models(train, dagger))
        upstream = {f"calibration-r{r}": a.key for r, a in calibration.items()}
        values.update(values_of("train", [CALIBRATED], upstream))
        if CALIBRATED in test_variants(cfg):
            test_values.update(values_of("test", [CALIBRATED], upstream))
        more = _networks(cfg, store, values, [e for e in experts if e not in plain])
        generate.update(more[0]), train.update(more[1])
        dagger.update(dagger_rounds(cfg, store, values, *more))
    plan = Plan(values, test_values, generate, train, None, dagger, calibration)
    upstream = {k: a.key for k, a in evaluate_upstream(cfg, plan).items()}
    planner = {k: cfg.section("generate")[k] for k in EVALUATE_USES_OF_GENERATE}
    evaluate_cfg = cfg.section("evaluate")
    evaluate_cfg.pop("models")  # the policies enter by their files' content
    semantic = {
        **evaluate_cfg,
        "camera": cfg.section("camera"),
        "planner": planner,
        "policies": {k: v for k, v in fingerprints.items() if k.startswith(f"{POLICY}:")},
    }
    evaluate = store.artifact("evaluate", semantic, upstream, VERSIONS["evaluate"])
    return dataclasses.replace(plan, evaluate=evaluate)


def _networks(cfg: Config, store: Store, values: dict, experts: list[str]) -> tuple[dict, dict]:
    """The datasets of some experts and the models trained on them, for every replicate."""
    generate, train = {}, {}
    for r in range(cfg.train.replicates):
        rcfg = replicate_config(cfg, r)
        gen_cfg = rcfg.section("generate")
        gen_cfg.pop("experts")
        for expert in experts:
            upstream = {"values": values[EXPERT_VARIANT[expert]].key, "tasks": values["dstb"].key}
            semantic = {**gen_cfg, "expert": expert, "camera": rcfg.section("camera")}
            generate[(expert, r)] = store.artifact(
                "generate", semantic, upstream, VERSIONS["generate"]
            )
        train_cfg = rcfg.section("train")
        for name in ("heads", "replicates"):
            train_cfg.pop(name)
        for head, expert in trained_models(cfg):
            if expert in experts:
                train[(head, expert, r)] = store.artifact(
                    "train",
                    {**train_cfg, "head": head},
                    {"generate": generate[(expert, r)].key},
                    VERSIONS["train"],
                )
    return generate, train


def _calibration(cfg: Config, store: Store, values: dict, models: dict) -> dict[int, Artifact]:
    """Per replicate, the measurement of calibrate.arm's model driving training tasks (the
    network always drives; the arm's expert plans from every state it reaches)."""
    head, _, expert = cfg.calibrate.arm.partition("-")
    out = {}
    for r in range(cfg.train.replicates):
        rcfg = replicate_config(cfg, r)
        gen_cfg = rcfg.section("generate")
        gen_cfg.pop("experts")
        semantic = {
            "arm": cfg.calibrate.arm,
            "tasks": cfg.calibrate.tasks,
            "generate": gen_cfg,
            "camera": rcfg.section("camera"),
            "hz": cfg.evaluate.replan_hz,
            "seed": rcfg.dagger.seed,
        }
        upstream = {
            "policy": models[(head, expert, r)].key,
            "values": values[EXPERT_VARIANT[expert]].key,
            "tasks": values["dstb"].key,
        }
        out[r] = store.artifact("calibrate", semantic, upstream, VERSIONS["calibrate"])
    return out
