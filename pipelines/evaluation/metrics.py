"""Episode and aggregate metrics: outcomes, time, acceleration, jerk, difficulty bins, sweeps.

Episodes are the JSON form of `simulation.episode.EpisodeResult` (dicts). Smoothness is measured
on the linear speed of the state trajectory, `states[:, 2]`: the speed actually driven, starting
at the initial speed (the applied `controls[:, 0]` equals `states[1:, 2]`). Rates are percent;
spreads are population standard deviations (ddof=0). Success rates count every task an agent
was given (collisions and timeouts included) and carry a 95% Wilson score interval, in percent
(None where there are no tasks). Time, acceleration and jerk are averaged over the tasks that every
network agent (a name not starting with "expert-"; all agents when there is none) solved; the
`paired` section compares a reference agent with every other on the tasks both ran (exact McNemar).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from pipelines.dynamics import DT
from pipelines.evaluation.paper import REACHABILITY
from pipelines.evaluation.stats import mcnemar_exact, wilson_interval

FORMAT = "reachnav.metrics"
FORMAT_VERSION = 2
OUTCOMES = ("success", "collision", "timeout")
BINS = ("hard", "medium", "easy")
HARD_BELOW_M = 0.2  # hard: d < 0.2 m
EASY_ABOVE_M = 0.3  # easy: d > 0.3 m; medium: 0.2 <= d <= 0.3 (the paper's Fig. 3 caption)
SPEED_SIGNAL = "states[:, 2]"
SMOOTHNESS = ("time_s", "acceleration", "jerk")
EXPERT_PREFIX = "expert-"
CONFIDENCE = 0.95


def mean_abs_acceleration(speeds, dt: float = DT) -> float:
    """Mean |v[k+1] - v[k]| / dt (m/s^2); NaN for fewer than 2 samples."""
    v = np.asarray(speeds, dtype=float)
    return float(np.mean(np.abs(np.diff(v)))) / dt if v.size >= 2 else math.nan


def mean_abs_jerk(speeds, dt: float = DT) -> float:
    """Mean |v[k+2] - 2 v[k+1] + v[k]| / dt^2 (m/s^3); NaN for fewer than 3 samples."""
    v = np.asarray(speeds, dtype=float)
    return float(np.mean(np.abs(np.diff(v, 2)))) / dt**2 if v.size >= 3 else math.nan


def difficulty_bin(expert_min_distance: float | None) -> str | None:
    """'hard' (< 0.2 m), 'medium' (0.2 to 0.3 m inclusive), 'easy' (> 0.3 m); None if unknown."""
    if expert_min_distance is None or math.isnan(expert_min_distance):
        return None
    if expert_min_distance < HARD_BELOW_M:
        return "hard"
    return "easy" if expert_min_distance > EASY_ABOVE_M else "medium"


def _field(episode: Mapping, name: str):
    """episode[name], or a ValueError naming the missing field and the task."""
    try:
        return episode[name]
    except KeyError:
        task = episode.get("task", {}).get("task_id", "?")
        raise ValueError(f"episode of task {task}: missing field '{name}'") from None


def _states(episode: Mapping) -> np.ndarray:
    """The (T + 1, 4) state array of an episode, validated."""
    states = np.asarray(_field(episode, "states"), dtype=float)
    if states.ndim != 2 or states.shape[1] != 4 or len(states) == 0:
        task = episode["task"].get("task_id", "?")
        raise ValueError(
            f"episode of task {task}: 'states' must be (T + 1, 4) [x, y, v, phi], "
            f"got shape {states.shape}"
        )
    return states


def _none_if_nan(x: float) -> float | None:
    """JSON-safe float: NaN becomes None."""
    return None if x is None or math.isnan(x) else float(x)


def episode_metrics(episode: Mapping, dt: float = DT, path_stride: int | None = None) -> dict:
    """Scalar metrics of one episode; with path_stride, also its (x, y) path every stride steps."""
    task = _field(episode, "task")
    outcome = _field(episode, "outcome")
    if outcome not in OUTCOMES:
        raise ValueError(
            f"episode of task {task.get('task_id')}: outcome {outcome!r} not in {OUTCOMES}"
        )
    states = _states(episode)
    record = {
        "task_id": task["task_id"],
        "building": task.get("building"),
        "start": list(task.get("start", [])),
        "goal": list(task.get("goal", [])),
        "outcome": outcome,
        "time_s": float(_field(episode, "time_s")),
        "acceleration": _none_if_nan(mean_abs_acceleration(states[:, 2], dt)),
        "jerk": _none_if_nan(mean_abs_jerk(states[:, 2], dt)),
        "min_obstacle_distance_m": _none_if_nan(_field(episode, "min_obstacle_distance_m")),
        "replans": len(episode.get("replans", [])),
    }
    if path_stride:
        keep = np.unique(np.r_[np.arange(0, len(states), path_stride), len(states) - 1])
        record["path"] = np.round(states[keep, :2], 3).tolist()
    return record


def _by_task(agent: str, records: Sequence[dict]) -> dict[str, dict]:
    """Records keyed by str(task_id); duplicate tasks for one agent are an error."""
    table = {}
    for r in records:
        key = str(r["task_id"])
        if key in table:
            raise ValueError(f"agent {agent}: task {key} appears more than once")
        table[key] = r
    return table


def _mean_std(values: Sequence[float]) -> dict:
    """{'mean', 'std', 'n'} of values (None when empty)."""
    a = np.asarray([v for v in values if v is not None], dtype=float)
    if a.size == 0:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(a.mean()), "std": float(a.std()), "n": int(a.size)}


def wilson_pct(successes: int, n: int) -> list[float] | None:
    """The 95% Wilson interval of successes / n as [lo, hi] percent; None when n == 0."""
    if n == 0:
        return None
    return [100.0 * x for x in wilson_interval(successes, n, CONFIDENCE)]


def _outcome_pct(records: Sequence[dict]) -> dict:
    """Percent of records per outcome, their count, the successes and the success interval."""
    n = len(records)
    counts = {o: sum(r["outcome"] == o for r in records) for o in OUTCOMES}
    pct = {f"{o}_pct": (100.0 * counts[o] / n if n else None) for o in OUTCOMES}
    return {
        "n_episodes": n,
        **pct,
        "n_success": counts["success"],
        "success_ci95_pct": wilson_pct(counts["success"], n),
    }


def learning_curve(rounds: Sequence[Mapping[str, Sequence[dict]]]) -> list[dict]:
    """Per round (in order), the outcomes [interval] of each split's episodes ('test', 'train')."""
    return [
        {"round": r, **{split: _outcome_pct(eps) for split, eps in splits.items()}}
        for r, splits in enumerate(rounds)
    ]


def network_agents(agents: Sequence[str]) -> list[str]:
    """The agents whose name does not start with 'expert-'; all of them when there is none."""
    nets = [a for a in agents if not str(a).startswith(EXPERT_PREFIX)]
    return nets or list(agents)


def common_successes(
    tables: Mapping[str, Mapping[str, dict]], agents: Sequence[str] | None = None
) -> list[str]:
    """Task ids (str) that every one of agents (default: every agent in tables) solved, sorted."""
    names = list(tables) if agents is None else list(agents)
    sets = [{k for k, r in tables[a].items() if r["outcome"] == "success"} for a in names]
    return sorted(set.intersection(*sets)) if sets else []


def _success_bin(table: Mapping[str, dict], keys: Sequence[str]) -> dict:
    """Success percent, task count, successes and interval over the tasks keys."""
    n = len(keys)
    wins = sum(table[k]["outcome"] == "success" for k in keys)
    return {
        "success_pct": 100.0 * wins / n if n else None,
        "n": n,
        "n_success": wins,
        "ci95_pct": wilson_pct(wins, n),
    }


def _by_difficulty(table: Mapping[str, dict], difficulty: Mapping[str, str | None]) -> dict:
    """Success per bin (see `_success_bin`), plus the number of tasks without a bin."""
    out = {b: _success_bin(table, [k for k in table if difficulty.get(k) == b]) for b in BINS}
    out["unbinned"] = sum(difficulty.get(k) is None for k in table)
    return out


def _pair_counts(ref: Mapping[str, dict], other: Mapping[str, dict], keys: Sequence[str]) -> dict:
    """Paired outcome counts on keys, the success difference (points) and the McNemar p-value."""
    won = [(ref[k]["outcome"] == "success", other[k]["outcome"] == "success") for k in keys]
    n = len(won)
    both = sum(r and o for r, o in won)
    ref_only = sum(r and not o for r, o in won)
    other_only = sum(o and not r for r, o in won)
    return {
        "n_tasks": n,
        "both": both,
        "reference_only": ref_only,
        "other_only": other_only,
        "neither": n - both - ref_only - other_only,
        "difference_pct": 100.0 * (ref_only - other_only) / n if n else None,
        "p_value": mcnemar_exact(ref_only, other_only),
    }


def paired(
    tables: Mapping[str, Mapping[str, dict]],
    difficulty: Mapping[str, str | None],
    reference: str = REACHABILITY,
) -> dict | None:
    """reference against each other agent on the tasks both ran, overall and per bin; or None."""
    if reference not in tables:
        return None
    ref = tables[reference]
    against = {}
    for agent, table in tables.items():
        if agent == reference:
            continue
        keys = sorted(set(ref) & set(table))
        row = _pair_counts(ref, table, keys)
        row["by_difficulty"] = {
            b: _pair_counts(ref, table, [k for k in keys if difficulty.get(k) == b]) for b in BINS
        }
        row["by_difficulty"]["unbinned"] = sum(difficulty.get(k) is None for k in keys)
        against[agent] = row
    return {
        "reference": reference,
        "test": "exact two-sided McNemar (binomial, p = 0.5)",
        "against": against,
    }


def _records(results: Mapping[str, Sequence[Mapping]], dt: float) -> dict[str, list[dict]]:
    """Episode dicts or already computed records, as records."""
    return {
        a: [e if "acceleration" in e else episode_metrics(e, dt) for e in eps]
        for a, eps in results.items()
    }


def aggregate(
    results: Mapping[str, Sequence[Mapping]],
    expert_difficulty: Mapping | None = None,
    dt: float = DT,
    reference: str = REACHABILITY,
) -> dict:
    """Per-agent outcome rates with intervals, smoothness, success by bin, the paired comparison.

    results maps agent -> episode dicts or `episode_metrics` records; expert_difficulty maps
    task_id -> the expert's minimum obstacle distance (None: no bin). Smoothness is averaged over
    the tasks every agent of `common_success_agents` (the network agents) solved; an agent outside
    that set averages over those of these tasks it solved too (its `n` says how many).
    """
    tables = {a: _by_task(a, rs) for a, rs in _records(results, dt).items()}
    defining = network_agents(list(tables))
    common = common_successes(tables, defining)
    difficulty = {str(k): difficulty_bin(d) for k, d in (expert_difficulty or {}).items()}
    agents = {}
    for agent, table in tables.items():
        row = _outcome_pct(list(table.values()))
        solved = [t for t in common if t in table and table[t]["outcome"] == "success"]
        for key in SMOOTHNESS:
            row[key] = _mean_std([table[t][key] for t in solved])
        row["by_difficulty"] = _by_difficulty(table, difficulty)
        agents[agent] = row
    return {
        "common_success_tasks": len(common),
        "common_task_ids": common,
        "common_success_agents": defining,
        "success_interval": {"method": "wilson", "confidence": CONFIDENCE},
        "agents": agents,
        "paired": paired(tables, difficulty, reference),
    }


def sweep(
    results_by_frequency: Mapping[float, Mapping[str, Sequence[Mapping]]], dt: float = DT
) -> dict:
    """Success percent per agent at each replan frequency (None where an agent was not run)."""
    freqs = sorted(results_by_frequency, key=float)
    agents = list(dict.fromkeys(a for f in freqs for a in results_by_frequency[f]))
    fields = ("success_pct", "n_episodes", "n_success", "success_ci95_pct")
    rows = {a: {k: [] for k in fields} for a in agents}
    for f in freqs:
        records = _records(results_by_frequency[f], dt)
        for a in agents:
            stats = _outcome_pct(records.get(a, []))
            for k in fields:
                rows[a][k].append(stats[k])
    return {"frequencies_hz": [float(f) for f in freqs], "agents": rows}


def metrics_document(
    results: Mapping[str, Sequence[Mapping]],
    expert_difficulty: Mapping | None = None,
    results_by_frequency: Mapping | None = None,
    meta: Mapping | None = None,
    dt: float = DT,
    path_stride: int = 5,
    reference: str = REACHABILITY,
) -> dict:
    """The metrics.json content: per-episode records, the aggregate, the optional sweep.

    reference: the agent the aggregate's `paired` section compares every other agent with.
    """
    episodes = {a: [episode_metrics(e, dt, path_stride) for e in eps] for a, eps in results.items()}
    difficulty = {str(k): _none_if_nan(d) for k, d in (expert_difficulty or {}).items()}
    return {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "dt": dt,
        "speed_signal": SPEED_SIGNAL,
        "path_stride": path_stride,
        "agents": list(results),
        "meta": dict(meta or {}),
        "expert_min_distance_m": difficulty,
        "difficulty": {k: difficulty_bin(d) for k, d in difficulty.items()},
        "episodes": episodes,
        "aggregate": aggregate(episodes, difficulty, dt, reference),
        "sweep": sweep(results_by_frequency, dt) if results_by_frequency else None,
    }


def check_document(doc: Mapping) -> Mapping:
    """Return doc if it is a metrics document of this format version, else raise ValueError."""
    if doc.get("format") != FORMAT or doc.get("version") != FORMAT_VERSION:
        raise ValueError(
            f"not a {FORMAT} v{FORMAT_VERSION} document: format "
            f"{doc.get('format')!r}, version {doc.get('version')!r}"
        )
    return doc
