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
    assert "| WayPtNav-ReachabilityCost | ours | 66.67 | 25.00 ± 5.00 |" in table
    assert "|  | paper | 63.82 | 21.00 ± 8.00 | 0.06 ± 0.01 | 0.94 ± 0.13 |" in table
    assert "|  | paper | 31.66 | 25.56 ± 9.85 | 0.26 ± 0.06 | 9.06 ± 1.94 |" in table
    i = next(k for k, line in enumerate(lines) if line.startswith("| MyNewAgent |"))
    assert lines[i + 1] == "|  | paper | – | – | – | – |"
    assert "over the 2 tasks" in table


def test_difficulty_and_frequency_tables_carry_paper_numbers(doc):
    d = difficulty_table(doc)
    assert "| WayPtNav-ReachabilityCost | ours | 100.0 (n=1) | 100.0 (n=1) | 0.0 (n=1) |" in d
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
    assert "- building: b" in text


def test_report_rejects_missing_picture(doc, tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.png"):
        write_report(doc, tmp_path, [Path(tmp_path / "nope.png")])
