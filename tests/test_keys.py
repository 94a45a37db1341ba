"""Every stage's key covers every setting that changes its output, and no other."""

from pathlib import Path

import pytest

from pipelines.config import load_config
from pipelines.stages.common import fingerprints
from pipelines.stages.plan import make_plan
from pipelines.store import Store

TINY = Path(__file__).parent / "data" / "tiny.yaml"
STAGES = ("compute-values", "generate", "train", "evaluate")


def keys(tmp_path, *overrides) -> dict:
    """stage -> the sorted keys of its artifacts for the tiny config with the overrides."""
    cfg = load_config(TINY, list(overrides))
    plan = make_plan(cfg, Store(tmp_path), fingerprints(cfg))
    out = {s: [] for s in STAGES}
    for stage, _, art in plan.rows():
        out[stage].append(art.key)
    return {s: sorted(k) for s, k in out.items()}


# (override, the first stage whose output it changes): that stage and every later one get new keys
FLIPS = [
    ("robot.v_max=0.5", "compute-values"),
    ("robot.radius=0.2", "compute-values"),
    ("robot.disturbance_xy=0.04", "compute-values"),
    ("buildings.resolution=0.1", "compute-values"),
    ("tasks.seed=1", "compute-values"),
    ("tasks.max_geodesic=3.5", "compute-values"),
    ("values.phi_cells=8", "compute-values"),
    ("values.cap=50", "compute-values"),
    ("values.ttc_resample=false", "compute-values"),
    ("generate.alpha=10", "generate"),
    ("generate.replan_s=1.0", "generate"),
    ("generate.horizon_s=5.0", "generate"),
    ("generate.goal_radius=0.4", "generate"),
    ("generate.episode_s=25", "generate"),
    ("generate.seed=3", "generate"),
    ("generate.keep_failures=false", "generate"),
    ("generate.explore_slack=0.5", "generate"),
    ("camera.fov_deg=80", "generate"),
    ("train.epochs=2", "train"),
    ("train.lr=0.001", "train"),
    ("train.seed=1", "train"),
    ("train.split_by=building", "train"),
    ("train.batch_size=16", "train"),
    ("evaluate.replan_hz=2.0", "evaluate"),
    ("evaluate.episode_s=15", "evaluate"),
    ("evaluate.train_tasks=2", "evaluate"),
]


@pytest.mark.parametrize("override, first", FLIPS)
def test_a_setting_changes_the_keys_of_its_stage_and_after_only(tmp_path, override, first):
    base, flipped = keys(tmp_path), keys(tmp_path, override)
    for stage in STAGES:
        if STAGES.index(stage) < STAGES.index(first):
            assert flipped[stage] == base[stage], (override, stage)
        else:
            assert set(flipped[stage]).isdisjoint(base[stage]), (override, stage)


@pytest.mark.parametrize(
    "override", ["generate.alpha=10", "generate.goal_radius=0.4", "generate.horizon_s=5.0"]
)
def test_an_expert_only_evaluation_follows_the_expert_settings(tmp_path, override):
    only = ["evaluate.agents=[expert-reachability]", "train.heads=[]"]
    assert keys(tmp_path, *only)["evaluate"] != keys(tmp_path, *only, override)["evaluate"]


def test_an_expert_only_evaluation_depends_on_no_model(tmp_path):
    only = "evaluate.agents=[expert-reachability]"
    assert keys(tmp_path, only)["evaluate"] == keys(tmp_path, only, "train.epochs=2")["evaluate"]
    cfg = load_config(TINY, [only])
    plan = make_plan(cfg, Store(tmp_path), fingerprints(cfg))
    from pipelines.stages.plan import evaluate_upstream

    assert sorted(evaluate_upstream(cfg, plan)) == ["test-values:dstb"]


def test_exploration_changes_the_data_and_everything_after(tmp_path):
    heads = ["train.heads=[wayptnav]", "evaluate.agents=[wayptnav-reachability]"]
    base, flipped = keys(tmp_path, *heads), keys(tmp_path, *heads, "generate.explore_p=0.3")
    assert flipped["compute-values"] == base["compute-values"]
    for stage in ("generate", "train", "evaluate"):
        assert set(flipped[stage]).isdisjoint(base[stage]), stage


def rows(tmp_path, *overrides) -> dict:
    """(stage, variant) -> key for the tiny config with the overrides."""
    cfg = load_config(TINY, list(overrides))
    return {(s, v): a.key for s, v, a in make_plan(cfg, Store(tmp_path), fingerprints(cfg)).rows()}


ROOM = "{procedural: {seed: 7, width_m: 6, height_m: 5, corridor: false}}"


@pytest.mark.parametrize(
    "override",
    [
        f"buildings.test=[{ROOM}]",
        "tasks.test_per_building=3",
        "evaluate.agents=[wayptnav-reachability, expert-reachability, expert-heuristic]",
    ],
)
def test_held_out_settings_rekey_only_the_held_out_value_maps_and_the_evaluation(
    tmp_path, override
):
    base, changed = rows(tmp_path), rows(tmp_path, override)
    assert set(base) == set(changed)
    moved = {row for row in base if base[row] != changed[row]}
    assert ("evaluate", "") in moved
    assert all(stage == "evaluate" or variant.startswith("test:") for stage, variant in moved)


def test_training_settings_leave_the_held_out_value_maps_alone(tmp_path):
    base = rows(tmp_path)
    for override in ("tasks.train_per_building=5", "tasks.starts_per_goal=2"):
        changed = rows(tmp_path, override)
        assert changed[("compute-values", "test:dstb")] == base[("compute-values", "test:dstb")]
        assert changed[("compute-values", "dstb")] != base[("compute-values", "dstb")]


def test_a_replicate_is_keyed_by_its_seeds_alone(tmp_path):
    one, three = rows(tmp_path), rows(tmp_path, "train.replicates=3")
    assert all(three[row] == key for row, key in one.items() if row[0] != "evaluate")
    seeded = rows(tmp_path, "generate.seed=2", "train.seed=2")
    for stage, variant in one:
        if stage in ("generate", "train"):
            assert three[(stage, f"{variant}-r2")] == seeded[(stage, variant)]
    assert len({k for (s, _), k in three.items() if s == "train"}) == 3 * 4
    assert three[("evaluate", "")] != one[("evaluate", "")]


def test_a_task_file_rekeys_each_split_by_its_own_tasks(tmp_path):
    import json

    def task(building, x):
        return {"building": building, "start": [1.0, 1.0, 0.0], "goal": [x, 2.0]}

    path = tmp_path / "tasks.json"
    path.write_text(json.dumps([task("procedural-1", 2.0), task("procedural-2", 2.0)]))
    base = rows(tmp_path, f"tasks.file={path}")
    path.write_text(json.dumps([task("procedural-1", 2.0), task("procedural-2", 2.5)]))
    moved = rows(tmp_path, f"tasks.file={path}")
    assert moved[("compute-values", "dstb")] == base[("compute-values", "dstb")]
    assert moved[("compute-values", "test:dstb")] != base[("compute-values", "test:dstb")]
    held_out = tmp_path / "held-out.json"
    held_out.write_text(json.dumps([task("procedural-2", 2.0)]))
    alone = rows(tmp_path, f"tasks.file={path}", f"tasks.test_file={held_out}")
    assert alone[("compute-values", "dstb")] == base[("compute-values", "dstb")]
