"""The statistics of a study's report against their definitions and published values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from sil.study.statistics import (
    EXACT_MAX_PAIRS,
    hodges_lehmann,
    paired_difference,
    paired_values,
    quantile,
    signed_rank_null_cdf,
    signed_rank_order_index,
    summarize,
    wilcoxon_signed_rank,
    wilson_interval,
)

#: Newcombe (1998), "Two-sided confidence intervals for the single proportion", Stat. Med. 17,
#: Table I, method 3 (Wilson score, no continuity correction), 95 %.
NEWCOMBE_TABLE_I = [
    ((81, 263), (0.2553, 0.3662)),
    ((15, 148), (0.0624, 0.1605)),
    ((0, 20), (0.0, 0.1611)),
    ((1, 29), (0.0061, 0.1718)),
]


@pytest.mark.parametrize(("counts", "published"), NEWCOMBE_TABLE_I)
def test_wilson_interval_matches_newcombe_table_i(counts: tuple[int, int],
                                                  published: tuple[float, float]) -> None:
    low, high = wilson_interval(*counts)
    assert round(low, 4) == published[0]
    assert round(high, 4) == published[1]


def test_wilson_interval_by_hand_for_one_success_of_one() -> None:
    """k = n = 1, z = 1.959964: centre (1 + z^2/2) / (1 + z^2), half z / (1 + z^2) * z / 2."""
    z = 1.959963984540054
    centre = (1 + z * z / 2) / (1 + z * z)
    half = z / (1 + z * z) * math.sqrt(z * z / 4)
    assert wilson_interval(1, 1) == (pytest.approx(centre - half, abs=1e-12), 1.0)
    assert wilson_interval(1, 1)[0] == pytest.approx(0.2065, abs=1e-4)


@pytest.mark.parametrize("n", [1, 2, 7, 50, 300, 10_000])
def test_wilson_interval_edges_and_mirror(n: int) -> None:
    for k in range(0, n + 1, max(1, n // 20)):
        low, high = wilson_interval(k, n)
        assert 0.0 <= low <= k / n <= high <= 1.0
        mirror = wilson_interval(n - k, n)
        assert mirror[0] == pytest.approx(1.0 - high, abs=1e-12)
        assert mirror[1] == pytest.approx(1.0 - low, abs=1e-12)
    assert wilson_interval(0, n)[0] == 0.0
    assert wilson_interval(n, n)[1] == 1.0


def test_wilson_interval_widens_with_the_confidence() -> None:
    narrow, wide = wilson_interval(30, 100, 0.80), wilson_interval(30, 100, 0.99)
    assert wide[0] < narrow[0] < 0.3 < narrow[1] < wide[1]


@pytest.mark.parametrize(("k", "n", "confidence"), [(-1, 5, 0.95), (6, 5, 0.95), (0, 0, 0.95),
                                                    (1, 5, 1.0), (1, 5, 0.0)])
def test_wilson_interval_refuses_what_is_not_a_proportion(k: int, n: int,
                                                          confidence: float) -> None:
    with pytest.raises(ValueError, match=r"^[^\n]+$"):
        wilson_interval(k, n, confidence)


def test_quantiles_are_numpys_linear_definition_over_the_finite_values() -> None:
    values = [4.0, 1.0, math.nan, 3.0, 2.0, math.inf]
    assert quantile(values, 0.5) == 2.5               # (2 + 3) / 2
    assert quantile(values, 0.95) == pytest.approx(3.85)  # h = 3 * 0.95: x_3 + 0.85 (x_4 - x_3)
    assert math.isnan(quantile([math.nan], 0.5))
    summary = summarize(values)
    assert (summary.n, summary.excluded, summary.median, summary.max) == (4, 2, 2.5, 4.0)


def test_signed_rank_null_distribution_by_hand_and_hollander_wolfe() -> None:
    # n = 3: the 8 sign patterns give T+ = 0, 1, 2, 3, 3, 4, 5, 6.
    assert signed_rank_null_cdf(3) * 8 == pytest.approx([1, 2, 3, 5, 6, 7, 8])
    cdf = signed_rank_null_cdf(10)
    assert cdf[-1] == pytest.approx(1.0)
    # Hollander & Wolfe's table: n = 10, P(T+ >= 47) = P(T+ <= 8) = 25 / 1024 = 0.024.
    assert cdf[8] == 25 / 1024 and cdf[9] == 33 / 1024
    assert signed_rank_order_index(10) == 9
    assert signed_rank_order_index(6) == 1   # P(T+ <= 0) = 1/64 <= 0.025
    assert signed_rank_order_index(5) == 0   # P(T+ <= 0) = 1/32 > 0.025: no 95 % interval


def test_the_normal_approximation_beyond_the_exact_range_is_close() -> None:
    n = EXACT_MAX_PAIRS + 1
    exact = int(np.searchsorted(signed_rank_null_cdf(n), 0.025 * (1 + 1e-9), side="right"))
    sd = math.sqrt(n * (n + 1) * (2 * n + 1) / 24.0)
    assert abs(signed_rank_order_index(n) - exact) <= 0.01 * sd


def test_hodges_lehmann_by_hand() -> None:
    """d = -2, 1, 3, 4, 6, 8: the 21 Walsh averages sorted are -2, -0.5, 0.5, 1, 1, 2, 2, 2.5,
    3, 3, 3.5, 3.5, 4, 4.5, 4.5, 5, 5.5, 6, 6, 7, 8; the median (11th) is 3.5; with 6 pairs
    k = 1, so the 95 % interval is the smallest and largest, [-2, 8]."""
    assert hodges_lehmann([-2, 1, 3, 4, 6, 8]) == (3.5, -2.0, 8.0)


def test_hodges_lehmann_interval_of_one_to_ten() -> None:
    """d = 1 .. 10: the Walsh sums i + j (i <= j) are 2, 3, 4, 4, 5, 5, 6, 6, 6 ... so the 9th
    smallest average is 3 and, by symmetry about 5.5, the 9th largest (W_(47)) is 8."""
    assert hodges_lehmann(np.arange(1.0, 11.0)) == (5.5, 3.0, 8.0)


def test_hodges_lehmann_interval_inverts_scipys_exact_signed_rank_test() -> None:
    """The interval holds exactly the shifts the exact two-sided test does not reject at 5 %."""
    d = np.random.default_rng(3).normal(0.4, 1.0, 12)
    _, low, high = hodges_lehmann(d)
    eps = 1e-9
    for theta, rejected in ((low - eps, True), (low + eps, False), (high - eps, False),
                            (high + eps, True)):
        p = stats.wilcoxon(d - theta, method="exact").pvalue
        assert bool(p <= 0.05) is rejected, (theta, p)


def test_wilcoxon_p_is_scipys_exact_small_sample_value() -> None:
    """Ranks 1 .. 10 with only rank 8 positive: T+ = 8, exact p = 2 * 25 / 1024."""
    d = -np.arange(1.0, 11.0)
    d[7] = 8.0
    statistic, p, zeros, method = wilcoxon_signed_rank(d)
    assert (statistic, method, zeros) == (8.0, "exact", 0)
    assert p == pytest.approx(50 / 1024, rel=1e-12)
    assert p == stats.wilcoxon(d, method="exact").pvalue


def test_wilcoxon_drops_and_counts_zeros() -> None:
    d = np.array([0.0, 0.0, -1.0, -2.0, -3.0, -4.0, -5.0, -6.0])
    statistic, p, zeros, _ = wilcoxon_signed_rank(d)
    assert zeros == 2 and statistic == 0.0
    assert p == pytest.approx(2 / 64)  # the 6 nonzero all negative: 2 P(T+ = 0), n = 6
    assert wilcoxon_signed_rank(np.zeros(9)) == (0.0, 1.0, 9, "all differences zero")


def test_paired_values_exclude_and_count_missing_figures() -> None:
    first = {0: 1.0, 1: math.nan, 2: 3.0, 3: 4.0, 5: 9.0}
    second = {0: 0.5, 1: 1.0, 2: math.inf, 3: 3.0, 4: 7.0}
    a, b, excluded, unpaired = paired_values(first, second)
    assert a.tolist() == [1.0, 4.0] and b.tolist() == [0.5, 3.0]
    assert (excluded, unpaired) == (2, 2)  # samples 1 and 2; samples 4 and 5


def test_paired_difference_of_a_constant_shift() -> None:
    rng = np.random.default_rng(1)
    base = rng.lognormal(-2.0, 0.5, 60)
    first = {s: float(v) for s, v in enumerate(base)}
    second = {s: float(v + 0.1 + rng.normal(0.0, 0.01)) for s, v in enumerate(base)}
    diff = paired_difference(first, second)
    assert diff.pairs == 60 and diff.low < -0.1 < diff.high < 0.0
    assert diff.estimate == pytest.approx(-0.1, abs=0.005)
    assert diff.p_value < 1e-6 and diff.method == "normal approximation"


def test_paired_difference_without_pairs() -> None:
    diff = paired_difference({0: math.nan}, {0: 1.0, 1: 2.0})
    assert (diff.pairs, diff.excluded, diff.unpaired) == (0, 1, 1)
    assert math.isnan(diff.estimate) and math.isnan(diff.p_value)
