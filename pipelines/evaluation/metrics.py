"""Episode and aggregate metrics: outcomes, time, acceleration, jerk, difficulty bins, sweeps.

Episodes are the JSON form of `simulation.episode.EpisodeResult` (dicts). Smoothness is measured
on the linear speed of the state trajectory, `states[:, 2]`: the speed actually driven, starting
at the initial speed (the applied `controls[:, 0]` equals `states[1:, 2]`). Rates are percent;
spreads are population standard deviations (ddof=0).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from pipelines.dynamics import DT

FORMAT = "reachnav.metrics"
FORMAT_VERSION = 1
OUTCOMES = ("success", "collision", "timeout")
BINS = ("hard", "medium", "easy")
HARD_BELOW_M = 0.2  # hard: d < 0.2 m
EASY_ABOVE_M = 0.3  # easy: d > 0.3 m; medium: 0.2 <= d <= 0.3 (the paper's Fig. 3 caption)
SPEED_SIGNAL = "states[:, 2]"
SMOOTHNESS = ("time_s", "acceleration", "jerk")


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
        raise ValueError(f"episode of task {task}: 'states' must be (T + 1, 4) [x, y, v, phi], "
                         f"got shape {states.shape}")
    return states


def _none_if_nan(x: float) -> float | None:
    """JSON-safe float: NaN becomes None."""
    return None if x is None or math.isnan(x) else float(x)


def episode_metrics(episode: Mapping, dt: float = DT, path_stride: int | None = None) -> dict:
    """Scalar metrics of one episode; with path_stride, also its (x, y) path every stride steps."""
    task = _field(episode, "task")
    outcome = _field(episode, "outcome")
    if outcome not in OUTCOMES:
        raise ValueError(f"episode of task {task.get('task_id')}: outcome {outcome!r} not in "
                         f"{OUTCOMES}")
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


def _outcome_pct(records: Sequence[dict]) -> dict:
    """Percent of records per outcome, and their count."""
    n = len(records)
    pct = {f"{o}_pct": (100.0 * sum(r["outcome"] == o for r in records) / n if n else None)
           for o in OUTCOMES}
    return {"n_episodes": n, **pct}


def common_successes(tables: Mapping[str, Mapping[str, dict]]) -> list[str]:
    """Task ids (str) that every agent solved, sorted."""
    sets = [{k for k, r in t.items() if r["outcome"] == "success"} for t in tables.values()]
    return sorted(set.intersection(*sets)) if sets else []


def _by_difficulty(table: Mapping[str, dict], difficulty: Mapping[str, str | None]) -> dict:
    """Success percent and task count per bin, plus the number of tasks without a bin."""
    out = {}
    for b in BINS:
        rows = [r for k, r in table.items() if difficulty.get(k) == b]
        wins = sum(r["outcome"] == "success" for r in rows)
        out[b] = {"success_pct": 100.0 * wins / len(rows) if rows else None, "n": len(rows)}
    out["unbinned"] = sum(difficulty.get(k) is None for k in table)
    return out


def _records(results: Mapping[str, Sequence[Mapping]], dt: float) -> dict[str, list[dict]]:
    """Episode dicts or already computed records, as records."""
    return {a: [e if "acceleration" in e else episode_metrics(e, dt) for e in eps]
            for a, eps in results.items()}


def aggregate(results: Mapping[str, Sequence[Mapping]],
              expert_difficulty: Mapping | None = None, dt: float = DT) -> dict:
    """Per-agent outcome rates, smoothness over the tasks every agent solved, success by bin.

    results maps agent -> episode dicts or `episode_metrics` records; expert_difficulty maps
    task_id -> the expert's minimum obstacle distance (None: no bin).
    """
    tables = {a: _by_task(a, rs) for a, rs in _records(results, dt).items()}
    common = common_successes(tables)
    difficulty = {str(k): difficulty_bin(d) for k, d in (expert_difficulty or {}).items()}
    agents = {}
    for agent, table in tables.items():
        row = _outcome_pct(list(table.values()))
        for key in SMOOTHNESS:
            row[key] = _mean_std([table[t][key] for t in common])
        row["by_difficulty"] = _by_difficulty(table, difficulty)
        agents[agent] = row
    return {"common_success_tasks": len(common), "common_task_ids": common, "agents": agents}


def sweep(results_by_frequency: Mapping[float, Mapping[str, Sequence[Mapping]]],
          dt: float = DT) -> dict:
    """Success percent per agent at each replan frequency (None where an agent was not run)."""
    freqs = sorted(results_by_frequency, key=float)
    agents = list(dict.fromkeys(a for f in freqs for a in results_by_frequency[f]))
    rows = {a: {"success_pct": [], "n_episodes": []} for a in agents}
    for f in freqs:
        records = _records(results_by_frequency[f], dt)
        for a in agents:
            stats = _outcome_pct(records.get(a, []))
            rows[a]["success_pct"].append(stats["success_pct"])
            rows[a]["n_episodes"].append(stats["n_episodes"])
    return {"frequencies_hz": [float(f) for f in freqs], "agents": rows}


def metrics_document(results: Mapping[str, Sequence[Mapping]],
                     expert_difficulty: Mapping | None = None,
                     results_by_frequency: Mapping | None = None,
                     meta: Mapping | None = None, dt: float = DT, path_stride: int = 5) -> dict:
    """The metrics.json content: per-episode records, the aggregate, the optional sweep."""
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
        "aggregate": aggregate(episodes, difficulty, dt),
        "sweep": sweep(results_by_frequency, dt) if results_by_frequency else None,
    }


def check_document(doc: Mapping) -> Mapping:
    """Return doc if it is a metrics document of this format version, else raise ValueError."""
    if doc.get("format") != FORMAT or doc.get("version") != FORMAT_VERSION:
        raise ValueError(f"not a {FORMAT} v{FORMAT_VERSION} document: format "
                         f"{doc.get('format')!r}, version {doc.get('version')!r}")
    return doc
