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

    assert sorted(evaluate_upstream(cfg, plan.values, plan.train)) == ["values:dstb"]


def test_exploration_changes_the_data_and_everything_after(tmp_path):
    heads = ["train.heads=[wayptnav]", "evaluate.agents=[wayptnav-reachability]"]
    base, flipped = keys(tmp_path, *heads), keys(tmp_path, *heads, "generate.explore_p=0.3")
    assert flipped["compute-values"] == base["compute-values"]
    for stage in ("generate", "train", "evaluate"):
        assert set(flipped[stage]).isdisjoint(base[stage]), stage
