"""Any policy in any building: `reachnav evaluate --model ... --building ...` as config settings."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from pipelines.config import Config, ConfigError, check_name
from pipelines.stages.plan import NETWORKS

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")


def building_entry(text: str) -> dict:
    """A `--building` value as a config entry: a ROS map YAML or mesh file path, or an inline
    YAML entry such as '{procedural: {seed: 7}}'."""
    path = Path(text).expanduser()
    if path.suffix.lower() in (".yaml", ".yml") and path.is_file():
        return {"rosmap": str(path.resolve())}
    if path.suffix.lower() in MESH_SUFFIXES:
        if not path.is_file():
            raise ConfigError(f"--building {text}: mesh file not found")
        return {"mesh": str(path.resolve())}
    try:
        entry = yaml.safe_load(text)
    except yaml.YAMLError:
        entry = None
    if not isinstance(entry, dict):
        raise ConfigError(
            f"--building {text!r}: expected a ROS map YAML file, a mesh file "
            f"({', '.join(MESH_SUFFIXES)}) or an entry like '{{procedural: {{seed: 7}}}}'"
        )
    return entry


def model_agents(cfg: Config, models: tuple[str, ...]) -> tuple[list[str], dict[str, str]]:
    """The agents and evaluate.models for `--model` values: configured network agents by name,
    files (NAME=PATH, or PATH named by its file, or by its folder for model.pt) as policies;
    the config's experts stay."""
    agents = [a for a in cfg.evaluate.agents if a.partition("-")[0] == "expert"]
    files: dict[str, str] = {}
    for text in models:
        if text.partition("-")[0] in NETWORKS and not Path(text).exists():
            agents.append(text)
            continue
        name, _, file = text.rpartition("=") if "=" in text else ("", "", text)
        path = Path(file).expanduser()
        if not path.is_file():
            raise ConfigError(
                f"--model {text}: no such file, and not a network agent "
                "(wayptnav-<expert> or e2e-<expert>)"
            )
        name = name or (path.parent.name if path.stem == "model" else path.stem)
        check_name(name, "--model", "the policy's name (give NAME=PATH)")
        if name in files:
            raise ConfigError(f"--model {text}: the name {name!r} is given twice; use NAME=PATH")
        files[name] = str(path.resolve())
        agents.append(f"policy-{name}")
    return list(dict.fromkeys(agents)), files


def overrides(cfg: Config, models: tuple[str, ...], buildings: tuple[str, ...]) -> list[str]:
    """`--set` items that point evaluation at the given policies and held-out buildings."""
    out = []
    if models:
        agents, files = model_agents(cfg, models)
        out += [f"evaluate.agents={json.dumps(agents)}", f"evaluate.models={json.dumps(files)}"]
        if files and not any(a.partition("-")[0] in NETWORKS for a in agents):
            out.append("evaluate.train_tasks=0")  # a policy's own training tasks are not ours
    if buildings:
        out.append(f"buildings.test={json.dumps([building_entry(b) for b in buildings])}")
    return out
