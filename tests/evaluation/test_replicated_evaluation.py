"""Replicated arms in an evaluation: every replicate driven, and the arms' estimates reported."""

from pathlib import Path

from pipelines.config import load_config
from pipelines.evaluation.metrics import metrics_document
from pipelines.evaluation.report import write_report
from pipelines.stages.evaluate import _add_replicates, driver_label, drivers

from .conftest import make_episode

TINY = Path(__file__).parents[1] / "data" / "tiny.yaml"
AGENTS = "evaluate.agents=[wayptnav-reachability, wayptnav-heuristic, expert-reachability]"


def test_each_network_agent_is_driven_once_per_replicate(tmp_path):
    cfg = load_config(TINY, ["train.replicates=3", AGENTS])
    assert drivers(cfg) == [
        *[("wayptnav-reachability", r) for r in range(3)],
        *[("wayptnav-heuristic", r) for r in range(3)],
        ("expert-reachability", 0),
    ]
    labels = {driver_label(cfg, a, r) for a, r in drivers(cfg)}
    assert "WayPtNav-ReachabilityCost-r2" in labels and "expert-reachability" in labels
    one = load_config(TINY, [AGENTS])
    assert driver_label(one, "wayptnav-reachability", 0) == "WayPtNav-ReachabilityCost"


def test_replicated_arms_get_their_estimates_in_the_metrics_and_the_report(tmp_path):
    cfg = load_config(TINY, ["train.replicates=3", AGENTS])
    tasks = [f"t{i:02d}" for i in range(20)]
    solved = {"WayPtNav-ReachabilityCost": 20, "WayPtNav-HeuristicsCost": 10}
    table = {"expert-reachability": [make_episode(t) for t in tasks]}
    for agent, r in drivers(cfg):
        label = driver_label(cfg, agent, r)
        if label in table:
            continue
        n = solved[label.rsplit("-", 1)[0]] - (r == 1)  # replicate 1 misses one more task
        table[label] = [
            make_episode(t, "success" if i < n else "collision") for i, t in enumerate(tasks)
        ]
    doc = metrics_document(table, {t: 0.5 for t in tasks})
    _add_replicates(cfg, doc, table)
    arms = doc["replicates"]["arms"]
    assert set(arms) == {"WayPtNav-ReachabilityCost", "WayPtNav-HeuristicsCost"}
    assert [r["successes"] for r in arms["WayPtNav-HeuristicsCost"]["per_replicate"].values()] == [
        10,
        9,
        10,
    ]
    assert abs(arms["WayPtNav-ReachabilityCost"]["success_pct"] - 100 * 59 / 60) < 1e-9
    effect = doc["replicates"]["comparisons"]["against"]["WayPtNav-HeuristicsCost"]
    assert abs(effect["difference_pct"] - 50.0) < 1e-9
    lo, hi = effect["interval_pct"]
    assert lo < 50.0 < hi and effect["p_value"] < 0.05
    report = write_report(doc, tmp_path).read_text()
    assert "## Replicated arms" in report and "WayPtNav-HeuristicsCost" in report


def test_a_single_replicate_has_no_replicate_section():
    cfg = load_config(TINY, [AGENTS])
    table = {driver_label(cfg, a, r): [make_episode("t0")] for a, r in drivers(cfg)}
    doc = metrics_document(table, {"t0": 0.5})
    _add_replicates(cfg, doc, table)
    assert "replicates" not in doc
