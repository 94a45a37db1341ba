"""The calibrated disturbance: keys, the measured bound, the arm end to end on the tiny config."""

import dataclasses
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pipelines.config import ConfigError, load_config
from pipelines.errors import ReachnavError
from pipelines.stages.calibrate import calibrated_config
from pipelines.stages.common import fingerprints
from pipelines.stages.plan import CALIBRATED, make_plan
from pipelines.store import Store
from tests.test_pipeline import cli as tiny_cli

TINY = Path(__file__).parent / "data" / "tiny.yaml"
SETS = (
    "generate.experts=[reachability,reachability-calibrated]",
    "train.heads=[wayptnav]",
    "evaluate.agents=[wayptnav-reachability,wayptnav-reachability-calibrated]",
    "evaluate.sweep_hz=[]",
    "evaluate.replan_hz=1.0",
    "generate.episode_s=10",  # short episodes and 1 Hz replans keep the passes to seconds
    "calibrate.tasks=2",
    "calibrate.quantile=0.1",  # the tiny networks are poor: a low quantile keeps goals reachable
)


def plan_of(tmp_path, *more):
    cfg = load_config(TINY, [*SETS, *more])
    return cfg, make_plan(cfg, Store(tmp_path), fingerprints(cfg))


def test_the_calibrated_maps_hang_on_the_measurement_of_the_arms_models(tmp_path):
    cfg, plan = plan_of(tmp_path)
    assert sorted(plan.calibration) == [0]
    _, retrained = plan_of(tmp_path, "train.epochs=2")
    assert retrained.values["dstb"].key == plan.values["dstb"].key
    assert retrained.calibration[0].key != plan.calibration[0].key
    assert retrained.values[CALIBRATED].key != plan.values[CALIBRATED].key


def test_the_quantile_rekeys_the_calibrated_arm_only(tmp_path):
    _, plan = plan_of(tmp_path)
    _, other = plan_of(tmp_path, "calibrate.quantile=0.5")
    assert other.calibration[0].key == plan.calibration[0].key  # one measurement, any quantile
    assert other.values[CALIBRATED].key != plan.values[CALIBRATED].key
    for expert in ("reachability", "reachability-calibrated"):
        same = other.generate[(expert, 0)].key == plan.generate[(expert, 0)].key
        assert same == (expert == "reachability")
    assert other.evaluate.key != plan.evaluate.key


def test_a_calibrated_arm_leaves_the_other_arms_keys_alone(tmp_path):
    cfg = load_config(TINY, [s for s in SETS if "calibrated" not in s])
    plain = make_plan(cfg, Store(tmp_path), fingerprints(cfg))
    _, plan = plan_of(tmp_path)
    assert plan.generate[("reachability", 0)].key == plain.generate[("reachability", 0)].key
    key = ("wayptnav", "reachability", 0)
    assert plan.train[key].key == plain.train[key].key
    assert not plain.calibration


def test_the_arm_must_be_a_network_of_an_expert_with_its_own_bound(tmp_path):
    with pytest.raises(ConfigError, match="calibrate.arm"):
        load_config(TINY, [*SETS, "calibrate.arm=wayptnav-reachability-calibrated"])
    with pytest.raises(ConfigError, match="calibrate.arm"):
        load_config(TINY, [*SETS, "calibrate.arm=expert-reachability"])


@pytest.fixture(scope="module")
def calibrated_run(tmp_path_factory):
    """The tiny pipeline with a calibrated arm, run as a user runs it."""
    ws = tmp_path_factory.mktemp("calibrated")
    sets = [a for s in SETS for a in ("--set", s)]
    cmd = tiny_cli(ws, "--workers", "1", *sets, "run")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return ws, proc.stdout


def test_run_measures_the_bound_before_the_calibrated_expert_generates(calibrated_run):
    ws, out = calibrated_run
    lines = out.splitlines()
    waits = [i for i, line in enumerate(lines) if "waits for `reachnav calibrate`" in line]
    measured = next(i for i, line in enumerate(lines) if line.startswith("calibrate: the 0.1"))
    made = [i for i, line in enumerate(lines) if line.startswith("generate [reachability-calib")]
    assert waits and max(waits) < measured < max(made)
    assert "wall time:" in lines[-1] and "calibrate" in lines[-1]


def test_the_bound_is_the_quantile_of_the_pooled_gaps(calibrated_run):
    ws, _ = calibrated_run
    cfg, plan = plan_of(ws)
    gaps = np.concatenate(
        [np.load(p) for p in sorted((plan.calibration[0].path / "units").glob("*/gaps.npy"))]
    )
    assert len(gaps) > 0
    robot = plan.values[CALIBRATED].manifest()["config"]["robot"]
    assert robot["disturbance_xy"] == pytest.approx(np.quantile(np.hypot(*gaps[:, :2].T), 0.1))
    assert robot["disturbance_phi"] == pytest.approx(np.quantile(np.abs(gaps[:, 2]), 0.1))
    data = plan.generate[("reachability-calibrated", 0)].manifest()
    assert data["upstream"]["values"] == plan.values[CALIBRATED].key


def test_the_evaluation_puts_each_arm_beside_its_bound(calibrated_run):
    ws, _ = calibrated_run
    _, plan = plan_of(ws)
    doc = json.loads((plan.evaluate.path / "metrics.json").read_text())
    cal = doc["calibration"]
    assert sorted(r["bound"] for r in cal["curve"]) == ["calibrated", "paper"]
    by = {r["bound"]: r for r in cal["curve"]}
    assert by["paper"]["xy_m_s"] == 0.05 and by["paper"]["phi_rad_s"] == 0.15
    assert by["calibrated"]["phi_rad_s"] == cal["bounds"]["calibrated"]["phi"]
    assert cal["prediction_error"]["steps"] > 0
    report = (plan.evaluate.path / "report.md").read_text()
    assert "## Success against the disturbance bound" in report
    assert (plan.evaluate.path / "pictures" / "disturbance.png").is_file()
    sets = [a for s in SETS for a in ("--set", s)]
    printed = subprocess.run(tiny_cli(ws, *sets, "report"), capture_output=True, text=True)
    assert "success against the disturbance bound" in printed.stdout, printed.stderr


def test_a_bound_that_overpowers_the_controls_is_refused(calibrated_run):
    ws, _ = calibrated_run
    cfg, plan = plan_of(ws)
    weak = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, w_max=1e-6))
    with pytest.raises(ReachnavError, match="overpower every control"):
        calibrated_config(weak, plan)
