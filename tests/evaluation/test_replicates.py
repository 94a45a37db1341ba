"""Replicated-arm estimators against known values: hand cases, scipy's t test, statsmodels' REML,
and simulated designs with a known effect (coverage, false positives, power at the MDE).

The simulated designs: per-task difficulty logits drawn once per design and shared by the arms,
a random logit offset per replicate (sd 0.3: about 6 points of seed spread, as measured; 0.6: about
13 points), 3 replicates per arm, 300 tasks. The true rates are the population rates, integrated
over tasks and seeds by Gauss-Hermite quadrature, independent of the code under test.
"""

import json
import math
import time

import numpy as np
import pandas as pd
import pytest
import statsmodels.formula.api as smf
from scipy.optimize import brentq
from scipy.special import expit
from scipy.stats import ttest_ind

from pipelines.evaluation.replicates import (
    ALL,
    COMPARISON_KEYS,
    detectable_difference,
    difference_estimate,
    hierarchical_bootstrap,
    outcome_matrices,
    percentile_interval,
    rate_estimate,
    replicate_metrics,
    replicate_report,
    t_interval,
    t_p_value,
)

SD_TASK = 1.5
BETA_B = 0.2
R, T = 3, 300
NODES, WEIGHTS = np.polynomial.hermite_e.hermegauss(80)
WEIGHTS = WEIGHTS / WEIGHTS.sum()


def population_rate(beta: float, sd_rep: float) -> float:
    """E[expit(beta + task + seed)] over task ~ N(0, SD_TASK^2) and seed ~ N(0, sd_rep^2)."""
    return float(np.sum(WEIGHTS * expit(beta + math.hypot(SD_TASK, sd_rep) * NODES)))


def beta_for(delta: float, sd_rep: float) -> float:
    """The logit of arm A whose population rate is delta above arm B's."""
    target = population_rate(BETA_B, sd_rep) + delta
    return brentq(lambda b: population_rate(b, sd_rep) - target, -10, 10)


def simulate(rng, betas, sd_rep: float, n_designs: int, n_rep: int = R, n_task: int = T):
    """(designs, arms, replicates, tasks) bool outcomes; task logits shared by the arms."""
    task = rng.normal(0, SD_TASK, (n_designs, 1, 1, n_task))
    seed = rng.normal(0, sd_rep, (n_designs, len(betas), n_rep, 1))
    logit = np.asarray(betas, dtype=float)[None, :, None, None] + seed + task
    return rng.random(logit.shape) < expit(logit)


def as_outcomes(y, names=("a", "b")) -> dict:
    """{arm: {replicate: {task: bool}}} from an (arms, replicates, tasks) array."""
    return {
        name: {
            f"r{r}": {f"t{t:03d}": bool(v) for t, v in enumerate(row)} for r, row in enumerate(m)
        }
        for name, m in zip(names, y)
    }


# ---- hand cases and independent references ----


def test_replicates_only_gives_the_replicate_means_t():
    """Rows constant over tasks: the tasks say nothing, the SE is that of 2 replicate rates."""
    est = rate_estimate([[1, 1, 1, 1], [0, 0, 0, 0]])
    assert est.value == 0.5
    assert est.se == pytest.approx(math.sqrt(0.5 / 2))  # s = sqrt(0.5), n = 2
    assert est.df == pytest.approx(1.0)
    assert est.task_var == 0.0


def test_identical_replicates_give_the_tasks_binomial_se():
    """No seed spread: the SE is the tasks' sd / sqrt(T), with T - 1 degrees of freedom."""
    est = rate_estimate([[1, 1, 0, 0], [1, 1, 0, 0]])
    assert est.value == 0.5
    assert est.se == pytest.approx(math.sqrt((1 / 3) / 4))
    assert est.df == pytest.approx(3.0)
    assert est.replicate_var == 0.0


@pytest.mark.parametrize("r_ref, r_other", [(3, 3), (3, 4), (5, 2)])
def test_difference_of_seed_only_arms_is_the_pooled_t_test(r_ref, r_other):
    """Rows constant over tasks: scipy's pooled two-sample t test on the replicate rates."""
    rng = np.random.default_rng(r_ref * 10 + r_other)
    rates_ref = np.r_[1, 0, rng.integers(0, 2, r_ref - 2)]
    rates_other = np.r_[1, 0, rng.integers(0, 2, r_other - 2)]
    y_ref = np.repeat(rates_ref[:, None], 30, axis=1)
    y_other = np.repeat(rates_other[:, None], 30, axis=1)
    est = difference_estimate(y_ref, y_other)
    ref = ttest_ind(rates_ref, rates_other)
    assert est.value == pytest.approx(rates_ref.mean() - rates_other.mean())
    assert est.df == pytest.approx(r_ref + r_other - 2)
    assert t_p_value(est) == pytest.approx(ref.pvalue, rel=1e-9)
    lo, hi = t_interval(est)
    ci = ref.confidence_interval(0.95)
    assert (lo, hi) == pytest.approx((ci.low, ci.high), rel=1e-9)


def test_se_and_seed_variance_match_statsmodels_reml():
    """Balanced design, all components positive: the SE is the REML linear mixed model's."""
    rng = np.random.default_rng(1)
    n_task = 40
    task = rng.normal(0, 1.0, n_task)
    ys = [
        rng.random((R, n_task))
        < expit(b + rng.normal(0, 0.8, (R, 1)) + task + rng.normal(0, 1.0, n_task))
        for b in (0.6, 0.0)
    ]
    frame = pd.DataFrame(
        [
            (a, f"{a}-{r}", f"{a}-{t}", t, float(ys[a][r, t]))
            for a in (0, 1)
            for r in range(R)
            for t in range(n_task)
        ],
        columns=["arm", "rep", "armtask", "task", "y"],
    )
    frame["ref"] = (frame["arm"] == 0).astype(float)
    vc = {"task": "0 + C(task)", "armtask": "0 + C(armtask)", "rep": "0 + C(rep)"}
    model = smf.mixedlm("y ~ ref", frame, groups=np.ones(len(frame)), re_formula="0", vc_formula=vc)
    fit = model.fit(reml=True)
    vcomp = dict(zip(model.exog_vc.names, fit.vcomp))
    assert min(vcomp.values()) > 0.01  # off the boundary, where REML = ANOVA estimates
    est = difference_estimate(ys[0], ys[1])
    assert est.value == pytest.approx(fit.params["ref"], abs=1e-9)
    assert est.se == pytest.approx(fit.bse["ref"], rel=1e-3)
    assert est.replicate_var == pytest.approx(vcomp["rep"] * 2 / R, rel=1e-3)


def test_no_seed_variance_paired_part_matches_mcnemar_wald():
    """sd_rep = 0: the task part is McNemar's Wald width; the whole interval is at most 1.6x."""
    rng = np.random.default_rng(5)
    y = simulate(rng, [beta_for(0.10, 0.0), BETA_B], 0.0, 200)
    ratio_task, ratio_all = [], []
    for d in y:
        b, c, n = np.sum(d[0] & ~d[1]), np.sum(~d[0] & d[1]), R * T
        wald = 2 * 1.96 * math.sqrt(((b + c) / n - ((b - c) / n) ** 2) / n)
        est = difference_estimate(d[0], d[1])
        lo, hi = t_interval(est)
        ratio_task.append(2 * 1.96 * math.sqrt(est.task_var) / wald)
        ratio_all.append((hi - lo) / wald)
    assert np.mean(ratio_task) == pytest.approx(1.0, abs=0.03)  # measured 1.009
    # the price of not knowing, from 3 seeds, that seeds do not matter (measured 1.43)
    assert 1.0 < np.mean(ratio_all) < 1.6


# ---- simulated designs with a known effect ----


def test_recovers_a_ten_point_effect():
    rng = np.random.default_rng(11)
    y = simulate(rng, [beta_for(0.10, 0.3), BETA_B], 0.3, 1)[0]
    est = difference_estimate(y[0], y[1])
    lo, hi = t_interval(est)
    assert lo < 0.10 < hi
    assert est.value == pytest.approx(0.10, abs=2 * est.se)


@pytest.mark.parametrize("sd_rep", [0.3, 0.6])
def test_interval_coverage(sd_rep):
    """200 designs: the t intervals cover the true difference and rate about 95% of the time."""
    rng = np.random.default_rng(int(sd_rep * 10))
    delta = 0.10
    y = simulate(rng, [beta_for(delta, sd_rep), BETA_B], sd_rep, 200)
    true_a = population_rate(beta_for(delta, sd_rep), sd_rep)
    hits = np.zeros(4)
    for s, d in enumerate(y):
        lo, hi = t_interval(difference_estimate(d[0], d[1]))
        lo_a, hi_a = t_interval(rate_estimate(d[0]))
        boot = hierarchical_bootstrap([d[0], d[1]], n_resamples=400, seed=s)
        blo, bhi = percentile_interval(boot[:, 0] - boot[:, 1])
        blo_a, bhi_a = percentile_interval(boot[:, 0])
        hits += [
            lo <= delta <= hi,
            lo_a <= true_a <= hi_a,
            blo <= delta <= bhi,
            blo_a <= true_a <= bhi_a,
        ]
    coverage = hits / len(y)
    # measured, difference / rate: sd 0.3: t 0.955 / 0.945, bootstrap 0.935 / 0.915;
    # sd 0.6: t 0.935 / 0.925, bootstrap 0.845 / 0.855
    assert 0.88 <= coverage[0] <= 0.99
    assert 0.88 <= coverage[1] <= 0.99
    if sd_rep == 0.6:  # seeds dominate: the bootstrap's (R - 1) / R shrinkage shows
        assert coverage[3] < 0.92 and coverage[3] < coverage[1]


def _null_p_values(rng, sd_rep: float, n: int) -> np.ndarray:
    """p-values of n simulated designs with no effect."""
    y = simulate(rng, [BETA_B, BETA_B], sd_rep, n)
    return np.array([t_p_value(difference_estimate(d[0], d[1])) for d in y])


def test_false_positive_rate_with_seed_variance():
    p = _null_p_values(np.random.default_rng(21), 0.3, 2000)
    # measured 0.050, 0.189, median 0.50
    assert 0.02 <= np.mean(p < 0.05) <= 0.07
    assert 0.15 <= np.mean(p < 0.20) <= 0.25
    assert 0.4 <= np.median(p) <= 0.6


def test_false_positive_rate_without_seed_variance_is_at_most_nominal():
    p = _null_p_values(np.random.default_rng(22), 0.0, 1000)
    assert np.mean(p < 0.05) <= 0.065  # measured 0.018: conservative on the boundary


def test_power_at_the_detectable_difference():
    """The mean MDE of no-effect designs, simulated as the effect, is found 70-90% of the time."""
    rng = np.random.default_rng(31)
    null = simulate(rng, [BETA_B, BETA_B], 0.3, 400)
    mde = np.mean([detectable_difference(difference_estimate(d[0], d[1])) for d in null])
    assert 0.10 < mde < 0.25  # about 17 points with 3 seeds of ~6 points spread
    y = simulate(rng, [beta_for(mde, 0.3), BETA_B], 0.3, 400)
    power = np.mean([t_p_value(difference_estimate(d[0], d[1])) < 0.05 for d in y])
    assert 0.70 <= power <= 0.90  # measured 0.81 at an MDE of 16.9 points


# ---- the bootstrap ----


def test_bootstrap_is_seeded_and_paired():
    rng = np.random.default_rng(41)
    row = rng.random(50) < 0.5
    y = np.repeat(row[None, :], 3, axis=0)  # identical replicates
    boot = hierarchical_bootstrap([y, y], n_resamples=300, seed=7)
    assert np.array_equal(boot, hierarchical_bootstrap([y, y], n_resamples=300, seed=7))
    assert np.array_equal(boot[:, 0], boot[:, 1])  # tasks are drawn once for both arms
    p = row.mean()
    assert np.var(hierarchical_bootstrap([y], 4000, 1)) == pytest.approx(p * (1 - p) / 50, rel=0.1)


def test_bootstrap_resamples_replicates():
    y = np.repeat(np.array([[1], [0], [0], [1], [1]], dtype=float), 20, axis=1)
    boot = hierarchical_bootstrap([y], 4000, 2)
    assert np.var(boot) == pytest.approx(np.var([1, 0, 0, 1, 1]) / 5, rel=0.1)


# ---- the metrics document and the report ----


@pytest.fixture(scope="module")
def design():
    rng = np.random.default_rng(51)
    betas = [beta_for(0.10, 0.3), BETA_B, BETA_B + 0.3, beta_for(0.12, 0.3)]
    y = simulate(rng, betas, 0.3, 1)[0]
    names = ("reach", "heuristic", "nodstb", "calibrated")
    bins = {f"t{t:03d}": ("hard", "medium", "easy", None)[t % 4] for t in range(T)}
    return as_outcomes(y, names), bins, y


def test_document_fields_and_values(design):
    outcomes, bins, y = design
    start = time.perf_counter()
    doc = replicate_metrics(outcomes, bins, "reach")
    assert time.perf_counter() - start < 1.0  # 4 arms x 3 replicates x 300 tasks, 2000 resamples
    json.dumps(doc, allow_nan=False)
    assert doc["n_tasks"] == T and doc["n_resamples"] == 2000
    assert doc["tasks_by_difficulty"] == {"hard": 75, "medium": 75, "easy": 75, "unbinned": 75}
    assert set(doc["methods"]) == {"interval", "p_value", "bootstrap", "detectable"}
    reach = doc["arms"]["reach"]
    assert reach["replicates"] == R
    assert reach["per_replicate"]["r1"] == {
        "successes": int(y[0, 1].sum()),
        "n": T,
        "success_pct": 100 * y[0, 1].mean(),
    }
    assert reach["success_pct"] == pytest.approx(100 * y[0].mean())
    assert reach["interval_pct"][0] < reach["success_pct"] < reach["interval_pct"][1]
    row = doc["comparisons"]["against"]["heuristic"]
    assert row["difference_pct"] == pytest.approx(100 * (y[0].mean() - y[1].mean()))
    assert set(COMPARISON_KEYS) <= set(row)
    assert row["interval_pct"][0] < row["difference_pct"] < row["interval_pct"][1]
    hard = [t % 4 == 0 for t in range(T)]
    h = row["by_difficulty"]["hard"]
    assert h["n_tasks"] == 75
    assert h["difference_pct"] == pytest.approx(100 * (y[0][:, hard].mean() - y[1][:, hard].mean()))
    assert set(row["by_difficulty"]) == {"hard", "medium", "easy"}
    assert "reach" not in doc["comparisons"]["against"]
    assert doc == replicate_metrics(outcomes, bins, "reach")  # seeded


def test_empty_bin_has_no_numbers(design):
    outcomes, _, _ = design
    doc = replicate_metrics(outcomes, None, "reach")
    row = doc["comparisons"]["against"]["nodstb"]["by_difficulty"]["hard"]
    assert row == {"n_tasks": 0} | dict.fromkeys(COMPARISON_KEYS)
    assert doc["tasks_by_difficulty"]["unbinned"] == T
    assert "| reach − nodstb | hard | 0 | – | – | – | – | – |" in replicate_report(doc)


def test_report_tables(design):
    outcomes, bins, _ = design
    doc = replicate_metrics(outcomes, bins, "reach", n_resamples=200)
    text = replicate_report(doc)
    for arm in ("reach", "heuristic", "nodstb", "calibrated"):
        assert f"| {arm} | 3 | {doc['arms'][arm]['success_pct']:.1f} [" in text
    row = doc["comparisons"]["against"]["heuristic"]
    assert f"| reach − heuristic | {ALL} | 300 | {row['difference_pct']:+.1f} [" in text
    assert text.count("| reach − ") == 3 * 4
    assert "detectable at 80% power" in text and "Satterthwaite" in text and "Owen 2007" in text
    with pytest.raises(ValueError, match="reachnav.replicates"):
        replicate_report({"format": "reachnav.metrics"})


# ---- validation ----


def _tiny(reps=2, tasks=("t0", "t1", "t2")) -> dict:
    return {f"r{r}": {t: (r + i) % 2 == 0 for i, t in enumerate(tasks)} for r in range(reps)}


@pytest.mark.parametrize(
    "outcomes, reference, match",
    [
        ({}, "a", "no arms"),
        ({"a": _tiny(1), "b": _tiny()}, "a", "1 replicate"),
        ({"a": _tiny(), "b": _tiny(tasks=("t0", "t1", "t9"))}, "a", "same tasks"),
        ({"a": _tiny(), "b": _tiny()}, "c", "reference arm 'c'"),
        ({"a": _tiny(tasks=("t0",)), "b": _tiny(tasks=("t0",))}, "a", "1 task"),
        (
            {"a": _tiny(), "b": {"r0": {"t0": 1, "t1": 0, "t2": 2}, "r1": _tiny()["r1"]}},
            "a",
            "bool",
        ),
        (
            {"a": _tiny(), "b": {"r0": {"t0": 0.5, "t1": 0, "t2": 1}, "r1": _tiny()["r1"]}},
            "a",
            "bool",
        ),
    ],
)
def test_rejects_bad_outcomes(outcomes, reference, match):
    with pytest.raises(ValueError, match=match):
        replicate_metrics(outcomes, None, reference)


def test_rejects_bad_bins_and_levels():
    outcomes = {"a": _tiny(), "b": _tiny()}
    with pytest.raises(ValueError, match="unknown difficulty bin"):
        replicate_metrics(outcomes, {"t0": "brutal"}, "a")
    for kwargs in ({"confidence": 1.0}, {"power": 0.0}, {"n_resamples": 0}):
        with pytest.raises(ValueError):
            replicate_metrics(outcomes, None, "a", **kwargs)


def test_matrices_are_sorted_and_accept_01():
    tasks, m = outcome_matrices({"a": {"r1": {"t1": 1, "t0": 0}, "r0": {"t0": True, "t1": False}}})
    assert tasks == ["t0", "t1"]
    ids, y = m["a"]
    assert ids == ["r0", "r1"] and y.tolist() == [[1.0, 0.0], [0.0, 1.0]]
