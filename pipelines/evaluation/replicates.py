"""Success rates and paired comparisons of replicated arms: tasks and training seeds as noise.

The design: each arm (a training recipe) has R >= 2 replicates (networks trained with different
seeds on independently generated data), and every replicate of every arm runs the same T test
tasks, outcome 1 on success. An arm's rate is the mean over its replicates of the per-replicate
rate. Two sources of noise matter: which tasks were drawn (shared by the arms, so comparisons are
paired) and which seed trained the network (independent between replicates and arms).

The linear model behind the variances, on the 0/1 outcome y of arm a, replicate r, task t, is
`y = mu_a + task_t + (arm x task)_at + rep_ar + e_art`, one seed variance for the arms compared.
Its method-of-moments (ANOVA) variance components give, for a difference of two arms' rates,
`Var = s2(D_t) / T + (1 / R_a + 1 / R_b) * var_rep`. D_t is the per-task difference of the
replicate-averaged outcomes: s2(D_t) / T is the paired, McNemar-like part (arm x task
interaction and replicate x task noise). var_rep is the seed variance of one replicate's rate:
the variance of the replicates' rates, pooled over the two arms, less its task-noise share (the
pooled two-way residual mean square / T), floored at 0. For one arm's rate, D_t becomes that
arm's per-task mean and the pooling runs over its replicates alone. In a balanced design these
are the REML estimates of that linear mixed model (Searle, Casella & McCulloch 1992, ch. 4) where
they are positive, so the SE is the model's; a linear (not logistic) model, as the estimand is a
difference of rates in percentage points.

With R = 3 the seed variance is known to a few degrees of freedom, so the interval and the
p-value use Student's t with Satterthwaite's (1946) degrees of freedom for the combined variance:
R_a + R_b - 2 (the pooled two-sample t on the replicates' rates) when the seeds dominate, T - 1
when the tasks do. The degrees of freedom count the replicates' mean squares even where var_rep
is floored at 0, since three seeds cannot rule out a seed variance the size of the task noise:
the interval stays continuous in the data and is conservative when seeds truly do not matter.
Intervals are clipped to [0, 100] % (rates) and [-100, 100] points (differences).

The two-level bootstrap (replicates resampled within each arm, tasks jointly across arms so the
comparison stays paired; Davison & Hinkley 1997, sec. 3.8; Owen 2007 for crossed designs;
Saravanan et al. 2020) is reported beside it as a cross-check: it shrinks the seed variance by
(R - 1) / R and has normal-like quantiles, so with three seeds it under-covers once seeds
dominate. The detectable difference is `(t_df(1 - alpha / 2) + t_df(power)) * SE` (Bloom 1995)
at the design's estimated SE, so it is as uncertain as that SE.

References: F. E. Satterthwaite, Biometrics Bulletin 2 (1946) 110-114; S. R. Searle, G. Casella,
C. E. McCulloch, Variance Components, Wiley 1992; A. C. Davison, D. V. Hinkley, Bootstrap Methods
and their Application, CUP 1997; A. B. Owen, The pigeonhole bootstrap, Ann. Appl. Stat. 1 (2007)
386-411; V. Saravanan, G. J. Berman, S. J. Sober, Application of the hierarchical bootstrap to
multi-level data in neuroscience, NBDC 3 (2020); H. S. Bloom, Minimum detectable effects,
Evaluation Review 19 (1995) 547-556.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import t as student_t

from pipelines.evaluation.metrics import BINS

FORMAT = "reachnav.replicates"
FORMAT_VERSION = 1
CONFIDENCE = 0.95
POWER = 0.8
N_RESAMPLES = 2000
SEED = 0
ALL = "all"
COMPARISON_KEYS = (
    "reference_pct",
    "other_pct",
    "difference_pct",
    "interval_pct",
    "bootstrap_interval_pct",
    "p_value",
    "detectable_pct",
    "se_pct",
    "df",
    "variance_pct2",
    "method",
)
METHODS = {
    "interval": (
        "t interval; SE from the method-of-moments (ANOVA) variance components of a linear mixed "
        "model with task, arm x task and replicate effects (paired per-task differences + "
        "pooled seed variance / R), Satterthwaite degrees of freedom "
        "(Searle, Casella & McCulloch 1992; Satterthwaite 1946)"
    ),
    "p_value": "two-sided t test with the interval's SE and Satterthwaite degrees of freedom",
    "bootstrap": (
        "two-level percentile bootstrap, replicates resampled within each arm and tasks jointly "
        "across arms (Davison & Hinkley 1997, sec. 3.8; Owen 2007); a cross-check: it "
        "under-covers with 3 replicates"
    ),
    "detectable": (
        "smallest difference detected with the given power at two-sided alpha: "
        "(t_df(1 - alpha/2) + t_df(power)) * SE (Bloom 1995)"
    ),
}


@dataclass(frozen=True)
class Estimate:
    """A rate or a difference of rates (fractions), its standard error and its variance parts."""

    value: float
    se: float
    df: float  # Satterthwaite; inf where nothing varies
    task_var: float  # variance of the estimate due to tasks (and replicate x task noise)
    replicate_var: float  # variance of the estimate due to training seeds


def _sums_of_squares(y: np.ndarray) -> tuple[float, float]:
    """(sum of squares of the replicate rates about their mean, two-way residual sum of squares)."""
    rates = y.mean(axis=1)
    resid = y - rates[:, None] - y.mean(axis=0)[None, :] + y.mean()
    return float(np.sum((rates - rates.mean()) ** 2)), float(np.sum(resid**2))


def _combine(value: float, per_task: np.ndarray, arms: Sequence[np.ndarray]) -> Estimate:
    """The estimate with SE and Satterthwaite df from a per-task series and the arms' matrices."""
    n_task = per_task.size
    task_var = float(np.var(per_task, ddof=1)) / n_task
    sums = [_sums_of_squares(y) for y in arms]
    df_rep = sum(y.shape[0] - 1 for y in arms)
    df_res = df_rep * (n_task - 1)
    weight = sum(1 / y.shape[0] for y in arms)
    between = weight * sum(ss for ss, _ in sums) / df_rep
    resid = weight * sum(ss for _, ss in sums) / df_res / n_task
    replicate_var = max(0.0, between - resid)
    denominator = task_var**2 / (n_task - 1) + between**2 / df_rep + resid**2 / df_res
    total = task_var + replicate_var
    df = total**2 / denominator if denominator > 0 else math.inf
    return Estimate(value, math.sqrt(total), df, task_var, replicate_var)


def _matrix(y) -> np.ndarray:
    """y as a float (replicates, tasks) matrix with at least 2 of each, else a ValueError."""
    y = np.asarray(y, dtype=float)
    if y.ndim != 2 or y.shape[0] < 2 or y.shape[1] < 2:
        raise ValueError(f"outcomes must be (replicates >= 2, tasks >= 2), got shape {y.shape}")
    return y


def rate_estimate(y) -> Estimate:
    """An arm's success rate from its (replicates, tasks) 0/1 matrix, with SE and df."""
    y = _matrix(y)
    return _combine(float(y.mean()), y.mean(axis=0), [y])


def difference_estimate(y_ref, y_other) -> Estimate:
    """rate(y_ref) - rate(y_other) from two (replicates, tasks) matrices on the same tasks."""
    y_ref, y_other = _matrix(y_ref), _matrix(y_other)
    if y_ref.shape[1] != y_other.shape[1]:
        raise ValueError(f"arms ran {y_ref.shape[1]} and {y_other.shape[1]} tasks, not the same")
    per_task = y_ref.mean(axis=0) - y_other.mean(axis=0)
    return _combine(float(per_task.mean()), per_task, [y_ref, y_other])


def _t_quantile(q: float, df: float) -> float:
    """Student's t quantile, the normal one for infinite df."""
    return float(student_t.ppf(q, df))


def t_interval(est: Estimate, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """value -/+ t_df((1 + confidence) / 2) * se."""
    half = _t_quantile(0.5 + confidence / 2, est.df) * est.se
    return est.value - half, est.value + half


def t_p_value(est: Estimate) -> float:
    """Two-sided p-value of value == 0; without spread, 1 for a zero value and 0 otherwise."""
    if est.se == 0:
        return 1.0 if est.value == 0 else 0.0
    return float(2 * student_t.sf(abs(est.value) / est.se, est.df))


def detectable_difference(
    est: Estimate, confidence: float = CONFIDENCE, power: float = POWER
) -> float:
    """(t_df((1 + confidence) / 2) + t_df(power)) * se: the effect found with that power."""
    return (_t_quantile(0.5 + confidence / 2, est.df) + _t_quantile(power, est.df)) * est.se


def hierarchical_bootstrap(ys: Sequence, n_resamples: int = N_RESAMPLES, seed: int = SEED):
    """(n_resamples, arms) resampled rates: each arm's replicates, then tasks shared by all arms."""
    ys = [_matrix(y) for y in ys]
    n_task = ys[0].shape[1]
    if any(y.shape[1] != n_task for y in ys):
        raise ValueError("every arm must run the same tasks")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be positive, got {n_resamples}")
    rng = np.random.default_rng(seed)
    task_w = rng.multinomial(n_task, np.full(n_task, 1 / n_task), size=n_resamples)
    rates = np.empty((n_resamples, len(ys)))
    for i, y in enumerate(ys):
        n_rep = y.shape[0]
        rep_w = rng.multinomial(n_rep, np.full(n_rep, 1 / n_rep), size=n_resamples)
        rates[:, i] = np.sum(rep_w * (task_w @ y.T), axis=1) / (n_rep * n_task)
    return rates


def percentile_interval(samples, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The (1 - confidence) / 2 and (1 + confidence) / 2 quantiles of samples."""
    lo, hi = np.quantile(
        np.asarray(samples, dtype=float), [0.5 - confidence / 2, 0.5 + confidence / 2]
    )
    return float(lo), float(hi)


def _outcome(arm: str, rep: str, task: str, value) -> float:
    """A success flag (bool or 0/1) as 0.0 or 1.0, else a ValueError naming where it is."""
    if not isinstance(value, (bool, int, np.integer, np.bool_)) or value not in (0, 1):
        raise ValueError(f"arm {arm}, replicate {rep}, task {task}: outcome must be a bool or 0/1")
    return float(value)


def outcome_matrices(
    outcomes: Mapping[str, Mapping[str, Mapping[str, bool]]],
) -> tuple[list[str], dict[str, tuple[list[str], np.ndarray]]]:
    """(task ids, {arm: (replicate ids, (replicates, tasks) 0/1 matrix)}), validated, sorted."""
    if not outcomes:
        raise ValueError("no arms")
    tasks = None
    for arm, reps in outcomes.items():
        if len(reps) < 2:
            raise ValueError(f"arm {arm} has {len(reps)} replicate(s); an interval needs >= 2")
        for rep, table in reps.items():
            if tasks is None:
                tasks, first = sorted(map(str, table)), (arm, rep)
            if sorted(map(str, table)) != tasks:
                raise ValueError(
                    f"arm {arm}, replicate {rep} ran other tasks than arm {first[0]}, replicate "
                    f"{first[1]}: every replicate of every arm must run the same tasks"
                )
    if len(tasks) < 2:
        raise ValueError(f"{len(tasks)} task(s); the task variance needs >= 2")
    matrices = {}
    for arm, reps in outcomes.items():
        ids = sorted(reps, key=str)
        rows = []
        for rep in ids:
            by_id = {str(k): v for k, v in reps[rep].items()}
            rows.append([_outcome(arm, rep, t, by_id[t]) for t in tasks])
        matrices[arm] = ([str(r) for r in ids], np.array(rows))
    return tasks, matrices


def _json(x: float) -> float | None:
    """JSON-safe float: NaN and infinity become None."""
    return float(x) if math.isfinite(x) else None


def _pct(pair: tuple[float, float]) -> list[float]:
    """A (lo, hi) pair of fractions in percent."""
    return [100.0 * pair[0], 100.0 * pair[1]]


def _arm_entry(rep_ids: Sequence[str], y: np.ndarray, boot: np.ndarray, confidence: float) -> dict:
    """An arm's rate, intervals, seed spread and per-replicate rates, in percent."""
    est = rate_estimate(y)
    lo, hi = t_interval(est, confidence)
    n_task = y.shape[1]
    return {
        "replicates": len(rep_ids),
        "n_tasks": n_task,
        "success_pct": 100.0 * est.value,
        "interval_pct": _pct((max(lo, 0.0), min(hi, 1.0))),
        "bootstrap_interval_pct": _pct(percentile_interval(boot, confidence)),
        "se_pct": 100.0 * est.se,
        "df": _json(est.df),
        "replicate_sd_pct": 100.0 * math.sqrt(est.replicate_var * len(rep_ids)),
        "per_replicate": {
            r: {"successes": int(k), "n": n_task, "success_pct": 100.0 * k / n_task}
            for r, k in zip(rep_ids, y.sum(axis=1))
        },
    }


def _comparison(
    y_ref: np.ndarray, y_other: np.ndarray, boot: np.ndarray, confidence: float, power: float
) -> dict:
    """reference - other on the given task columns, in percentage points; None values if < 2."""
    n_task = y_ref.shape[1]
    if n_task < 2:
        return {"n_tasks": n_task} | dict.fromkeys(COMPARISON_KEYS)
    est = difference_estimate(y_ref, y_other)
    lo, hi = t_interval(est, confidence)
    return {
        "n_tasks": n_task,
        "reference_pct": 100.0 * float(y_ref.mean()),
        "other_pct": 100.0 * float(y_other.mean()),
        "difference_pct": 100.0 * est.value,
        "interval_pct": _pct((max(lo, -1.0), min(hi, 1.0))),
        "bootstrap_interval_pct": _pct(percentile_interval(boot, confidence)),
        "p_value": t_p_value(est),
        "detectable_pct": 100.0 * detectable_difference(est, confidence, power),
        "se_pct": 100.0 * est.se,
        "df": _json(est.df),
        "variance_pct2": {"tasks": 1e4 * est.task_var, "replicates": 1e4 * est.replicate_var},
        "method": f"t, df {est.df:.1f}" if math.isfinite(est.df) else "t, df inf",
    }


def _check_levels(confidence: float, power: float, n_resamples: int) -> None:
    """A ValueError unless confidence and power lie in (0, 1) and n_resamples >= 1."""
    for name, value in (("confidence", confidence), ("power", power)):
        if not 0.0 < value < 1.0:
            raise ValueError(f"{name} must lie in (0, 1), got {value!r}")
    if isinstance(n_resamples, bool) or int(n_resamples) != n_resamples or n_resamples < 1:
        raise ValueError(f"n_resamples must be a positive integer, got {n_resamples!r}")


def _bin_columns(tasks: Sequence[str], bins: Mapping[str, str | None]) -> dict[str, np.ndarray]:
    """{'all' and each bin: the column indices of its tasks}; a ValueError for an unknown bin."""
    labels = [bins.get(t) for t in tasks]
    unknown = sorted({b for b in labels if b is not None and b not in BINS})
    if unknown:
        raise ValueError(f"unknown difficulty bin(s) {unknown}; expected one of {BINS} or None")
    columns = {ALL: np.arange(len(tasks))}
    columns |= {b: np.flatnonzero([lab == b for lab in labels]) for b in BINS}
    return columns


def replicate_metrics(
    outcomes: Mapping[str, Mapping[str, Mapping[str, bool]]],
    bins: Mapping[str, str | None] | None,
    reference: str,
    *,
    confidence: float = CONFIDENCE,
    power: float = POWER,
    n_resamples: int = N_RESAMPLES,
    seed: int = SEED,
) -> dict:
    """The JSON-ready summary of outcomes[arm][replicate][task]: arms, and reference vs others."""
    _check_levels(confidence, power, n_resamples)
    tasks, matrices = outcome_matrices(outcomes)
    if reference not in matrices:
        raise ValueError(f"reference arm {reference!r} is not among the arms {sorted(matrices)}")
    columns = _bin_columns(tasks, bins or {})
    arms = list(matrices)
    boots = {
        b: hierarchical_bootstrap([matrices[a][1][:, cols] for a in arms], n_resamples, seed)
        if cols.size >= 2
        else None
        for b, cols in columns.items()
    }
    i_ref = arms.index(reference)
    against = {}
    for i, arm in enumerate(arms):
        if arm == reference:
            continue
        rows = {}
        for b, cols in columns.items():
            diff = None if boots[b] is None else boots[b][:, i_ref] - boots[b][:, i]
            y_ref, y_other = matrices[reference][1][:, cols], matrices[arm][1][:, cols]
            rows[b] = _comparison(y_ref, y_other, diff, confidence, power)
        against[arm] = rows.pop(ALL) | {"by_difficulty": rows}
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "confidence": confidence,
        "power": power,
        "n_resamples": n_resamples,
        "seed": seed,
        "n_tasks": len(tasks),
        "tasks_by_difficulty": {b: int(columns[b].size) for b in BINS}
        | {"unbinned": len(tasks) - sum(int(columns[b].size) for b in BINS)},
        "methods": dict(METHODS),
        "arms": {
            a: _arm_entry(ids, y, boots[ALL][:, i], confidence)
            for i, (a, (ids, y)) in enumerate(matrices.items())
        },
        "comparisons": {"reference": reference, "against": against},
    }


DASH = "–"


def _num(x, digits: int = 1) -> str:
    """A number with fixed decimals, or a dash."""
    return DASH if x is None else f"{x:.{digits}f}"


def _bracket(pair: Sequence[float] | None) -> str:
    """'[lo, hi]' with one decimal, or a dash."""
    return DASH if pair is None else f"[{pair[0]:.1f}, {pair[1]:.1f}]"


def _p(p: float | None) -> str:
    """A p-value: three decimals, '< 0.001' below that, or a dash."""
    if p is None:
        return DASH
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def arm_table(doc: Mapping) -> str:
    """arm | replicates | success % [interval] | bootstrap | seed sd | per-replicate successes."""
    level = f"{100 * doc['confidence']:g}%"
    header = ["arm", "replicates", f"success % [{level} interval]", f"bootstrap {level}"]
    header += ["seed sd (points)", "per replicate (successes/tasks)"]
    rows = [
        [
            arm,
            str(e["replicates"]),
            f"{e['success_pct']:.1f} {_bracket(e['interval_pct'])}",
            _bracket(e["bootstrap_interval_pct"]),
            _num(e["replicate_sd_pct"]),
            ", ".join(f"{r['successes']}/{r['n']}" for r in e["per_replicate"].values()),
        ]
        for arm, e in doc["arms"].items()
    ]
    return _table(header, rows)


def _effect_row(name: str, bin_name: str, row: Mapping) -> list[str]:
    """One effects-table row."""
    diff = row["difference_pct"]
    return [
        name,
        bin_name,
        str(row["n_tasks"]),
        DASH if diff is None else f"{diff:+.1f} {_bracket(row['interval_pct'])}",
        _bracket(row["bootstrap_interval_pct"]),
        _p(row["p_value"]),
        _num(row["detectable_pct"]),
        row["method"] or DASH,
    ]


def effects_table(doc: Mapping) -> str:
    """comparison | bin | tasks | difference [interval] | bootstrap | p | detectable | method."""
    pairs = doc["comparisons"]
    level = f"{100 * doc['confidence']:g}%"
    header = ["comparison", "bin", "tasks", f"difference (points) [{level} interval]"]
    header += [f"bootstrap {level}", "p-value", f"detectable at {100 * doc['power']:g}% power"]
    header += ["method"]
    rows = []
    for other, row in pairs["against"].items():
        name = f"{pairs['reference']} − {other}"
        rows.append(_effect_row(name, ALL, row))
        rows += [_effect_row(name, b, r) for b, r in row["by_difficulty"].items()]
    return _table(header, rows) if rows else "No comparison: the reference is the only arm."


def replicate_report(doc: Mapping) -> str:
    """Markdown for report.md: the arm table, the effects table and the methods behind them."""
    if doc.get("format") != FORMAT or doc.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"expected a {FORMAT} document, version {FORMAT_VERSION}; got "
            f"{doc.get('format')!r}, version {doc.get('format_version')!r}"
        )
    methods = "\n".join(f"- {k}: {v}." for k, v in doc["methods"].items())
    return "\n\n".join(
        [
            f"Success over {doc['n_tasks']} tasks, mean of the replicates' rates:",
            arm_table(doc),
            f"Reference minus each arm (paired on the tasks; bootstrap: {doc['n_resamples']} "
            f"resamples, seed {doc['seed']}):",
            effects_table(doc),
            "Methods:\n" + methods,
        ]
    )
