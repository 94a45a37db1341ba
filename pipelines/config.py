"""Config: one frozen dataclass per stage, loaded from YAML with `--set key=value` overrides."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from pipelines.errors import ReachnavError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DEFAULT_CONFIG = CONFIG_DIR / "default.yaml"


class ConfigError(ReachnavError, ValueError):
    """A config that cannot be used; the message names the file and the dotted key."""


SAFE_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]*")
SAFE_NAME_RULE = "letters, digits, '.', '_' and '-', not starting with '.'"
NAME_MAX = 128


def check_name(value, where: str, field_name: str) -> str:
    """A building name or task id, checked to be data and not a path; ConfigError naming it.

    Names become folder names in the workspace (units/ttc-<building>, units/ttr-<task>), so they
    may hold only SAFE_NAME_RULE: no separators, no '..', nothing hidden.
    """
    if not isinstance(value, str) or not SAFE_NAME.fullmatch(value) or len(value) > NAME_MAX:
        raise ConfigError(
            f"{where}: {field_name}: {value!r} is not a valid name (use only "
            f"{SAFE_NAME_RULE}, at most {NAME_MAX} characters)"
        )
    return value


def _as_name(value):
    """Integer ids and names read as their decimal text (as str() always did); others as is."""
    return str(value) if isinstance(value, int) and not isinstance(value, bool) else value


def task_file_names(items: list, where: str) -> list:
    """The task id of each item of a task file (default <building>-<index:04d>), checked.

    task_id and a non-empty goal_id must be safe names (check_name) and task ids unique in the
    file; ConfigError naming the file (`where`), the task's index and field, and the value.
    Items that are not objects get None (read_task_file reports them).
    """
    ids, seen = [], {}
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            ids.append(None)
            continue
        task_id = _as_name(item.get("task_id", f"{item.get('building')}-{i:04d}"))
        check_name(task_id, where, f"task {i}: task_id")
        goal_id = _as_name(item.get("goal_id") or "")
        if goal_id != "":
            check_name(goal_id, where, f"task {i}: goal_id")
        if task_id in seen:
            raise ConfigError(
                f"{where}: task {i}: task_id {task_id!r} is already used by task "
                f"{seen[task_id]}; task ids must be unique in the file"
            )
        seen[task_id] = i
        ids.append(task_id)
    return ids


def building_entry_name(entry) -> str | None:
    """The name a building entry gets: its `name`, procedural-<seed>, or its file's stem.

    None for an entry too malformed to name (the building loader reports it). Must agree with
    pipelines.world.buildings.load_building.
    """
    if not isinstance(entry, dict):
        return None
    name = entry.get("name")
    if name is not None and name != "":
        return _as_name(name)
    if "procedural" in entry:
        fields = entry["procedural"] or {}
        return f"procedural-{fields.get('seed', 0)}" if isinstance(fields, dict) else None
    for kind in ("rosmap", "mesh"):
        if isinstance(entry.get(kind), (str, Path)):
            return Path(entry[kind]).expanduser().stem
    return None


def _f(default, lo=None, hi=None, doc=""):
    """A field with a default, an optional closed range and a one-line description."""
    if isinstance(default, (list, dict)):
        return field(
            default_factory=lambda: typing.cast(Any, default).copy(),
            metadata={"lo": lo, "hi": hi, "doc": doc},
        )
    return field(default=default, metadata={"lo": lo, "hi": hi, "doc": doc})


@dataclass(frozen=True)
class RobotConfig:
    """The car's limits, its size and the worst-case disturbance bounds."""

    v_max: float = _f(0.6, 0.01, 10.0, "top speed (m/s)")
    w_max: float = _f(1.1, 0.01, 10.0, "turn-rate limit (rad/s)")
    a_max: float = _f(0.4, 0.01, 10.0, "acceleration limit (m/s^2)")
    radius: float = _f(0.18, 0.0, 2.0, "obstacles are dilated by this (m)")
    disturbance_xy: float = _f(0.05, 0.0, 1.0, "xy disturbance disc radius (m/s)")
    disturbance_phi: float = _f(0.15, 0.0, 2.0, "heading disturbance bound (rad/s)")


@dataclass(frozen=True)
class CameraConfig:
    """The robot's camera."""

    height_m: float = _f(0.8, 0.05, 3.0)
    tilt_deg: float = _f(45.0, 0.0, 90.0)
    fov_deg: float = _f(90.0, 10.0, 170.0)
    width: int = _f(224, 8, 2048)
    height: int = _f(224, 8, 2048)


@dataclass(frozen=True)
class BuildingsConfig:
    """Train and held-out test buildings: `{procedural: {...}}`, `{rosmap: P}`, `{mesh: P}`."""

    train: list = _f([{"procedural": {"seed": 1}}])
    test: list = _f([{"procedural": {"seed": 101}}])
    resolution: float = _f(0.05, 0.005, 1.0, "occupancy cell size (m)")


@dataclass(frozen=True)
class TasksConfig:
    """Navigation tasks sampled per building (docs/paper.md rules)."""

    train_per_building: int = _f(50, 1, 100000)
    test_per_building: int = _f(200, 1, 100000)
    seed: int = _f(0, 0)
    start_clearance: float = _f(0.5, 0.0, 5.0)
    goal_clearance: float = _f(0.5, 0.0, 5.0)
    max_geodesic: float = _f(6.0, 0.5, 100.0)
    min_geodesic: float = _f(1.0, 0.0, 100.0)
    detour_max: float = _f(0.5, 0.0, 10.0)
    starts_per_goal: int = _f(1, 1, 1000, "training starts per goal: one TTR map serves them all")
    file: str = _f("", doc="JSON task list [{building, start: [x, y, phi], goal: [x, y]}] instead")
    test_file: str = _f(
        "", doc="JSON task list for the held-out buildings only (instead of file's or sampled ones)"
    )


@dataclass(frozen=True)
class ValuesConfig:
    """compute-values: the TTC map per building and a TTR map per task."""

    xy_spacing: float = _f(0.1, 0.01, 1.0, "TTR grid spacing in x and y, and TTC's as stored (m)")
    ttc_spacing: float = _f(
        0.05, 0.01, 1.0, "TTC is solved at this spacing (a divisor of xy_spacing)"
    )
    ttc_resample: bool = _f(
        True,
        doc="store TTC resampled to xy_spacing, as the paper's code did; "
        "false keeps the solve's spacing, so the cost's lookups do not smear "
        "walls by a TTR cell and doors a few cells wide stay open",
    )
    v_cells: int = _f(9, 3, 64, "speed nodes over [v_lo, v_hi]")
    v_lo: float = _f(-0.1, -1.0, 0.0)
    v_hi: float = _f(0.7, 0.1, 10.0)
    phi_cells: int = _f(30, 4, 256, "heading cells, periodic")
    window_margin: float = _f(2.0, 0.0, 20.0, "TTR window: start/goal box plus this (m)")
    goal_radius: float = _f(0.1, 0.01, 2.0, "TTR goal disc radius (m)")
    cap: float = _f(100.0, 1.0, 1e4, "TTC_max and the TTR of unreachable states (s)")


@dataclass(frozen=True)
class GenerateConfig:
    """generate: MPC experts rolled out into sharded zarr datasets."""

    experts: list = _f(["reachability"], doc="reachability | heuristic | reachability-nodstb")
    replan_s: float = _f(1.5, 0.05, 10.0, "control horizon between replans (s)")
    horizon_s: float = _f(6.0, 0.5, 20.0, "spline horizon (s)")
    alpha: float = _f(30.0, 0.0, 1e4, "weight of (TTC_max - TTC) in ReachabilityCost")
    episode_s: float = _f(80.0, 1.0, 1e4, "episode time limit (s)")
    goal_radius: float = _f(0.3, 0.01, 5.0, "success radius, geodesic (m)")
    keep_failures: bool = _f(False, doc="keep samples of unsuccessful episodes for training")
    explore_p: float = _f(
        0.0,
        0.0,
        1.0,
        "DART-style option beside the paper's method (0): the chance per replan that the robot "
        "follows a random near-best candidate instead of the best; the label stays the expert's",
    )
    explore_slack: float = _f(
        0.2, 0.0, 10.0, "an exploring candidate costs at most (1 + this) x the best one's cost"
    )
    episodes_per_shard: int = _f(25, 1, 100000)
    seed: int = _f(0, 0)


@dataclass(frozen=True)
class TrainConfig:
    """train: WayPtNav (waypoint) and end-to-end (controls) networks."""

    heads: list = _f(["wayptnav", "e2e"], doc="wayptnav | e2e")
    backbone: str = _f("small", doc="small | resnet50")
    backbone_weights: str = _f("", doc="local torchvision resnet50 state dict (optional)")
    image_size: int = _f(96, 16, 1024)
    batch_size: int = _f(48, 1, 4096)
    lr: float = _f(1e-4, 1e-8, 1.0)
    weight_decay: float = _f(1e-6, 0.0, 1.0)
    epochs: int = _f(10, 1, 100000)
    augment_prob: float = _f(0.5, 0.0, 1.0)
    precision: str = _f(
        "auto",
        doc="auto | bf16 | fp32: bfloat16 autocast (weights stay float32); auto takes it where "
        "the device runs it natively (CUDA, a CPU with AVX512-BF16 or AMX)",
    )
    val_fraction: float = _f(0.1, 0.0, 0.9)
    split_by: str = _f("episode", doc="episode | building")
    seed: int = _f(0, 0)
    replicates: int = _f(
        1,
        1,
        100,
        "independent replicates of every network: replicate r generates its data with "
        "generate.seed + r and trains with train.seed + r",
    )


@dataclass(frozen=True)
class DaggerConfig:
    """dagger: aggregation rounds after train (Ross et al. 2011): the network drives the training
    tasks, the expert labels every state it visits, the network is retrained on all the data."""

    rounds: int = _f(0, 0, 100, "aggregation rounds after train (0: none)")
    heads: list = _f(["wayptnav"], doc="the heads that get rounds: wayptnav | e2e")
    beta: float = _f(
        0.0, 0.0, 1.0, "round 1's chance per replan that the expert's plan is followed instead"
    )
    beta_decay: float = _f(0.5, 0.0, 1.0, "round r follows the expert at beta * beta_decay^(r-1)")
    epochs: int = _f(4, 1, 100000, "epochs of each retrain, warm-started from the last round")
    tasks: int = _f(
        0,
        0,
        100000,
        "training tasks each round drives, shared among the training buildings and spread over "
        "each one's goals (as evaluate.train_tasks; 0: all of them)",
    )
    label_every: int = _f(
        1,
        1,
        1000,
        "the expert labels the state of every n-th replan of a round (1: every replan); the "
        "network drives throughout",
    )
    seed: int = _f(0, 0)


@dataclass(frozen=True)
class CalibrateConfig:
    """calibrate: the disturbance bound of the reachability-calibrated expert, measured from a
    trained network's errors (the paper's future work)."""

    arm: str = _f(
        "wayptnav-reachability", doc="the network (<head>-<expert>) whose errors are measured"
    )
    quantile: float = _f(
        0.9, 0.01, 1.0, "the bound is this quantile of the measured velocity gaps (|xy|, |w|)"
    )
    tasks: int = _f(
        30,
        1,
        100000,
        "training tasks each replicate of the arm drives to measure, shared among the training "
        "buildings and spread over each one's goals (as evaluate.train_tasks)",
    )


@dataclass(frozen=True)
class EvaluateConfig:
    """evaluate: closed-loop navigation in held-out buildings."""

    agents: list = _f(
        [
            "wayptnav-reachability",
            "wayptnav-heuristic",
            "e2e-reachability",
            "e2e-heuristic",
            "expert-reachability",
            "expert-heuristic",
        ]
    )
    replan_hz: float = _f(4.0, 0.01, 100.0)
    sweep_hz: list = _f([], doc="replan frequencies to sweep, e.g. [0.67, 1, 2, 4, 6.67]")
    episode_s: float = _f(80.0, 1.0, 1e4)
    plot_tasks: int = _f(4, 0, 100)
    train_tasks: int = _f(0, 0, 100000, "also drive this many training tasks, reported apart")
    curve_held_out: bool = _f(
        True,
        doc="the learning curve drives every DAgger round's model on the held-out tasks too "
        "(false: the earlier rounds' on the training tasks only)",
    )
    models: dict = _f(
        {},
        doc="name -> model file (model.pt from train, or its TorchScript export) that the agent "
        "policy-<name> drives",
    )


@dataclass(frozen=True)
class Config:
    """The whole run."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    buildings: BuildingsConfig = field(default_factory=BuildingsConfig)
    tasks: TasksConfig = field(default_factory=TasksConfig)
    values: ValuesConfig = field(default_factory=ValuesConfig)
    generate: GenerateConfig = field(default_factory=GenerateConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    dagger: DaggerConfig = field(default_factory=DaggerConfig)
    calibrate: CalibrateConfig = field(default_factory=CalibrateConfig)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    source: str = field(default="<defaults>", compare=False)

    def section(self, name: str) -> dict:
        """One section as plain data (for keys and manifests)."""
        return dataclasses.asdict(getattr(self, name))

    def to_dict(self) -> dict:
        """The resolved config as plain data."""
        data = dataclasses.asdict(self)
        data.pop("source")
        return data

    @classmethod
    def from_dict(cls, data: dict, where: str = "<artifact config>") -> Config:
        """A config from its resolved plain-data form (as written into artifacts), validated."""
        cfg = _build(cls, data, "", Path(where))
        _check_whole(cfg, Path(where))
        return cfg

    @property
    def base_dir(self) -> Path:
        """Relative paths in the config resolve against the config file's folder."""
        return Path(self.source).parent if self.source != "<defaults>" else Path.cwd()


CHOICES = {
    "generate.experts": {
        "reachability",
        "heuristic",
        "reachability-nodstb",
        "reachability-calibrated",
    },
    "train.heads": {"wayptnav", "e2e"},
    "train.backbone": {"small", "resnet50"},
    "train.split_by": {"episode", "building"},
    "train.precision": {"auto", "bf16", "fp32"},
    "dagger.heads": {"wayptnav", "e2e"},
}
AGENT_KINDS = ("wayptnav", "e2e", "expert")  # evaluate.agents: <kind>-<expert>


def load_config(path: str | Path | None = None, overrides: list[str] = ()) -> Config:
    """Load a YAML config (the default when None), apply `key=value` overrides, validate it all."""
    path = Path(path) if path else DEFAULT_CONFIG
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (yaml.YAMLError, ValueError) as err:  # ValueError: not UTF-8, an int too long
        raise ConfigError(f"{path}: not valid YAML: {one_line(err)}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of sections at the top level")
    for item in overrides:
        _apply_override(data, item, path)
    cfg = _build(Config, data, "", path)
    _check_whole(cfg, path)
    cfg = dataclasses.replace(cfg, source=str(path.resolve()))
    _check_task_file(cfg)
    return cfg


def _check_task_file(cfg: Config) -> None:
    """Check the names in the task files at load time, before any stage writes (when readable)."""
    for name in ("file", "test_file"):
        if not getattr(cfg.tasks, name):
            continue
        task_path = cfg.base_dir / getattr(cfg.tasks, name)
        try:
            items = json.loads(task_path.read_text())
        except (OSError, ValueError):
            continue  # missing or not JSON: read_task_file says so, naming the file
        if isinstance(items, list):
            task_file_names(items, str(task_path))


def _check_whole(cfg: Config, path: Path) -> None:
    """Checks across fields: building names, evaluate agents and sweep frequencies."""
    seen: dict[str, str] = {}
    for split in ("train", "test"):
        for i, entry in enumerate(getattr(cfg.buildings, split)):
            key = f"buildings.{split}[{i}]"
            _check_entry(entry, f"{path}: {key}")
            name = building_entry_name(entry)
            if name is None:
                continue  # an entry whose file is missing is reported by the building loader
            field_name = f"{key}.name" if isinstance(entry, dict) and entry.get("name") else key
            check_name(name, str(path), f"{field_name} (building name)")
            if name in seen:
                raise ConfigError(
                    f"{path}: {field_name}: the building name {name!r} is already "
                    f"used by {seen[name]}; give entries distinct `name`s"
                )
            seen[name] = key
    if cfg.generate.explore_p > 0 and "e2e" in cfg.train.heads:
        raise ConfigError(
            f"{path}: generate.explore_p: exploring data labels waypoints only, and the e2e "
            "head learns the executed controls; drop e2e from train.heads or set explore_p: 0"
        )
    agents = cfg.evaluate.agents
    if not agents:
        raise ConfigError(
            f"{path}: evaluate.agents: empty; name at least one agent, e.g. wayptnav-reachability"
        )
    _check_models(cfg, path)
    experts = sorted(CHOICES["generate.experts"])
    for agent in agents:
        kind, _, expert = agent.partition("-") if isinstance(agent, str) else ("", "", "")
        if kind == "policy" and expert not in cfg.evaluate.models:
            raise ConfigError(
                f"{path}: evaluate.agents: {agent!r} names no model of evaluate.models "
                f"(it has {sorted(cfg.evaluate.models) or 'none'})"
            )
        if kind != "policy" and (kind not in AGENT_KINDS or expert not in experts):
            raise ConfigError(
                f"{path}: evaluate.agents: {agent!r} is not <kind>-<expert> with kind "
                f"one of {list(AGENT_KINDS)} and expert one of {experts}, or policy-<name> "
                "of evaluate.models"
            )
    if len(set(agents)) != len(agents):
        dupe = next(a for a in agents if agents.count(a) > 1)
        raise ConfigError(f"{path}: evaluate.agents: {dupe!r} is listed twice")
    _check_calibrate(cfg, path)
    for hz in cfg.evaluate.sweep_hz:
        if not isinstance(hz, (int, float)) or isinstance(hz, bool) or not _finite(hz) or hz <= 0:
            raise ConfigError(f"{path}: evaluate.sweep_hz: {hz!r} is not a frequency > 0 (Hz)")


def _check_calibrate(cfg: Config, path: Path) -> None:
    """calibrate.arm names a network trained on an expert with a bound of its own."""
    head, _, expert = cfg.calibrate.arm.partition("-")
    experts = sorted(CHOICES["generate.experts"] - {"reachability-calibrated"})
    if head not in CHOICES["train.heads"] or expert not in experts:
        raise ConfigError(
            f"{path}: calibrate.arm: {cfg.calibrate.arm!r} is not <head>-<expert> with head one "
            f"of {sorted(CHOICES['train.heads'])} and expert one of {experts} (the calibrated "
            "expert cannot measure its own bound)"
        )


def _check_models(cfg: Config, path: Path) -> None:
    """evaluate.models maps names (they name agents and folders) to model file paths."""
    for name, file in cfg.evaluate.models.items():
        check_name(name, str(path), "evaluate.models (a model's name)")
        if not isinstance(file, str) or not file:
            raise ConfigError(f"{path}: evaluate.models.{name}: expected a model file's path")


def _check_entry(entry, where: str) -> None:
    """A building entry's shape (one source, known keys, a valid procedural spec); ConfigError
    naming the file and key, before any stage runs."""
    from pipelines.world.buildings import check_entry  # the world layer imports this module
    from pipelines.world.occupancy import MapError

    try:
        check_entry(entry)
    except MapError as err:
        raise ConfigError(f"{where}: {err}") from None


def _finite(value: float) -> bool:
    """math.isfinite, False for an integer beyond any float too (instead of OverflowError)."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _apply_override(data: dict, item: str, path: Path) -> None:
    """Set a dotted key from a `key=value` string, the value parsed as YAML."""
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected key=value, e.g. train.epochs=3")
    key, raw = item.split("=", 1)
    parts = key.strip().split(".")
    node = data
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"--set {key}: {part} is not a section")
    try:
        node[parts[-1]] = yaml.safe_load(raw)
    except (yaml.YAMLError, ValueError) as err:
        raise ConfigError(f"--set {key}: {raw!r} is not a YAML value ({one_line(err)})") from None


def one_line(err: BaseException) -> str:
    """An error's text on one line (YAML's span several, pointing at the column)."""
    return " ".join(str(err).split())


def _build(cls, data: Any, prefix: str, path: Path):
    """Build a dataclass from plain data, naming the file and dotted key in any error."""
    where = prefix.rstrip(".") or "top level"
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: {where}: expected a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name != "source"}
    unknown = sorted(set(data) - set(fields), key=str)
    if unknown:
        shown = unknown[0] if str(unknown[0]).isprintable() else repr(unknown[0])
        raise ConfigError(f"{path}: unknown key {prefix}{shown} (known: {', '.join(fields)})")
    hints = typing.get_type_hints(cls)
    values = {
        name: _value(fields[name], hints[name], data[name], f"{prefix}{name}", path)
        for name in data
    }
    return cls(**values)


def _value(f: dataclasses.Field, hint, raw, key: str, path: Path):
    """Check one value's type, range and choices."""
    if dataclasses.is_dataclass(hint):
        return _build(hint, raw, key + ".", path)
    origin = typing.get_origin(hint) or hint
    if origin is Literal:
        origin = str
    if isinstance(origin, types.UnionType):
        origin = object
    ok = {
        float: isinstance(raw, (int, float)) and not isinstance(raw, bool),
        int: isinstance(raw, int) and not isinstance(raw, bool),
        bool: isinstance(raw, bool),
        str: isinstance(raw, str),
        list: isinstance(raw, list),
        dict: isinstance(raw, dict),
    }.get(origin, True)
    if not ok:
        raise ConfigError(f"{path}: {key}: expected {origin.__name__}, got {raw!r}")
    try:
        value = float(raw) if origin is float else raw
    except OverflowError:  # an integer beyond any float
        value = math.inf
    if origin is float and not math.isfinite(value):
        raise ConfigError(f"{path}: {key}: {value!r} is not a finite number")
    lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
    if lo is not None and value < lo or hi is not None and value > hi:
        raise ConfigError(f"{path}: {key}: {value!r} is out of range [{lo}, {hi}]")
    choices = CHOICES.get(key)
    items = value if isinstance(value, list) else [value]
    bad = [v for v in items if choices and not (isinstance(v, str) and v in choices)]
    if bad:
        raise ConfigError(f"{path}: {key}: {bad[0]!r} is not one of {sorted(choices)}")
    return value
