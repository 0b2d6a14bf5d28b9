"""Comparisons of two groups of seeds that hold at small n: Welch's and paired t intervals, p-values and the
smallest effect a design could have detected.

With 3-10 seeds a group a percentile bootstrap is too narrow (at n = 3 it is the group's [min, max]); the t
intervals are exact for normal data and near it for the bounded, roughly normal per-seed means compared here.
`coverage` simulates a method on normal data, so a test can check the intervals' coverage (tests/test_stats.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats as scipy_stats

CONFIDENCE = 0.95
POWER = 0.8  # the detectable effect: the smallest true effect found significant this often


@dataclass(frozen=True)
class Comparison:
    """The effect of a over b (mean(a) - mean(b), or the mean of paired or single differences)."""

    test: str  # "Welch", "paired" or "one-sample"
    effect: float
    low: float  # the confidence interval of the effect
    high: float
    p: float  # two-sided, for "no effect"
    detectable: float  # the smallest |effect| found significant with probability POWER at this n and spread
    se: float
    df: float
    n_a: int
    n_b: int  # 0 for a one-sample test
    mean_a: float
    mean_b: float


def _from_t(test: str, effect: float, se: float, df: float, n_a: int, n_b: int, mean_a: float, mean_b: float,
            confidence: float, power: float) -> Comparison:
    if not math.isfinite(df) or df <= 0:  # a group of one seed: no spread to judge the effect by
        nan = float("nan")
        return Comparison(test, effect, nan, nan, nan, nan, nan, nan, n_a, n_b, mean_a, mean_b)
    if se < 1e-12:  # every seed alike (up to rounding): at a handful of seeds a floor or a cap, not certainty
        nan = float("nan")
        return Comparison(test, effect, nan, nan, nan, nan, 0.0, df, n_a, n_b, mean_a, mean_b)
    critical = float(scipy_stats.t.ppf(0.5 + confidence / 2, df))
    p = float(2 * scipy_stats.t.sf(abs(effect) / se, df))
    detectable = (critical + float(scipy_stats.t.ppf(power, df))) * se
    return Comparison(test, effect, effect - critical * se, effect + critical * se, p, detectable, se, df, n_a, n_b,
                      mean_a, mean_b)


def welch(a: Sequence[float], b: Sequence[float], confidence: float = CONFIDENCE, power: float = POWER) -> Comparison:
    """Welch's t for mean(a) - mean(b), two independent groups of unequal variance."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or len(b) < 2:
        return _from_t("Welch", float(a.mean() - b.mean()) if len(a) and len(b) else float("nan"), float("nan"),
                       float("nan"), len(a), len(b), _mean(a), _mean(b), confidence, power)
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    se = math.sqrt(va + vb)
    # Welch-Satterthwaite; with both variances zero any df gives the exact effect
    df = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1)) if se else len(a) + len(b) - 2.0
    return _from_t("Welch", float(a.mean() - b.mean()), se, float(df), len(a), len(b), float(a.mean()),
                   float(b.mean()), confidence, power)


def paired(a: Sequence[float], b: Sequence[float], confidence: float = CONFIDENCE, power: float = POWER) -> Comparison:
    """The paired t for a[i] - b[i]: seeds that share something (a source agent, a first curriculum stage)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) != len(b):
        raise ValueError(f"a paired comparison needs as many values in a as in b, got {len(a)} and {len(b)}")
    result = one_sample(a - b, confidence, power)
    return Comparison("paired", result.effect, result.low, result.high, result.p, result.detectable, result.se,
                      result.df, len(a), len(b), _mean(a), _mean(b))


def one_sample(x: Sequence[float], confidence: float = CONFIDENCE, power: float = POWER) -> Comparison:
    """The one-sample t for mean(x) against 0."""
    x = np.asarray(x, float)
    if len(x) < 2:
        return _from_t("one-sample", _mean(x), float("nan"), float("nan"), len(x), 0, _mean(x), 0.0, confidence,
                       power)
    se = float(x.std(ddof=1) / math.sqrt(len(x)))
    return _from_t("one-sample", float(x.mean()), se, len(x) - 1.0, len(x), 0, float(x.mean()), 0.0, confidence, power)


def _mean(x: np.ndarray) -> float:
    return float(x.mean()) if len(x) else float("nan")


def coverage(method: Callable[[np.ndarray, np.ndarray], Comparison], n_a: int, n_b: int, sd_a: float = 1.0,
             sd_b: float = 1.0, effect: float = 0.0, correlation: float = 0.0, trials: int = 10_000,
             seed: int = 0) -> float:
    """The share of `trials` synthetic experiments whose interval holds the true effect: groups of n_a and n_b
    normal values (standard deviations sd_a, sd_b; the pairs correlated by `correlation` where n_a == n_b)."""
    rng = np.random.default_rng(seed)
    hits = 0
    for _ in range(trials):
        shared = rng.standard_normal(max(n_a, n_b))
        a = sd_a * (math.sqrt(correlation) * shared[:n_a] + math.sqrt(1 - correlation) * rng.standard_normal(n_a))
        b = sd_b * (math.sqrt(correlation) * shared[:n_b] + math.sqrt(1 - correlation) * rng.standard_normal(n_b))
        result = method(a + effect, b)
        hits += result.low <= effect <= result.high
    return hits / trials
