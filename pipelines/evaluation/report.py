"""Markdown report from a metrics document: tables beside the paper's numbers, and the figures."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from pipelines.evaluation import paper
from pipelines.evaluation.metrics import BINS, OUTCOMES, check_document

DASH = "–"


def _num(x, digits: int) -> str:
    """A number with fixed decimals, or a dash."""
    return DASH if x is None else f"{x:.{digits}f}"


def _pm(stat: Mapping | Sequence | None, digits: int) -> str:
    """'mean ± std' from {'mean', 'std'} or a (mean, std) pair, or a dash."""
    if stat is None:
        return DASH
    mean, std = (stat["mean"], stat["std"]) if isinstance(stat, Mapping) else stat
    return DASH if mean is None else f"{mean:.{digits}f} ± {std:.{digits}f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def comparison_table(doc: Mapping) -> str:
    """Table 1 layout (agent | success | time | acceleration | jerk), a 'paper' row under each."""
    check_document(doc)
    agg = doc["aggregate"]
    rows = []
    for agent in doc["agents"]:
        r = agg["agents"][agent]
        rows.append([agent, "ours", _num(r["success_pct"], 2), _pm(r["time_s"], 2),
                     _pm(r["acceleration"], 3), _pm(r["jerk"], 2)])
        p = paper.TABLE1.get(agent)
        rows.append(["", "paper"] + ([DASH] * 4 if p is None else [
            _num(p["success_pct"], 2), _pm(p["time_s"], 2), _pm(p["acceleration"], 2),
            _pm(p["jerk"], 2)]))
    header = ["agent", "source", "success (%)", "time (s)", "acceleration (m/s^2)",
              "jerk (m/s^3)"]
    note = (f"Time, acceleration and jerk: mean ± std over the {agg['common_success_tasks']} "
            f"tasks that every agent above solved (paper: {paper.TABLE1_TASKS} tasks at "
            f"{paper.TABLE1_REPLAN_HZ:g} Hz, same rule). Acceleration and jerk are the mean "
            f"absolute first and second differences of the linear speed ({doc['speed_signal']}) "
            f"over dt and dt^2, dt = {doc['dt']} s.")
    return _table(header, rows) + "\n\n" + note


def outcome_table(doc: Mapping) -> str:
    """Episodes and outcome percentages per agent."""
    check_document(doc)
    rows = [[a, str(r["n_episodes"])] + [_num(r[f"{o}_pct"], 1) for o in OUTCOMES]
            for a, r in doc["aggregate"]["agents"].items()]
    return _table(["agent", "episodes"] + [f"{o} (%)" for o in OUTCOMES], rows)


def difficulty_table(doc: Mapping) -> str:
    """Success % per difficulty bin, ours (tasks) and the paper's."""
    check_document(doc)
    rows = []
    for agent in doc["agents"]:
        bins = doc["aggregate"]["agents"][agent]["by_difficulty"]
        rows.append([agent, "ours"] + [f"{_num(bins[b]['success_pct'], 1)} (n={bins[b]['n']})"
                                       for b in BINS])
        p = paper.DIFFICULTY_SUCCESS_PCT.get(agent)
        rows.append(["", "paper"] + [DASH if p is None else
                                     f"{p[b]:.0f} (n={paper.DIFFICULTY_TASKS[b]})" for b in BINS])
    header = ["agent", "source", "hard < 0.2 m", "medium 0.2-0.3 m", "easy > 0.3 m"]
    return _table(header, rows)


def _paper_at(agent: str, hz: float) -> str:
    """The paper's success % for agent at a frequency within 0.01 Hz, or a dash."""
    for f, v in zip(paper.REPLAN_FREQUENCIES_HZ, paper.REPLAN_SUCCESS_PCT.get(agent, ())):
        if abs(f - hz) < 0.01:
            return f"{v:.0f}"
    return DASH


def frequency_table(doc: Mapping) -> str:
    """Success % per replan frequency, ours and the paper's; empty string without a sweep."""
    check_document(doc)
    sweep = doc.get("sweep")
    if not sweep:
        return ""
    freqs = sweep["frequencies_hz"]
    rows = []
    for agent, r in sweep["agents"].items():
        rows.append([agent, "ours"] + [_num(v, 1) for v in r["success_pct"]])
        rows.append(["", "paper"] + [_paper_at(agent, f) for f in freqs])
    return _table(["agent", "source"] + [f"{f:g} Hz" for f in freqs], rows)


def _pictures(pictures: Mapping[str, os.PathLike] | Sequence[os.PathLike]) -> dict[str, Path]:
    """Caption -> existing picture path (a sequence is captioned by file stem)."""
    items = pictures.items() if isinstance(pictures, Mapping) else (
        (Path(p).stem, p) for p in pictures)
    out = {}
    for caption, p in items:
        if not Path(p).is_file():
            raise FileNotFoundError(f"report picture '{caption}': no file at {p}")
        out[caption] = Path(p)
    return out


def write_report(doc: Mapping, out_dir, pictures=()) -> Path:
    """Write out_dir/report.md: meta, tables and pictures (relative links); return its path."""
    check_document(doc)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    parts = ["# reachnav evaluation", ""]
    parts += [f"- {k}: {v}" for k, v in doc.get("meta", {}).items()]
    parts += ["", "## Comparison with the paper (Table 1)", "", comparison_table(doc),
              "", "## Outcomes", "", outcome_table(doc),
              "", "## Success by difficulty", "",
              "Bins by the expert trajectory's minimum obstacle distance.", "",
              difficulty_table(doc)]
    if doc.get("sweep"):
        parts += ["", "## Success against replan frequency", "", frequency_table(doc)]
    for caption, p in _pictures(pictures).items():
        link = Path(os.path.relpath(p.resolve(), out_dir.resolve())).as_posix()
        parts += ["", f"### {caption}", "", f"![{caption}]({link})"]
    path = out_dir / "report.md"
    path.write_text("\n".join(parts) + "\n")
    return path
