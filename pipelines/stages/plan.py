"""The artifacts a config asks for and their keys: config -> values -> data -> models -> metrics."""

from __future__ import annotations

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
# two; at 0.1 m wall checks may flip, values move by 2e-4 s mean, up to 0.64 s at one node);
# dagger 1: DAgger rounds (generate, train and evaluate give the same output without rounds).
VERSIONS = {"compute-values": 11, "generate": 6, "train": 1, "evaluate": 8, "dagger": 1}

# Settings of the generate section that evaluation uses too: the experts' cost, the trackers'
# horizon and the success radius (a key without them reuses an evaluation when they change).
EVALUATE_USES_OF_GENERATE = ("alpha", "horizon_s", "goal_radius")

# Which value maps each expert plans with: with the paper's disturbance or without (NoDstb).
EXPERT_VARIANT = {"reachability": "dstb", "heuristic": "dstb", "reachability-nodstb": "nodstb"}


@dataclass(frozen=True)
class Plan:
    """Every artifact of a run, keyed by what distinguishes it."""

    values: dict[str, Artifact]
    generate: dict[str, Artifact]
    train: dict[tuple[str, str], Artifact]
    evaluate: Artifact
    dagger: dict[tuple[str, str], list[DaggerRound]] = field(default_factory=dict)

    def rows(self) -> list[tuple[str, str, Artifact]]:
        """(stage, variant, artifact) for every artifact, in pipeline order."""
        out = [("compute-values", v, a) for v, a in self.values.items()]
        out += [("generate", e, a) for e, a in self.generate.items()]
        out += [("train", f"{h}-{e}", a) for (h, e), a in self.train.items()]
        for (h, e), rounds in self.dagger.items():
            for r in rounds:
                out += [("dagger", f"{h}-{e} r{r.round} data", r.data)]
                out += [("dagger", f"{h}-{e} r{r.round} model", r.model)]
        return out + [("evaluate", "", self.evaluate)]

    def model(self, head: str, expert: str, round: int | None = None) -> Artifact:
        """The model of a (head, expert) after a DAgger round (None: the last; 0: train's)."""
        rounds = self.dagger.get((head, expert), [])
        if round == 0 or not rounds:
            return self.train[(head, expert)]
        return rounds[-1 if round is None else round - 1].model


# --- DAgger (pipelines/stages/dagger.py): rounds after train, each keyed by the model before it
@dataclass(frozen=True)
class DaggerRound:
    """One aggregation round: the states `previous` visited, labelled, and the model retrained."""

    round: int
    previous: Artifact
    data: Artifact
    model: Artifact


def dagger_rounds(cfg: Config, store: Store, values: dict, generate: dict, train: dict) -> dict:
    """The rounds of every (head, expert) model with a head in dagger.heads."""
    knobs = cfg.section("dagger")
    knobs.pop("rounds"), knobs.pop("heads")
    gen_cfg = cfg.section("generate")
    gen_cfg.pop("experts")
    drive = {"generate": gen_cfg, "camera": cfg.section("camera"), "hz": cfg.evaluate.replan_hz}
    out = {}
    for (head, expert), previous in train.items():
        if head not in cfg.dagger.heads or not cfg.dagger.rounds:
            continue
        maps = {"values": values[EXPERT_VARIANT[expert]].key, "tasks": values["dstb"].key}
        upstream, rounds = {"generate": generate[expert].key}, []
        for r in range(1, cfg.dagger.rounds + 1):
            semantic = {**knobs, "round": r, "head": head, "expert": expert}
            data = store.artifact(
                "dagger",
                {**semantic, **drive, "kind": "data"},
                {"policy": previous.key, **maps},
                VERSIONS["dagger"],
            )
            upstream = {**upstream, f"data-{r}": data.key}
            train_semantic = {**semantic, "train": cfg.section("train"), "kind": "model"}
            model = store.artifact(
                "dagger", train_semantic, {**upstream, "init": previous.key}, VERSIONS["dagger"]
            )
            rounds.append(DaggerRound(r, previous, data, model))
            previous = model
        out[(head, expert)] = rounds
    return out


def round_upstream(cfg: Config, train: dict, dagger: dict) -> dict:
    """What evaluation reads for the learning curve: each evaluated network's model after every
    round before its last ('model:<agent>@r<k>'; round 0 is train's)."""
    out = {}
    for agent in cfg.evaluate.agents:
        head, _, expert = agent.partition("-")
        for r, rnd in enumerate(dagger.get((head, expert), [])):
            out[f"model:{agent}@r{r}"] = rnd.previous
    return out


def final_models(train: dict, dagger: dict) -> dict:
    """The model evaluation drives for each (head, expert): its last DAgger round's, or train's."""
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
        if head in ("wayptnav", "e2e") and (head, expert) not in out:
            out.append((head, expert))
    for expert in cfg.generate.experts:
        for head in cfg.train.heads:
            if (head, expert) not in out:
                out.append((head, expert))
    return out


def evaluate_upstream(cfg: Config, values: dict, train: dict) -> dict:
    """What evaluation reads: the models its network agents drive, the test tasks' value maps and
    those of its experts (an evaluation of the experts alone needs no model)."""
    out = {}
    for agent in cfg.evaluate.agents:
        head, _, expert = agent.partition("-")
        if head in ("wayptnav", "e2e"):
            out[f"model:{head}-{expert}"] = train[(head, expert)]
    variants = {"dstb"} | {EXPERT_VARIANT[e] for e in evaluated_experts(cfg)}
    out.update({f"values:{v}": values[v] for v in sorted(variants)})
    return out


def values_semantic(cfg: Config, variant: str, buildings: dict) -> dict:
    """What the value maps depend on."""
    robot = cfg.section("robot")
    if variant == "nodstb":
        robot.update(disturbance_xy=0.0, disturbance_phi=0.0)
    return {
        "robot": robot,
        "buildings": buildings,
        "resolution": cfg.buildings.resolution,
        "tasks": cfg.section("tasks"),
        "values": cfg.section("values"),
        "test_tasks": solves_test_tasks(cfg, variant),
    }


def solves_test_tasks(cfg: Config, variant: str) -> bool:
    """Whether a value-map variant solves the test tasks' TTR: 'dstb' always (its expert bins
    them by difficulty), another only when an expert planning with it is evaluated."""
    return variant == "dstb" or any(EXPERT_VARIANT[e] == variant for e in evaluated_experts(cfg))


def make_plan(cfg: Config, store: Store, fingerprints: dict) -> Plan:
    """All artifact keys for a config; `fingerprints` are the building entries' content hashes."""
    experts = list(dict.fromkeys(cfg.generate.experts + [e for _, e in trained_models(cfg)]))
    variants = sorted({EXPERT_VARIANT[e] for e in experts + evaluated_experts(cfg)} | {"dstb"})
    values = {
        v: store.artifact(
            "compute-values", values_semantic(cfg, v, fingerprints), {}, VERSIONS["compute-values"]
        )
        for v in variants
    }
    gen_cfg = cfg.section("generate")
    gen_cfg.pop("experts")
    generate = {}
    for expert in experts:
        upstream = {"values": values[EXPERT_VARIANT[expert]].key, "tasks": values["dstb"].key}
        semantic = {**gen_cfg, "expert": expert, "camera": cfg.section("camera")}
        generate[expert] = store.artifact("generate", semantic, upstream, VERSIONS["generate"])
    train_cfg = cfg.section("train")
    train_cfg.pop("heads")
    train = {}
    for head, expert in trained_models(cfg):
        semantic = {**train_cfg, "head": head}
        train[(head, expert)] = store.artifact(
            "train", semantic, {"generate": generate[expert].key}, VERSIONS["train"]
        )
    dagger = dagger_rounds(cfg, store, values, generate, train)
    models = final_models(train, dagger)
    reads = {**evaluate_upstream(cfg, values, models), **round_upstream(cfg, train, dagger)}
    upstream = {k: a.key for k, a in reads.items()}
    planner = {k: cfg.section("generate")[k] for k in EVALUATE_USES_OF_GENERATE}
    semantic = {**cfg.section("evaluate"), "camera": cfg.section("camera"), "planner": planner}
    evaluate = store.artifact("evaluate", semantic, upstream, VERSIONS["evaluate"])
    return Plan(values, generate, train, evaluate, dagger)
