"""The statistics of a robustness study (pure NumPy / SciPy, no I/O).

Definitions
-----------
Wilson score interval
    For ``k`` successes of ``n`` trials, ``p = k / n`` and ``z`` the standard normal quantile of
    ``1 - (1 - confidence) / 2``: the interval ``(c - h, c + h)`` with
    ``c = (p + z**2 / (2 n)) / (1 + z**2 / n)`` and
    ``h = z / (1 + z**2 / n) * sqrt(p (1 - p) / n + z**2 / (4 n**2))``; it stays within
    ``[0, 1]`` (0 at ``k = 0``, 1 at ``k = n``).  E. B. Wilson, "Probable inference, the law of
    succession, and statistical inference", JASA 22 (1927) 209-212; R. G. Newcombe, "Two-sided
    confidence intervals for the single proportion", Stat. Med. 17 (1998) 857-872, method 3.
Quantile
    NumPy's default (``method="linear"``, definition 7 of R. J. Hyndman and Y. Fan, "Sample
    quantiles in statistical packages", Am. Stat. 50 (1996) 361-365): the ``q`` quantile of the
    sorted ``x_1 .. x_n`` is ``x_j + g (x_{j+1} - x_j)`` with ``h = (n - 1) q``, ``j = floor(h)
    + 1``, ``g = h - floor(h)``.  The median is ``q = 0.5``, p95 ``q = 0.95``.
Paired difference (Hodges-Lehmann)
    Over the ``n`` samples both controllers flew with a finite figure, ``d_i = a_i - b_i``.  The
    estimate is the median of the ``M = n (n + 1) / 2`` Walsh averages ``(d_i + d_j) / 2``,
    ``i <= j`` (the pseudo-median of the differences: the median difference when they are
    symmetric).  Its distribution-free confidence interval is ``[W_(k), W_(M + 1 - k)]`` of the
    sorted Walsh averages, ``k - 1`` the largest value ``t`` with ``P(T+ <= t) <= (1 -
    confidence) / 2`` under the null distribution of the Wilcoxon signed-rank statistic ``T+``
    (exact up to :data:`EXACT_MAX_PAIRS` pairs, its normal approximation beyond); unbounded
    (``-inf, inf``) when even ``k = 1`` is too wide a tail (5 pairs or fewer at 95 %).
    J. L. Hodges and E. L. Lehmann, "Estimates of location based on rank tests", Ann. Math.
    Stat. 34 (1963) 598-611; M. Hollander, D. A. Wolfe and E. Chicken, *Nonparametric
    Statistical Methods*, 3rd ed. (2014), section 3.3 (e.g. n = 10 at 95 %: ``k = 9``).
    It is deterministic (no resampling) and is the interval the signed-rank test inverts, so the
    two agree on what they call a difference.  The exact coverage assumes no ties; tied or zero
    differences keep their Walsh averages (the interval is then approximate).
Wilcoxon signed-rank test
    ``scipy.stats.wilcoxon`` on the differences, two-sided (H0: the differences are symmetric
    about zero), zeros discarded first (``zero_method="wilcox"``, Wilcoxon 1945; their number is
    reported), ties in ``|d|`` given their average rank, no continuity correction, and SciPy's
    ``method="auto"``: the exact null distribution for at most 50 nonzero differences without
    ties, an exhaustive permutation for at most 13 with ties, else the normal approximation
    (its variance corrected for ties).  All differences zero: ``p = 1``.  F. Wilcoxon,
    "Individual comparisons by ranking methods", Biometrics Bull. 1 (1945) 80-83.
Excluded pairs
    A sample whose figure is NaN (or infinite) for either controller is excluded from the pair
    and counted; a sample only one controller flew is counted as unpaired.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = [
    "EXACT_MAX_PAIRS",
    "PairedDifference",
    "Summary",
    "hodges_lehmann",
    "paired_difference",
    "paired_values",
    "quantile",
    "signed_rank_null_cdf",
    "signed_rank_order_index",
    "summarize",
    "wilcoxon_signed_rank",
    "wilson_interval",
]

#: Up to this many pairs the Hodges-Lehmann interval uses the exact null distribution of T+.
EXACT_MAX_PAIRS = 500


def _normal_quantile(confidence: float) -> float:
    """``z`` of a two-sided ``confidence`` interval (e.g. 1.959964 at 0.95)."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be > 0 and < 1, got {confidence}")
    return float(stats.norm.ppf(1.0 - (1.0 - confidence) / 2.0))


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of ``k`` successes in ``n`` trials (module docstring).

    Parameters
    ----------
    k, n : int
        ``0 <= k <= n``, ``n >= 1``.
    confidence : float
        In ``(0, 1)``.

    Returns
    -------
    (float, float)
        Lower and upper bound, within ``[0, 1]``.

    Raises
    ------
    ValueError
        ``n < 1``, ``k`` outside ``[0, n]`` or ``confidence`` outside ``(0, 1)``.
    """
    if n < 1 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n and n >= 1, got k={k}, n={n}")
    z = _normal_quantile(confidence)
    p = k / n
    scale = 1.0 + z * z / n
    centre = (p + z * z / (2.0 * n)) / scale
    half = z / scale * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n))
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return low, high


def _finite(values: Sequence[float] | np.ndarray) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    return array[np.isfinite(array)]


def quantile(values: Sequence[float] | np.ndarray, q: float) -> float:
    """The ``q`` quantile of the finite ``values``, NumPy's linear definition (module
    docstring); NaN when none is finite."""
    finite = _finite(values)
    return float(np.quantile(finite, q)) if finite.size else math.nan


@dataclass(frozen=True)
class Summary:
    """Median, p95 and maximum of the finite values; ``excluded`` counts the others."""

    n: int
    excluded: int
    median: float
    p95: float
    max: float


def summarize(values: Sequence[float] | np.ndarray) -> Summary:
    """The :class:`Summary` of ``values`` (NaN figures when none is finite)."""
    array = np.asarray(values, dtype=float)
    finite = _finite(array)
    top = float(finite.max()) if finite.size else math.nan
    return Summary(int(finite.size), int(array.size - finite.size), quantile(finite, 0.5),
                   quantile(finite, 0.95), top)


def paired_values(first: Mapping[int, float], second: Mapping[int, float]
                  ) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The figures of the samples both controllers flew, each finite for both.

    Parameters
    ----------
    first, second : mapping of sample -> figure

    Returns
    -------
    (ndarray, ndarray, int, int)
        ``first``'s and ``second``'s figures in sample order, the number of common samples
        excluded (a figure NaN or infinite for either), the number of samples only one flew.
    """
    common = sorted(set(first) & set(second))
    unpaired = len(set(first) ^ set(second))
    a = np.array([first[s] for s in common], dtype=float)
    b = np.array([second[s] for s in common], dtype=float)
    keep = np.isfinite(a) & np.isfinite(b)
    return a[keep], b[keep], int((~keep).sum()), unpaired


def signed_rank_null_cdf(n: int) -> np.ndarray:
    """``P(T+ <= t)`` for ``t = 0 .. n (n + 1) / 2``: the exact null distribution of the
    Wilcoxon signed-rank statistic of ``n`` differences (each rank ``1 .. n`` in ``T+`` with
    probability 1/2, independently), by convolution."""
    if n < 0:
        raise ValueError(f"need n >= 0, got {n}")
    pmf = np.zeros(n * (n + 1) // 2 + 1)
    pmf[0] = 1.0
    top = 0
    for rank in range(1, n + 1):
        shifted = pmf[: top + 1].copy()
        pmf[: top + 1] *= 0.5
        pmf[rank: rank + top + 1] += 0.5 * shifted
        top += rank
    return np.cumsum(pmf)


@functools.lru_cache(maxsize=64)
def signed_rank_order_index(n: int, confidence: float = 0.95) -> int:
    """``k`` of the Hodges-Lehmann interval ``[W_(k), W_(M + 1 - k)]`` of ``n`` differences
    (module docstring); 0 when no ``k >= 1`` reaches ``confidence`` (unbounded interval)."""
    z = _normal_quantile(confidence)  # checks confidence
    tail = (1.0 - confidence) / 2.0
    if n <= EXACT_MAX_PAIRS:
        cdf = signed_rank_null_cdf(n)
        # k - 1 = the largest t with P(T+ <= t) <= tail (a relative slack for rounding).
        return int(np.searchsorted(cdf, tail * (1.0 + 1e-9), side="right"))
    mean = n * (n + 1) / 4.0
    sd = math.sqrt(n * (n + 1) * (2 * n + 1) / 24.0)
    return max(0, math.floor(mean - z * sd))


def hodges_lehmann(differences: Sequence[float] | np.ndarray, confidence: float = 0.95
                   ) -> tuple[float, float, float]:
    """The Hodges-Lehmann estimate of the differences and its distribution-free interval.

    It holds the ``n (n + 1) / 2`` Walsh averages in memory: 1 MB at 500 pairs, 100 MB at
    5 000.

    Parameters
    ----------
    differences : array_like
        Finite paired differences (at least one).
    confidence : float

    Returns
    -------
    (float, float, float)
        Estimate, lower and upper bound (``-inf``, ``inf`` when too few pairs).
    """
    d = np.asarray(differences, dtype=float)
    if d.size == 0 or not np.all(np.isfinite(d)):
        raise ValueError("need at least one difference, all finite")
    i, j = np.triu_indices(d.size)
    walsh = (d[i] + d[j]) / 2.0
    estimate = float(np.median(walsh))
    k = signed_rank_order_index(d.size, confidence)
    if k == 0:
        return estimate, -math.inf, math.inf
    low, high = np.partition(walsh, (k - 1, walsh.size - k))[[k - 1, walsh.size - k]]
    return estimate, float(low), float(high)


def _test_method(nonzero: np.ndarray) -> str:
    """Which p-value SciPy's ``method="auto"`` computes for these nonzero differences."""
    ties = np.unique(np.abs(nonzero)).size < nonzero.size
    if not ties and nonzero.size <= 50:
        return "exact"
    if ties and nonzero.size <= 13:
        return "permutation"
    return "normal approximation"


def wilcoxon_signed_rank(differences: Sequence[float] | np.ndarray
                         ) -> tuple[float, float, int, str]:
    """The two-sided Wilcoxon signed-rank test of the differences (module docstring).

    Returns
    -------
    (float, float, int, str)
        The statistic (the smaller rank sum), the p-value, the number of zero differences
        discarded and the method of the p-value.
    """
    d = np.asarray(differences, dtype=float)
    nonzero = d[d != 0.0]
    zeros = int(d.size - nonzero.size)
    if nonzero.size == 0:
        return 0.0, 1.0, zeros, "all differences zero"
    result = stats.wilcoxon(nonzero, zero_method="wilcox", correction=False,
                            alternative="two-sided", method="auto")
    return float(result.statistic), float(result.pvalue), zeros, _test_method(nonzero)


@dataclass(frozen=True)
class PairedDifference:
    """``first - second`` over the paired samples: counts, estimate, interval and test."""

    pairs: int
    excluded: int
    unpaired: int
    estimate: float
    low: float
    high: float
    confidence: float
    median_difference: float
    statistic: float
    p_value: float
    zeros: int
    method: str


def paired_difference(first: Mapping[int, float], second: Mapping[int, float],
                      confidence: float = 0.95) -> PairedDifference:
    """The paired difference ``first - second`` of two controllers' figures per sample.

    Parameters
    ----------
    first, second : mapping of sample -> figure
    confidence : float

    Returns
    -------
    PairedDifference
        With no pair left, NaN figures and ``p_value`` NaN.
    """
    a, b, excluded, unpaired = paired_values(first, second)
    if a.size == 0:
        nan = math.nan
        return PairedDifference(0, excluded, unpaired, nan, nan, nan, confidence, nan, nan, nan,
                                0, "no pairs")
    d = a - b
    estimate, low, high = hodges_lehmann(d, confidence)
    statistic, p_value, zeros, method = wilcoxon_signed_rank(d)
    return PairedDifference(int(d.size), excluded, unpaired, estimate, low, high, confidence,
                            float(np.median(d)), statistic, p_value, zeros, method)
