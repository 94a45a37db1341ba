"""`reachnav dagger` on the tiny config: a round killed midway resumes to the same shards."""

import json
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from pipelines.config import load_config
from pipelines.stages.common import fingerprints
from pipelines.stages.plan import evaluate_upstream, final_models, make_plan
from pipelines.store import Store
from tests.test_pipeline import cli as tiny_cli

TINY = Path(__file__).parents[1] / "data" / "tiny.yaml"
OTHER_TEST = "{procedural: {seed: 3, width_m: 6, height_m: 5, corridor: false, min_room_m: 2.5}}"
SETS = (
    "generate.experts=[reachability]",
    "train.heads=[wayptnav]",
    "evaluate.agents=[wayptnav-reachability]",
    "evaluate.sweep_hz=[]",
    "dagger.rounds=1",
    "dagger.epochs=1",
    "dagger.beta=0.5",
    "generate.episode_s=10",  # short episodes and 1 Hz replans keep the round to seconds
    "evaluate.replan_hz=1.0",
)


def cli(workspace, *args) -> list[str]:
    """The CLI on the tiny config with one DAgger round."""
    sets = [a for s in SETS for a in ("--set", s)]
    return tiny_cli(workspace, "--workers", "1", *sets, *args)


def reachnav(workspace, *args) -> str:
    proc = subprocess.run(cli(workspace, *args), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{args} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


def data_artifact(workspace: Path) -> Path:
    """The round's relabelled-data artifact (the dagger artifact whose manifest says 'round')."""
    for manifest in (workspace / "dagger").glob("*/manifest.json"):
        if "policy" in json.loads(manifest.read_text()):
            return manifest.parent
    raise AssertionError("no relabelled data")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A workspace with the value maps, the dataset and the round-0 model."""
    ws = tmp_path_factory.mktemp("dagger")
    for stage in ("compute-values", "generate", "train"):
        reachnav(ws, stage)
    return ws


def test_a_killed_round_resumes_to_the_same_shards(trained, tmp_path):
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    shutil.copytree(trained, whole)
    shutil.copytree(trained, killed)
    out = reachnav(whole, "dagger")
    assert "labelled states" in out and "warm start from" in out
    reference = data_artifact(whole)
    proc = subprocess.Popen(cli(killed, "dagger"), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    units = killed / "dagger" / reference.name / "units"
    deadline = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < deadline:
        if units.is_dir() and any(not p.name.endswith(".partial") for p in units.iterdir()):
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the round finished before it could be killed"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(60) != 0
    assert not (units.parent / "manifest.json").exists()
    reachnav(killed, "dagger")
    a = json.loads((reference / "manifest.json").read_text())
    b = json.loads((units.parent / "manifest.json").read_text())
    assert a["units"] == b["units"] and a["shards"] == b["shards"] and a["samples"] > 0
    assert a["prediction_error"] == b["prediction_error"]
    assert sum(a["unlabelled"].values()) + a["samples"] == sum(
        e["replans"] for e in a["episode_records"]
    )
    status = reachnav(killed, "status")
    assert status.count("dagger") == 2 and "missing" not in status.split("evaluate")[0]


def test_two_workers_relabel_every_model_then_retrain_them_side_by_side(trained, tmp_path):
    ws = tmp_path / "ws"
    shutil.copytree(trained, ws)
    two = ("--set", "train.replicates=2", "--workers", "2")
    for stage in ("generate", "train"):  # replicate 1's data and model
        reachnav(ws, *two, stage)
    lines = [ln for ln in reachnav(ws, *two, "dagger").splitlines() if "dagger [" in ln]
    kinds = ["data" if "labelled states" in ln else "model" for ln in lines]
    assert kinds == ["data", "data", "model", "model"]  # round by round: relabels, retrains
    assert all("warm start from" in ln for ln in lines[2:])
    again = reachnav(ws, *two, "dagger")
    assert again.count("done already") == 4


def test_a_round_labelling_every_other_replan_counts_the_replans_it_skipped(trained, tmp_path):
    ws = tmp_path / "ws"
    shutil.copytree(trained, ws)
    out = reachnav(ws, "--set", "dagger.label_every=2", "dagger")
    m = json.loads((data_artifact(ws) / "manifest.json").read_text())
    replans = [e["replans"] for e in m["episode_records"]]
    assert m["skipped"] == sum(n // 2 for n in replans) > 0 and f"{m['skipped']} skipped" in out
    assert m["samples"] + sum(m["unlabelled"].values()) + m["skipped"] == sum(replans)


def plan_of(tmp_path, *sets):
    cfg = load_config(TINY, ["dagger.rounds=2", *sets])
    return make_plan(cfg, Store(tmp_path), fingerprints(cfg))


def test_each_round_is_keyed_by_the_model_before_it_and_evaluation_drives_the_last(tmp_path):
    plan = plan_of(tmp_path)
    rounds = plan.dagger[("wayptnav", "reachability", 0)]
    assert [r.round for r in rounds] == [1, 2] and ("e2e", "reachability", 0) not in plan.dagger
    assert rounds[0].previous is plan.train[("wayptnav", "reachability", 0)]
    assert rounds[1].previous is rounds[0].model
    assert plan.model("wayptnav", "reachability") is rounds[1].model
    assert plan.model("wayptnav", "reachability", 0, 0) is rounds[0].previous
    assert final_models(plan.train, plan.dagger)[("wayptnav", "reachability", 0)] is rounds[1].model
    more = plan_of(tmp_path, "dagger.rounds=3").dagger[("wayptnav", "reachability", 0)]
    assert [r.model.key for r in more[:2]] == [r.model.key for r in rounds]  # a round more: reused
    beta = plan_of(tmp_path, "dagger.beta=0.3")
    assert beta.train == plan.train and beta.evaluate.key != plan.evaluate.key
    assert beta.dagger[("wayptnav", "reachability", 0)][0].data.key != rounds[0].data.key
    every = plan_of(tmp_path, "dagger.label_every=1").dagger[("wayptnav", "reachability", 0)]
    assert [r.data.key for r in every] == [r.data.key for r in rounds]  # the default's keys
    other = plan_of(tmp_path, "dagger.label_every=2").dagger[("wayptnav", "reachability", 0)]
    assert other[0].data.key != rounds[0].data.key and other[0].previous == rounds[0].previous
    none = plan_of(tmp_path, "dagger.rounds=0")
    assert none.dagger == {} and none.train == plan.train
    assert none.model("wayptnav", "reachability") == plan.train[("wayptnav", "reachability", 0)]
    assert none.evaluate.key != plan.evaluate.key
    assert not [k for k in evaluate_upstream(load_config(TINY), none) if "@r" in k]


def test_each_replicate_gets_its_own_rounds_on_the_training_value_maps(tmp_path):
    plan = plan_of(tmp_path, "train.replicates=2")
    cfg = load_config(TINY, ["dagger.rounds=2", "train.replicates=2"])
    keys = set()
    for r in (0, 1):
        rounds = plan.dagger[("wayptnav", "reachability", r)]
        assert rounds[0].previous is plan.train[("wayptnav", "reachability", r)]
        assert rounds[1].previous is rounds[0].model
        keys |= {rounds[0].data.key, rounds[1].model.key}
        assert plan.model("wayptnav", "reachability", r) is rounds[-1].model
    assert len(keys) == 4  # no replicate shares a round's data or model with another
    # the rounds read the training value maps only: another held-out building keys none anew
    other = plan_of(tmp_path, "train.replicates=2", f"buildings.test=[{OTHER_TEST}]")
    assert other.test_values != plan.test_values and other.dagger == plan.dagger
    upstream = evaluate_upstream(cfg, plan)
    for r, name in ((0, "wayptnav-reachability"), (1, "wayptnav-reachability-r1")):
        rounds = plan.dagger[("wayptnav", "reachability", r)]
        assert upstream[f"model:{name}"] is rounds[-1].model
        assert upstream[f"model:{name}@r0"] is rounds[0].previous
        assert upstream[f"model:{name}@r1"] is rounds[1].previous
    names = [variant for stage, variant, _ in plan.rows() if stage == "dagger"]
    assert "wayptnav-reachability-r1 round 2 model" in names
    assert len(names) == 2 * 2 * 2 * 2  # (data, model) x rounds x replicates x experts
    assert plan_of(tmp_path).dagger[("wayptnav", "reachability", 0)][1].model.key in keys


def test_evaluation_drives_every_replicates_rounds_under_its_own_label(tmp_path):
    from pipelines.stages.evaluate import _driver_name, _round_drivers, _round_model, driver_label

    sets = ["dagger.rounds=2", "train.replicates=2", "evaluate.agents=[wayptnav-reachability]"]
    cfg = load_config(TINY, sets)
    plan = make_plan(cfg, Store(tmp_path), fingerprints(cfg))
    drivers = _round_drivers(cfg, plan)
    assert drivers == [(f"wayptnav-reachability@r{k}", r) for r in (0, 1) for k in (0, 1)]
    for agent, r in drivers:
        k = int(agent.rpartition("@r")[2])
        assert (
            _round_model(plan, agent, r) is plan.dagger[("wayptnav", "reachability", r)][k].previous
        )
    assert _round_model(plan, "wayptnav-reachability", 1) is plan.model(
        "wayptnav", "reachability", 1
    )
    assert _driver_name("wayptnav-reachability@r0", 1) == "wayptnav-reachability-r1@r0"
    assert driver_label(cfg, "wayptnav-reachability", 1) == "WayPtNav-ReachabilityCost-r1"


def test_a_round_can_drive_a_sample_of_the_tasks_and_the_curve_skip_the_held_out_ones(
    trained, tmp_path
):
    ws = tmp_path / "ws"
    shutil.copytree(trained, ws)
    sets = ("--set", "dagger.tasks=2", "--set", "evaluate.curve_held_out=false")
    reachnav(ws, "dagger", *sets)
    manifest = json.loads((data_artifact(ws) / "manifest.json").read_text())
    assert manifest["episodes"] == 2
    reachnav(ws, "evaluate", *sets, "--set", "evaluate.train_tasks=2")
    (metrics,) = ws.glob("evaluate/*/metrics.json")
    (curve,) = json.loads(metrics.read_text())["dagger_curve"].values()
    assert [sorted(r) for r in curve] == [["round", "train"], ["round", "test", "train"]]
    assert curve[0]["train"]["n_episodes"] == 2
