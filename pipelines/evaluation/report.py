"""Markdown report from a metrics document: tables beside the paper's numbers, and the figures."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from pipelines.evaluation import paper
from pipelines.evaluation.calibration import calibration_table
from pipelines.evaluation.metrics import BINS, EXPERT_PREFIX, OUTCOMES, check_document
from pipelines.evaluation.replicates import replicate_report

DASH = "–"
BIN_LABELS = {"hard": "hard < 0.2 m", "medium": "medium 0.2-0.3 m", "easy": "easy > 0.3 m"}


def _num(x, digits: int) -> str:
    """A number with fixed decimals, or a dash."""
    return DASH if x is None else f"{x:.{digits}f}"


def _pm(stat: Mapping | Sequence | None, digits: int) -> str:
    """'mean ± std' from {'mean', 'std'} or a (mean, std) pair, or a dash."""
    if stat is None:
        return DASH
    mean, std = (stat["mean"], stat["std"]) if isinstance(stat, Mapping) else stat
    return DASH if mean is None else f"{mean:.{digits}f} ± {std:.{digits}f}"


def _success(pct: float | None, successes: int, n: int, ci: Sequence | None) -> str:
    """'45.0 [35.6, 54.8] (45/100)': percent, Wilson 95% interval, successes/tasks."""
    if not n:
        return f"{DASH} (0/0)"
    return f"{pct:.1f} [{ci[0]:.1f}, {ci[1]:.1f}] ({successes}/{n})"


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
        rows.append(
            [
                agent,
                "ours",
                _success(r["success_pct"], r["n_success"], r["n_episodes"], r["success_ci95_pct"]),
                _pm(r["time_s"], 2),
                _pm(r["acceleration"], 3),
                _pm(r["jerk"], 2),
            ]
        )
        p = paper.TABLE1.get(agent)
        rows.append(
            ["", "paper"]
            + (
                [DASH] * 4
                if p is None
                else [
                    _num(p["success_pct"], 2),
                    _pm(p["time_s"], 2),
                    _pm(p["acceleration"], 2),
                    _pm(p["jerk"], 2),
                ]
            )
        )
    header = ["agent", "source", "success (%)", "time (s)", "acceleration (m/s^2)", "jerk (m/s^3)"]
    note = (
        "Success (ours): percent of every task the agent was given (collisions and timeouts "
        "count as failures) [Wilson 95% interval] (successes/tasks). "
        + _smoothness_note(doc)
        + f" Acceleration and jerk are the mean absolute first and second differences of the "
        f"linear speed ({doc['speed_signal']}) over dt and dt^2, dt = {doc['dt']} s."
    )
    return _table(header, rows) + "\n\n" + note


def _smoothness_note(doc: Mapping) -> str:
    """Over how many tasks, defined by which agents, the time/acceleration/jerk means were taken."""
    agg = doc["aggregate"]
    n, defining = agg["common_success_tasks"], agg["common_success_agents"]
    networks = all(not a.startswith(EXPERT_PREFIX) for a in defining)
    who = "network agent" if networks else "agent (there is no network agent)"
    text = (
        f"Time, acceleration and jerk: mean ± std over the {n} tasks that every {who} solved "
        f"({', '.join(defining)}; paper: {paper.TABLE1_TASKS} tasks at "
        f"{paper.TABLE1_REPLAN_HZ:g} Hz, every method)."
    )
    others = [
        f"{a} {agg['agents'][a]['time_s']['n']} of {n}" for a in doc["agents"] if a not in defining
    ]
    if others:
        text += (
            " Agents outside that set average over those of these tasks they solved too: "
            + ", ".join(others)
            + "."
        )
    return text


def outcome_table(doc: Mapping) -> str:
    """Episodes and outcome percentages per agent."""
    check_document(doc)
    rows = [
        [a, str(r["n_episodes"])] + [_num(r[f"{o}_pct"], 1) for o in OUTCOMES]
        for a, r in doc["aggregate"]["agents"].items()
    ]
    return _table(["agent", "episodes"] + [f"{o} (%)" for o in OUTCOMES], rows)


def training_table(doc: Mapping) -> str:
    """Success [interval] (successes/tasks) and outcome percentages per agent."""
    rows = [
        [
            a,
            _success(r["success_pct"], r["n_success"], r["n_episodes"], r["success_ci95_pct"]),
            _num(r["collision_pct"], 1),
            _num(r["timeout_pct"], 1),
        ]
        for a, r in doc["aggregate"]["agents"].items()
    ]
    return _table(["agent", "success (%)", "collision (%)", "timeout (%)"], rows)


def dagger_table(doc: Mapping) -> str:
    """Success [interval] (successes/tasks) on training and held-out tasks by DAgger round."""
    rows = []
    for agent, rounds in doc["dagger_curve"].items():
        for r in rounds:
            cells = [
                _success(x["success_pct"], x["n_success"], x["n_episodes"], x["success_ci95_pct"])
                if x
                else "-"
                for x in (r.get("train"), r.get("test"))
            ]
            rows.append([agent, str(r["round"]), *cells])
    return _table(["agent", "round", "training tasks (%)", "held-out tasks (%)"], rows)


def difficulty_table(doc: Mapping) -> str:
    """Success % per difficulty bin, ours (tasks) and the paper's."""
    check_document(doc)
    rows = []
    for agent in doc["agents"]:
        bins = doc["aggregate"]["agents"][agent]["by_difficulty"]
        rows.append(
            [agent, "ours"]
            + [
                _success(
                    bins[b]["success_pct"], bins[b]["n_success"], bins[b]["n"], bins[b]["ci95_pct"]
                )
                for b in BINS
            ]
        )
        p = paper.DIFFICULTY_SUCCESS_PCT.get(agent)
        rows.append(
            ["", "paper"]
            + [DASH if p is None else f"{p[b]:.0f} (n={paper.DIFFICULTY_TASKS[b]})" for b in BINS]
        )
    header = ["agent", "source"] + [BIN_LABELS[b] for b in BINS]
    return _table(header, rows)


def _paired_rows(against: Mapping[str, Mapping], bin_name: str | None) -> list[list[str]]:
    """One row per baseline: overall (bin_name None) or in one difficulty bin."""
    rows = []
    for agent, r in against.items():
        c = r if bin_name is None else r["by_difficulty"][bin_name]
        diff = DASH if c["difference_pct"] is None else f"{c['difference_pct']:+.1f} pp"
        rows.append(
            [agent]
            + [str(c[k]) for k in ("n_tasks", "both", "reference_only", "other_only", "neither")]
            + [diff, f"{c['p_value']:.3g}"]
        )
    return rows


def paired_table(doc: Mapping) -> str:
    """The reference agent against each baseline on shared tasks, overall and per difficulty bin."""
    check_document(doc)
    pairs = doc["aggregate"].get("paired")
    if not pairs:
        return "No paired comparison: the reference agent was not evaluated."
    against = pairs["against"]
    if not against:
        return f"No paired comparison: {pairs['reference']} is the only agent."
    header = [
        "baseline",
        "tasks",
        "both",
        "reference only",
        "baseline only",
        "neither",
        "difference",
        "McNemar p",
    ]
    parts = [
        f"Reference: {pairs['reference']}. On the tasks both agents ran: solved by both, by "
        "the reference only, by the baseline only, by neither; difference: the reference's "
        "success rate minus the baseline's on those tasks (percentage points); McNemar p: "
        "exact two-sided test on the tasks only one of the two solved.",
        "",
        "All tasks:",
        "",
        _table(header, _paired_rows(against, None)),
    ]
    for b in BINS:
        if any(r["by_difficulty"][b]["n_tasks"] for r in against.values()):
            parts += [
                "",
                f"{BIN_LABELS[b]} (expert's minimum obstacle distance):",
                "",
                _table(header, _paired_rows(against, b)),
            ]
    return "\n".join(parts)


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
    items = (
        pictures.items() if isinstance(pictures, Mapping) else ((Path(p).stem, p) for p in pictures)
    )
    out = {}
    for caption, p in items:
        if not Path(p).is_file():
            raise FileNotFoundError(f"report picture '{caption}': no file at {p}")
        out[caption] = Path(p)
    return out


def summary(doc: Mapping) -> str:
    """The report's tables, without pictures, for a terminal (`reachnav report`)."""
    check_document(doc)
    meta = doc.get("meta", {})
    parts = [
        f"{meta.get('tasks', '?')} held-out tasks at {meta.get('replan_hz', '?')} Hz",
        "",
        comparison_table(doc),
        "",
        paired_table(doc),
        "",
        difficulty_table(doc),
    ]
    if doc.get("replicates"):
        parts += ["", replicate_report(doc["replicates"])]
    if doc.get("calibration"):
        parts += ["", "success against the disturbance bound:", calibration_table(doc)]
    if doc.get("training_tasks"):
        parts += [
            "",
            f"on {doc['training_tasks']['meta']['tasks']} training tasks:",
            training_table(doc["training_tasks"]),
        ]
    return "\n".join(parts)


def write_report(doc: Mapping, out_dir, pictures=()) -> Path:
    """Write out_dir/report.md: meta, tables and pictures (relative links); return its path."""
    check_document(doc)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    parts = ["# reachnav evaluation", ""]
    parts += [f"- {k}: {v}" for k, v in doc.get("meta", {}).items()]
    parts += [
        "",
        "## Comparison with the paper (Table 1)",
        "",
        comparison_table(doc),
        "",
        "## Paired comparison",
        "",
        paired_table(doc),
        "",
        "## Outcomes",
        "",
        outcome_table(doc),
        "",
        "## Success by difficulty",
        "",
        "Bins by the expert trajectory's minimum obstacle distance. Ours: success % "
        "[Wilson 95% interval] (successes/tasks in the bin).",
        "",
        difficulty_table(doc),
    ]
    if doc.get("replicates"):
        parts += ["", "## Replicated arms", "", replicate_report(doc["replicates"])]
    if doc.get("calibration"):
        parts += [
            "",
            "## Success against the disturbance bound",
            "",
            "Each arm's networks were trained on data of an expert whose value maps assume that "
            "bound: none (NoDstb), the paper's, or the one measured from the networks' own errors "
            "(`reachnav calibrate`).",
            "",
            calibration_table(doc),
        ]
    if doc.get("sweep"):
        parts += ["", "## Success against replan frequency", "", frequency_table(doc)]
    if doc.get("training_tasks"):
        parts += [
            "",
            "## Closed loop on training tasks",
            "",
            f"The same agents on {doc['training_tasks']['meta']['tasks']} tasks of the "
            "training buildings (tasks the networks were trained on): a policy that fails "
            "here has a learning problem, not a generalisation gap.",
            "",
            training_table(doc["training_tasks"]),
        ]
        if doc["training_tasks"].get("replicates"):
            parts += ["", replicate_report(doc["training_tasks"]["replicates"])]
    if doc.get("dagger_curve"):
        parts += [
            "",
            "## DAgger rounds",
            "",
            "Round 0 is the network trained on the expert's data; round k's was retrained on that "
            "data and every round's relabelled states so far (the expert's label from each state "
            "its predecessor visited).",
            "",
            dagger_table(doc),
        ]
    for caption, p in _pictures(pictures).items():
        link = Path(os.path.relpath(p.resolve(), out_dir.resolve())).as_posix()
        parts += ["", f"### {caption}", "", f"![{caption}]({link})"]
    path = out_dir / "report.md"
    path.write_text("\n".join(parts) + "\n")
    return path
