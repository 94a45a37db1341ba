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
    cfg = load_config(
        write(tmp_path, "train: {epochs: 2}\n"),
        ["train.lr=0.001", "generate.experts=[heuristic]", "train.epochs=5"],
    )
    assert cfg.train.lr == 0.001 and cfg.train.epochs == 5
    assert cfg.generate.experts == ["heuristic"]
    assert cfg.train.batch_size == 48  # untouched keys keep their defaults


@pytest.mark.parametrize(
    "text, overrides, needle",
    [
        ("train: {epoch: 3}\n", [], "unknown key train.epoch"),
        ("", ["robot.colour=red"], "unknown key robot.colour"),
        ("train: {epochs: three}\n", [], "train.epochs: expected int"),
        ("robot: {v_max: -1}\n", [], "robot.v_max: -1.0 is out of range"),
        ("generate: {experts: [magic]}\n", [], "generate.experts: 'magic' is not one of"),
        ("robot: 3\n", [], "robot: expected a mapping"),
        ("[1, 2]\n", [], "expected a mapping of sections"),
        ("", ["train.epochs"], "expected key=value"),
        ("generate: {explore_p: 0.5}\n", [], "generate.explore_p: exploring data labels"),
    ],
)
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


# issue 13: names are data, not paths; no NaN or infinity; agents and sweep checked at load


@pytest.mark.parametrize(
    "text, needle",
    [
        (
            "buildings: {train: [{procedural: {seed: 1}, name: ../../../../x}]}\n",
            "buildings.train[0].name (building name): '../../../../x' is not a valid name",
        ),
        (
            "buildings: {test: [{procedural: {seed: 1}, name: a/b}]}\n",
            "buildings.test[0].name (building name): 'a/b' is not a valid name",
        ),
        (
            "buildings: {train: [{procedural: {seed: 1}, name: .hidden}]}\n",
            "'.hidden' is not a valid",
        ),
        ("buildings: {train: [{procedural: {seed: 1}, name: [1]}]}\n", "[1] is not a valid name"),
        (
            "buildings: {train: [{rosmap: '../maps/..evil.yaml'}]}\n",
            "buildings.train[0] (building name): '..evil' is not a valid name",
        ),
        (
            "buildings: {train: [{procedural: {seed: 1}}], test: [{procedural: {seed: 2}, "
            "name: procedural-1}]}\n",
            "buildings.test[0].name: the building name 'procedural-1' is "
            "already used by buildings.train[0]",
        ),
        (
            "buildings: {train: [{procedural: {seed: 1}, name: a}, "
            "{procedural: {seed: 2}, name: a}]}\n",
            "buildings.train[1].name: the building name 'a' is already used",
        ),
    ],
)
def test_building_names_must_be_safe_and_unique(tmp_path, text, needle):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert needle in str(err.value) and str(path) in str(err.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml"]  # nothing written


def test_safe_building_names_load(tmp_path):
    cfg = load_config(
        write(
            tmp_path,
            "buildings: {train: [{procedural: {seed: 1}, name: a.b_c-1},"
            " {procedural: {seed: 1}, name: 7}]}\n",
        )
    )
    assert [e["name"] for e in cfg.buildings.train] == ["a.b_c-1", 7]


@pytest.mark.parametrize(
    "text, needle",
    [
        (
            '[{"task_id": "../../../../x", "building": "b", "start": [0, 0, 0], "goal": [1, 1]}]',
            "task 0: task_id: '../../../../x' is not a valid name",
        ),
        (
            '[{"task_id": "a", "goal_id": "../g", "building": "b", '
            '"start": [0, 0, 0], "goal": [1, 1]}]',
            "task 0: goal_id: '../g' is not a valid name",
        ),
        (
            '[{"task_id": "a", "building": "b", "start": [0, 0, 0], "goal": [1, 1]},'
            ' {"task_id": "a", "building": "b", "start": [1, 0, 0], "goal": [1, 1]}]',
            "task 1: task_id 'a' is already used by task 0",
        ),
    ],
)
def test_task_file_names_are_checked_at_load(tmp_path, text, needle):
    (tmp_path / "tasks.json").write_text(text)
    path = write(tmp_path, "tasks: {file: tasks.json}\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert needle in str(err.value) and str(tmp_path / "tasks.json") in str(err.value)


@pytest.mark.parametrize(
    "text, needle",
    [
        ("values: {cap: .nan}\n", "values.cap: nan is not a finite number"),
        ("robot: {v_max: .nan}\n", "robot.v_max: nan is not a finite number"),
        ("robot: {w_max: .inf}\n", "robot.w_max: inf is not a finite number"),
        ("values: {v_lo: -.inf}\n", "values.v_lo: -inf is not a finite number"),
        ("evaluate: {agents: []}\n", "evaluate.agents: empty"),
        ("evaluate: {agents: [wayptnav-magic]}\n", "evaluate.agents: 'wayptnav-magic' is not"),
        ("evaluate: {agents: [robot-heuristic]}\n", "evaluate.agents: 'robot-heuristic' is not"),
        ("evaluate: {agents: [expert]}\n", "evaluate.agents: 'expert' is not"),
        ("evaluate: {agents: [3]}\n", "evaluate.agents: 3 is not"),
        ("evaluate: {sweep_hz: [1, 0]}\n", "evaluate.sweep_hz: 0 is not a frequency > 0"),
        ("evaluate: {sweep_hz: [-2]}\n", "evaluate.sweep_hz: -2 is not a frequency > 0"),
        ("evaluate: {sweep_hz: [.nan]}\n", "evaluate.sweep_hz: nan is not a frequency > 0"),
        ("evaluate: {sweep_hz: [fast]}\n", "evaluate.sweep_hz: 'fast' is not a frequency > 0"),
    ],
)
def test_non_finite_values_agents_and_sweep_are_refused(tmp_path, text, needle):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert needle in str(err.value) and str(path) in str(err.value)


def test_every_agent_kind_and_expert_is_accepted(tmp_path):
    agents = [
        f"{k}-{e}"
        for k in ("wayptnav", "e2e", "expert")
        for e in ("reachability", "heuristic", "reachability-nodstb")
    ]
    cfg = load_config(
        write(tmp_path, f"evaluate: {{agents: [{', '.join(agents)}], sweep_hz: [0.67, 1, 6.67]}}\n")
    )
    assert cfg.evaluate.agents == agents and cfg.evaluate.sweep_hz == [0.67, 1, 6.67]
