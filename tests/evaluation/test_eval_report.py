"""The comparison table carries the paper's numbers; the report links files that exist."""

import re
from pathlib import Path

import pytest

from pipelines.evaluation import paper
from pipelines.evaluation.metrics import metrics_document
from pipelines.evaluation.report import (
    comparison_table,
    difficulty_table,
    frequency_table,
    paired_table,
    write_report,
)


@pytest.fixture
def doc(episode):
    reach, heur, other = paper.REACHABILITY, paper.E2E_HEURISTICS, "MyNewAgent"
    runs = {
        reach: [episode(1, "success", 20.0), episode(2, "success", 30.0), episode(3, "collision")],
        heur: [episode(1, "success", 24.0), episode(2, "success", 26.0), episode(3, "timeout")],
        other: [episode(1, "success", 10.0), episode(2, "success", 12.0), episode(3, "success")],
    }
    sweep = {0.67: runs, 4.0: runs}
    return metrics_document(runs, {1: 0.1, 2: 0.25, 3: 0.5}, sweep, meta={"building": "b"})


def test_comparison_table_has_ours_and_the_papers(doc):
    table = comparison_table(doc)
    lines = table.splitlines()
    assert lines[0].startswith("| agent | source | success (%) | time (s)")
    # 2 of the 3 tasks given (one collision): percent [Wilson 95%] (successes/tasks)
    assert "| WayPtNav-ReachabilityCost | ours | 66.7 [20.8, 93.9] (2/3) | 25.00 ± 5.00 |" in table
    assert "| MyNewAgent | ours | 100.0 [43.9, 100.0] (3/3) | 11.00 ± 1.00 |" in table
    assert "|  | paper | 63.82 | 21.00 ± 8.00 | 0.06 ± 0.01 | 0.94 ± 0.13 |" in table
    assert "|  | paper | 31.66 | 25.56 ± 9.85 | 0.26 ± 0.06 | 9.06 ± 1.94 |" in table
    i = next(k for k, line in enumerate(lines) if line.startswith("| MyNewAgent |"))
    assert lines[i + 1] == "|  | paper | – | – | – | – |"
    assert (
        "over the 2 tasks that every network agent solved (WayPtNav-ReachabilityCost, "
        "E2E-HeuristicsCost, MyNewAgent;"
    ) in table
    assert "Agents outside that set" not in table


def test_comparison_note_names_the_defining_agents(episode):
    runs = {
        paper.REACHABILITY: [episode(1, "success", 20.0), episode(2, "success", 30.0)],
        "expert-reachability": [episode(1, "success", 9.0), episode(2, "timeout", 80.0)],
    }
    table = comparison_table(metrics_document(runs))
    assert "over the 2 tasks that every network agent solved (WayPtNav-ReachabilityCost;" in table
    assert "| expert-reachability | ours | 50.0 [9.5, 90.5] (1/2) | 9.00 ± 0.00 |" in table
    assert (
        "Agents outside that set average over those of these tasks they solved too: "
        "expert-reachability 1 of 2." in table
    )
    experts = comparison_table(metrics_document({"expert-a": runs["expert-reachability"]}))
    assert (
        "over the 1 tasks that every agent (there is no network agent) solved (expert-a;" in experts
    )


def test_paired_table(doc):
    text = paired_table(doc)
    header = (
        "| baseline | tasks | both | reference only | baseline only | neither | difference "
        "| McNemar p |"
    )
    assert text.startswith("Reference: WayPtNav-ReachabilityCost.")
    assert text.count(header) == 4  # all tasks, then hard, medium, easy
    overall = text.split("All tasks:")[1].split("hard < 0.2 m")[0]
    assert "| E2E-HeuristicsCost | 3 | 2 | 0 | 0 | 1 | +0.0 pp | 1 |" in overall
    assert "| MyNewAgent | 3 | 2 | 0 | 1 | 0 | -33.3 pp | 1 |" in overall
    easy = text.split("easy > 0.3 m")[1]
    assert "| MyNewAgent | 1 | 0 | 0 | 1 | 0 | -100.0 pp | 1 |" in easy


def test_paired_table_p_value_and_missing_reference(episode):
    runs = {
        paper.REACHABILITY: [episode(t, "success" if t < 9 else "collision") for t in range(10)],
        "B": [episode(t, "success" if t == 9 else "timeout") for t in range(10)],
    }
    text = paired_table(metrics_document(runs))
    assert "| B | 10 | 0 | 9 | 1 | 0 | +80.0 pp | 0.0215 |" in text
    assert "hard < 0.2 m" not in text  # no bins without expert distances
    assert paired_table(metrics_document({"B": runs["B"]})).startswith("No paired comparison")


def test_difficulty_and_frequency_tables_carry_paper_numbers(doc):
    d = difficulty_table(doc)
    assert (
        "| WayPtNav-ReachabilityCost | ours | 100.0 [20.7, 100.0] (1/1) "
        "| 100.0 [20.7, 100.0] (1/1) | 0.0 [0.0, 79.3] (0/1) |"
    ) in d
    assert "|  | paper | 52 (n=242) | 70 (n=155) | 86 (n=102) |" in d
    f = frequency_table(doc)
    assert "| agent | source | 0.67 Hz | 4 Hz |" in f
    assert "|  | paper | 48 | 64 |" in f  # reachability at 0.67 and 4 Hz


def test_report_links_existing_pictures(doc, tmp_path):
    figs = tmp_path / "figures"
    figs.mkdir()
    pics = {"difficulty": figs / "difficulty.png", "paths": figs / "paths.png"}
    for p in pics.values():
        p.write_bytes(b"\x89PNG fake")
    out = tmp_path / "report"
    path = write_report(doc, out, pics)
    text = path.read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert links == ["../figures/difficulty.png", "../figures/paths.png"]
    assert all((out / link).is_file() for link in links)
    assert "63.82" in text and "Success against replan frequency" in text
    sections = re.findall(r"^## (.+)$", text, flags=re.M)
    assert sections == [
        "Comparison with the paper (Table 1)",
        "Paired comparison",
        "Outcomes",
        "Success by difficulty",
        "Success against replan frequency",
    ]
    assert "| MyNewAgent | 3 | 2 | 0 | 1 | 0 | -33.3 pp | 1 |" in text
    assert "- building: b" in text


def test_report_rejects_missing_picture(doc, tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.png"):
        write_report(doc, tmp_path, [Path(tmp_path / "nope.png")])


def test_the_dagger_curve_has_a_row_per_round_with_intervals(doc, episode, tmp_path):
    from pipelines.evaluation.metrics import learning_curve
    from pipelines.evaluation.plots import plot_dagger_curve
    from pipelines.evaluation.report import dagger_table

    solved = [episode(1, "success"), episode(2, "collision")]
    all_solved = [episode(1, "success"), episode(2, "success")]
    curve = learning_curve(
        [{"test": solved, "train": solved}, {"test": solved, "train": all_solved}]
    )
    assert [r["round"] for r in curve] == [0, 1]
    assert curve[1]["train"]["n_success"] == 2 and curve[1]["train"]["n_episodes"] == 2
    assert curve[0]["test"]["success_pct"] == 50.0 and curve[0]["test"]["success_ci95_pct"]
    doc = {**doc, "dagger_curve": {"WayPtNav-ReachabilityCost": curve}}
    table = dagger_table(doc)
    assert "| WayPtNav-ReachabilityCost | 1 | 100.0 [" in table and "(2/2)" in table
    assert plot_dagger_curve(doc, tmp_path / "dagger.png").stat().st_size > 0
    assert "## DAgger rounds" in write_report(doc, tmp_path).read_text()
