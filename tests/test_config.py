"""Config loading: defaults, overrides and errors that name the file and the dotted key."""

import pytest

from pipelines.config import DEFAULT_CONFIG, ConfigError, load_config


def write(tmp_path, text):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    return path


def test_default_config_holds_the_papers_parameters():
    cfg = load_config()
    assert (cfg.robot.v_max, cfg.robot.w_max, cfg.robot.a_max) == (0.6, 1.1, 0.4)
    assert (cfg.robot.disturbance_xy, cfg.robot.disturbance_phi) == (0.05, 0.15)
    assert cfg.values.phi_cells == 30 and cfg.values.cap == 100.0
    assert cfg.generate.alpha == 30.0 and cfg.train.batch_size == 48
    assert cfg.source == str(DEFAULT_CONFIG)


def test_overrides_parse_yaml_values(tmp_path):
    cfg = load_config(write(tmp_path, "train: {epochs: 2}\n"),
                      ["train.lr=0.001", "generate.experts=[heuristic]", "train.epochs=5"])
    assert cfg.train.lr == 0.001 and cfg.train.epochs == 5
    assert cfg.generate.experts == ["heuristic"]
    assert cfg.train.batch_size == 48  # untouched keys keep their defaults


@pytest.mark.parametrize("text, overrides, needle", [
    ("train: {epoch: 3}\n", [], "unknown key train.epoch"),
    ("", ["robot.colour=red"], "unknown key robot.colour"),
    ("train: {epochs: three}\n", [], "train.epochs: expected int"),
    ("robot: {v_max: -1}\n", [], "robot.v_max: -1.0 is out of range"),
    ("generate: {experts: [magic]}\n", [], "generate.experts: 'magic' is not one of"),
    ("robot: 3\n", [], "robot: expected a mapping"),
    ("[1, 2]\n", [], "expected a mapping of sections"),
    ("", ["train.epochs"], "expected key=value"),
])
def test_bad_configs_name_file_and_key(tmp_path, text, overrides, needle):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_config(path, overrides)
    assert needle in str(err.value)
    if "key=value" not in needle:
        assert str(path) in str(err.value)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="nope.yaml: config file not found"):
        load_config(tmp_path / "nope.yaml")


def test_configs_in_the_repo_load():
    from pipelines.config import CONFIG_DIR

    for path in sorted(CONFIG_DIR.glob("*.yaml")):
        load_config(path)
