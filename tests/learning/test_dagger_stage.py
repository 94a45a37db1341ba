"""`reachnav dagger` on the tiny config: a round killed midway resumes to the same shards."""

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipelines.config import load_config
from pipelines.stages.common import fingerprints
from pipelines.stages.plan import make_plan
from pipelines.store import Store

TINY = Path(__file__).parents[1] / "data" / "tiny.yaml"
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
    return [
        sys.executable,
        "-m",
        "reachnav_cli.main",
        "--config",
        str(TINY),
        "--workspace",
        str(workspace),
        "--quiet",
        "--workers",
        "1",
        *sets,
        *args,
    ]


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


def plan_of(tmp_path, *sets):
    cfg = load_config(TINY, ["dagger.rounds=2", *sets])
    return make_plan(cfg, Store(tmp_path), fingerprints(cfg))


def test_each_round_is_keyed_by_the_model_before_it_and_evaluation_drives_the_last(tmp_path):
    plan = plan_of(tmp_path)
    rounds = plan.dagger[("wayptnav", "reachability")]
    assert [r.round for r in rounds] == [1, 2] and ("e2e", "reachability") not in plan.dagger
    assert rounds[0].previous is plan.train[("wayptnav", "reachability")]
    assert rounds[1].previous is rounds[0].model
    assert plan.model("wayptnav", "reachability") is rounds[1].model
    assert plan.model("wayptnav", "reachability", 0) is rounds[0].previous
    more = plan_of(tmp_path, "dagger.rounds=3").dagger[("wayptnav", "reachability")]
    assert [r.model.key for r in more[:2]] == [r.model.key for r in rounds]  # a round more: reused
    beta = plan_of(tmp_path, "dagger.beta=0.3")
    assert beta.train == plan.train and beta.evaluate.key != plan.evaluate.key
    assert beta.dagger[("wayptnav", "reachability")][0].data.key != rounds[0].data.key
    none = plan_of(tmp_path, "dagger.rounds=0")
    assert none.dagger == {} and none.train == plan.train
    assert none.model("wayptnav", "reachability") == plan.train[("wayptnav", "reachability")]
    assert none.evaluate.key != plan.evaluate.key
