"""Wilson intervals against published values; the exact McNemar test against hand-computed sums."""

import math

import pytest
from scipy.stats import binomtest

from pipelines.evaluation.stats import mcnemar_exact, wilson_interval


@pytest.mark.parametrize(
    "k, n, expected",
    [
        (8, 10, (0.4902, 0.9433)),  # Newcombe (1998), Brown, Cai & DasGupta (2001)
        (0, 10, (0.0, 0.2775)),
        (10, 10, (0.7225, 1.0)),
        (1, 1, (0.2065, 1.0)),
        (50, 100, (0.4038, 0.5962)),
    ],
)
def test_wilson_published_values(k, n, expected):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(expected[0], abs=5e-5)
    assert hi == pytest.approx(expected[1], abs=5e-5)


def test_wilson_ends_are_exact():
    assert wilson_interval(0, 10)[0] == 0.0
    assert wilson_interval(10, 10)[1] == 1.0


def test_wilson_empty_is_nan():
    lo, hi = wilson_interval(0, 0)
    assert math.isnan(lo) and math.isnan(hi)


@pytest.mark.parametrize("confidence", [0.8, 0.9, 0.95, 0.99])
@pytest.mark.parametrize("k, n", [(0, 5), (1, 7), (3, 3), (17, 40), (63, 100), (499, 500)])
def test_wilson_matches_scipy_and_is_symmetric(k, n, confidence):
    lo, hi = wilson_interval(k, n, confidence)
    ref = binomtest(k, n).proportion_ci(confidence, method="wilson")
    assert (lo, hi) == pytest.approx((ref.low, ref.high), abs=1e-12)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    lo2, hi2 = wilson_interval(n - k, n, confidence)
    assert (lo, hi) == pytest.approx((1 - hi2, 1 - lo2), abs=1e-12)


def test_wilson_narrows_with_n_and_widens_with_confidence():
    w = [hi - lo for lo, hi in (wilson_interval(n // 2, n) for n in (10, 100, 1000))]
    assert w[0] > w[1] > w[2]
    lo90, hi90 = wilson_interval(8, 10, 0.90)
    lo99, hi99 = wilson_interval(8, 10, 0.99)
    assert lo99 < lo90 and hi99 > hi90


@pytest.mark.parametrize(
    "k, n, confidence",
    [(11, 10, 0.95), (-1, 10, 0.95), (2.5, 10, 0.95), (1, 10, 1.0), (1, 10, 0.0)],
)
def test_wilson_rejects_bad_input(k, n, confidence):
    with pytest.raises(ValueError):
        wilson_interval(k, n, confidence)


@pytest.mark.parametrize(
    "b, c, expected",
    [
        (1, 9, 0.021484375),  # 2 (1 + 10) / 2^10
        (9, 1, 0.021484375),
        (3, 3, 1.0),  # 2 * 42 / 64 > 1
        (0, 5, 0.0625),  # 2 / 2^5
        (0, 1, 1.0),
        (0, 0, 1.0),
        (2, 10, 2 * (1 + 12 + 66) / 2**12),
    ],
)
def test_mcnemar_hand_computed(b, c, expected):
    assert mcnemar_exact(b, c) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("b, c", [(0, 20), (4, 11), (7, 8), (30, 12), (250, 300)])
def test_mcnemar_matches_binomial_test(b, c):
    assert mcnemar_exact(b, c) == pytest.approx(binomtest(b, b + c, 0.5).pvalue, rel=1e-9)


def test_mcnemar_rejects_negative_counts():
    with pytest.raises(ValueError, match="ref_only"):
        mcnemar_exact(-1, 3)
