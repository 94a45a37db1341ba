"""`reachnav evaluate --model ... --building ...`: the options as config settings."""

from pathlib import Path

import pytest

from pipelines.config import ConfigError, load_config
from pipelines.stages.retarget import building_entry, model_agents, overrides

TINY = Path(__file__).parent / "data" / "tiny.yaml"
MAPS = Path(__file__).parent / "data" / "maps"


def test_a_building_is_a_ros_map_a_mesh_file_or_an_entry(tmp_path):
    assert building_entry(str(MAPS / "depot.yaml")) == {
        "rosmap": str((MAPS / "depot.yaml").resolve())
    }
    mesh = tmp_path / "scan.obj"
    mesh.write_text("v 0 0 0\n")
    assert building_entry(str(mesh)) == {"mesh": str(mesh.resolve())}
    assert building_entry("{procedural: {seed: 7}}") == {"procedural": {"seed": 7}}
    with pytest.raises(ConfigError, match="mesh file not found"):
        building_entry(str(tmp_path / "gone.glb"))
    with pytest.raises(ConfigError, match="expected a ROS map YAML file, a mesh file"):
        building_entry("not-a-building")


def test_models_replace_the_networks_and_keep_the_experts(tmp_path):
    cfg = load_config(TINY)
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "model.pt").write_bytes(b"weights")
    (tmp_path / "ours.pt").write_bytes(b"weights")
    agents, files = model_agents(
        cfg,
        (
            "wayptnav-reachability",
            str(tmp_path / "run" / "model.pt"),
            f"mine={tmp_path / 'ours.pt'}",
        ),
    )
    assert agents == ["expert-reachability", "wayptnav-reachability", "policy-run", "policy-mine"]
    assert files == {"run": str(tmp_path / "run" / "model.pt"), "mine": str(tmp_path / "ours.pt")}
    with pytest.raises(ConfigError, match="no such file, and not a network agent"):
        model_agents(cfg, (str(tmp_path / "missing.pt"),))
    with pytest.raises(ConfigError, match="given twice"):
        model_agents(cfg, (str(tmp_path / "ours.pt"), str(tmp_path / "ours.pt")))


def test_the_settings_load_as_a_valid_config(tmp_path):
    (tmp_path / "ours.pt").write_bytes(b"weights")
    cfg = load_config(TINY)
    sets = overrides(cfg, (f"mine={tmp_path / 'ours.pt'}",), (str(MAPS / "depot.yaml"),))
    out = load_config(TINY, sets)
    assert out.evaluate.agents == ["expert-reachability", "policy-mine"]
    assert out.evaluate.models == {"mine": str(tmp_path / "ours.pt")}
    assert out.buildings.test == [{"rosmap": str((MAPS / "depot.yaml").resolve())}]
    assert out.evaluate.train_tasks == 0 and out.buildings.train == cfg.buildings.train
    with pytest.raises(ConfigError, match="names no model of evaluate.models"):
        load_config(TINY, ["evaluate.agents=[policy-nobody]"])
