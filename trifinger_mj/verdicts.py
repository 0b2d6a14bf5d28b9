"""Verdicts that the agents, not the design, decide: multiplicity corrections, margins that leave headroom,
one-sided rules for "better", "not worse", "matches" and "no gain" on an interval, time to threshold with
censoring, drops at a curriculum switch net of the learning trend, and the coverage checks behind them.

Each rule reads a confidence interval (low, high) of an effect a - b (positive: a better) against a margin m:
a claim is only refuted by an interval that rules it out, on the side where it could be wrong.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import integrate
from scipy import stats as scipy_stats

from trifinger_mj import stats
from trifinger_mj.stats import CONFIDENCE, Comparison

AGREES, DISAGREES, INCONCLUSIVE = "agrees", "disagrees", "inconclusive"


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (family-wise error): the i-th smallest of m p-values times m - i + 1,
    made monotone and capped at 1. NaN entries stay NaN and do not count in the family."""
    p, finite = _checked(pvalues)
    order = finite[np.argsort(p[finite], kind="stable")]
    steps = p[order] * (len(order) - np.arange(len(order)))
    p[order] = np.minimum(np.maximum.accumulate(steps), 1.0)
    return p.tolist()


def benjamini_hochberg(pvalues: Sequence[float]) -> list[float]:
    """Benjamini-Hochberg adjusted p-values (false discovery rate): the i-th smallest of m p-values times m / i,
    made monotone from the largest down and capped at 1. NaN entries stay NaN and do not count in the family."""
    p, finite = _checked(pvalues)
    order = finite[np.argsort(p[finite], kind="stable")][::-1]
    steps = p[order] * len(order) / np.arange(len(order), 0, -1)
    p[order] = np.minimum(np.minimum.accumulate(steps), 1.0)
    return p.tolist()


def _checked(pvalues: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(pvalues, float).copy()
    finite = np.flatnonzero(~np.isnan(p))
    if ((p[finite] < 0) | (p[finite] > 1)).any():
        raise ValueError(f"p-values must lie in [0, 1] (or be NaN), got {p[finite][(p[finite] < 0) | (p[finite] > 1)]}")
    return p, finite


def headroom_margin(baseline: float, fraction: float, floor: float = 0.0) -> float:
    """The margin on a success-rate scale [0, 1]: `fraction` of the baseline's headroom to the nearer bound,
    at least `floor`. A margin must leave room for the outcome: at a baseline of 0.975 no agent can gain
    more than 0.025, so a margin of 20 % of the mean (0.195) would refute every "better" by construction."""
    if not 0.0 <= baseline <= 1.0:
        raise ValueError(f"baseline={baseline!r} must be a success rate in [0, 1]")
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction={fraction!r} must lie in (0, 1]")
    return max(floor, fraction * min(baseline, 1.0 - baseline))


def better(low: float, high: float, margin: float) -> str:
    """a beats b: agrees if the interval lies above 0; disagrees if it lies below m and does not lie above 0."""
    return _verdict(low, high, margin, low > 0, high < margin and low <= 0)


def no_gain(low: float, high: float, margin: float) -> str:
    """a gains nothing over b, the mirror of `better`: agrees if below m and not above 0; disagrees if above 0.

    An interval inside (0, m) shows a real gain smaller than the margin: a gain, so `better` agrees and
    `no_gain` disagrees (report its size beside the verdict)."""
    return _verdict(low, high, margin, high < margin and low <= 0, low > 0)


def not_worse(low: float, high: float, margin: float) -> str:
    """Non-inferiority: agrees if the interval lies above -m; disagrees if it lies below -m."""
    return _verdict(low, high, margin, low > -margin, high < -margin)


def matches(low: float, high: float, margin: float) -> str:
    """Equivalence: agrees if the interval lies inside (-m, m); disagrees if it lies wholly outside it."""
    return _verdict(low, high, margin, -margin < low and high < margin, low >= margin or high <= -margin)


def _verdict(low: float, high: float, margin: float, agrees: bool, disagrees: bool) -> str:
    if not margin > 0 or not math.isfinite(margin):
        raise ValueError(f"margin={margin!r} must be a positive number")
    if low > high:
        raise ValueError(f"the interval's low={low!r} lies above its high={high!r}")
    if agrees and disagrees:  # the rules' two conditions are disjoint; tests/test_verdicts.py checks a grid
        raise ValueError(f"a rule both agrees and disagrees on ({low!r}, {high!r}) at margin {margin!r}")
    return AGREES if agrees else DISAGREES if disagrees else INCONCLUSIVE  # NaN bounds fail every comparison


RULES: dict[str, Callable[[float, float, float], str]] = {
    "better": better, "no_gain": no_gain, "not_worse": not_worse, "matches": matches}


def judge(kind: str, low: float, high: float, margin: float) -> str:
    """The verdict of rule `kind` (a key of RULES) on the interval (low, high) at margin m."""
    if kind not in RULES:
        raise ValueError(f"unknown verdict kind {kind!r}; known: {', '.join(RULES)}")
    return RULES[kind](low, high, margin)


def equivalence_power(se: float, df: float, margin: float, confidence: float = CONFIDENCE,
                      true_effect: float = 0.0) -> float:
    """The probability that a t interval at `confidence` lies inside (-m, m), so `matches` can agree.

    Computed, not simulated: the estimate is normal about `true_effect` with standard deviation `se`, the
    estimated se is se * sqrt(chi2_df / df) independent of it (exact for a one-sample or paired t on normal
    data, Satterthwaite's approximation for Welch); the chance is integrated over the chi-square. Near 0 the
    design can never confirm "matches", and a report must say so rather than read "inconclusive" as a near miss.
    """
    if not (se > 0 and df > 0 and margin > 0):
        raise ValueError(f"se={se!r}, df={df!r} and margin={margin!r} must all be positive")
    critical = float(scipy_stats.t.ppf(0.5 + confidence / 2, df))

    def inside(estimated_se: float) -> float:
        room = margin - critical * estimated_se
        return max(0.0, float(scipy_stats.norm.cdf((room - true_effect) / se)
                              - scipy_stats.norm.cdf((-room - true_effect) / se)))

    if math.isinf(df):
        return inside(se)
    widest = df * (margin / (critical * se)) ** 2  # a larger chi-square gives an interval wider than 2m
    chance, _ = integrate.quad(lambda v: inside(se * math.sqrt(v / df)) * scipy_stats.chi2.pdf(v, df), 0.0, widest,
                               limit=200)
    return min(1.0, chance)


def restricted_mean_time(times: Sequence[float | None], horizon: float) -> float:
    """The mean of min(T, horizon) over seeds, None (or a time past the horizon) for one that never reached."""
    return float(_restricted(times, horizon).mean())


def _restricted(times: Sequence[float | None], horizon: float) -> np.ndarray:
    if not horizon > 0:
        raise ValueError(f"horizon={horizon!r} must be positive")
    values = np.array([horizon if t is None else t for t in times], float)
    if not len(values) or np.isnan(values).any() or (values < 0).any():
        raise ValueError(f"times need one non-negative value (or None) per seed, got {list(times)!r}")
    return np.minimum(values, horizon)


@dataclass(frozen=True)
class RestrictedMeanComparison:
    """Time to threshold in two groups, each seed's time capped at the horizon (censored there if it never
    reached): `difference` is mean(b) - mean(a), the steps a saves (positive: a reaches sooner)."""

    difference: float
    low: float  # the interval of the difference (restricted_mean_interval); NaN too if neither group varies
    high: float
    p: float  # two-sided permutation p for "the groups' times are exchangeable"
    mean_a: float
    mean_b: float
    reached_a: str  # "k/n": seeds that reached the threshold within the horizon
    reached_b: str
    testable: bool  # False when no seed of either group reached: interval and p are NaN


def compare_restricted_mean(a_times: Sequence[float | None], b_times: Sequence[float | None], horizon: float,
                            permutations: int = 20000, seed: int = 0,
                            confidence: float = CONFIDENCE) -> RestrictedMeanComparison:
    """Restricted mean times to threshold of a and b, with restricted_mean_interval's interval and a
    permutation p for their difference."""
    a, b = _restricted(a_times, horizon), _restricted(b_times, horizon)
    reached_a, reached_b = int(_reached(a_times, horizon).sum()), int(_reached(b_times, horizon).sum())
    counts = f"{reached_a}/{len(a)}", f"{reached_b}/{len(b)}"
    if not reached_a and not reached_b:
        nan = float("nan")
        return RestrictedMeanComparison(0.0, nan, nan, nan, float(a.mean()), float(b.mean()), *counts, False)
    low, high = restricted_mean_interval(a_times, b_times, horizon, confidence, seed=seed)
    return RestrictedMeanComparison(float(b.mean() - a.mean()), low, high, _permutation_p(a, b, permutations, seed),
                                    float(a.mean()), float(b.mean()), *counts, True)


def _reached(times: Sequence[float | None], horizon: float) -> np.ndarray:
    return np.array([t is not None and t <= horizon for t in times], bool)


def _permutation_p(a: np.ndarray, b: np.ndarray, permutations: int, seed: int) -> float:
    """Two-sided p of |mean(b) - mean(a)| over every split of the pooled values into groups of a's and b's sizes
    when there are at most `permutations` splits, else over `permutations` random ones, (1 + hits) / (1 + draws)."""
    pooled, observed = np.concatenate([a, b]), abs(b.mean() - a.mean())
    splits = math.comb(len(pooled), len(a))
    if splits <= permutations:
        in_a = np.zeros((splits, len(pooled)), bool)
        for row, chosen in enumerate(itertools.combinations(range(len(pooled)), len(a))):
            in_a[row, list(chosen)] = True
    else:
        first = np.arange(len(pooled)) < len(a)
        in_a = np.random.default_rng(seed).permuted(np.repeat([first], permutations, 0), axis=1)
    differences = (pooled * ~in_a).sum(1) / len(b) - (pooled * in_a).sum(1) / len(a)
    hits = int((np.abs(differences) >= observed * (1 - 1e-9) - 1e-12).sum())  # ties in rounding count as hits
    return hits / splits if splits <= permutations else (1 + hits) / (1 + permutations)


def restricted_mean_interval(a_times: Sequence[float | None], b_times: Sequence[float | None], horizon: float,
                             confidence: float = CONFIDENCE, resamples: int = 2000,
                             seed: int = 0) -> tuple[float, float]:
    """An interval of mean(b) - mean(a) on times capped at the horizon: the hull of Welch's interval and a
    studentized bootstrap's (bootstrap-t, each group resampled on its own), clipped to [-horizon, horizon];
    NaN if neither group varies.

    Why both: capped times are skewed with a mass at the horizon, where Welch's interval alone under-covers
    when one group is fast and the other mostly censored, and the bootstrap-t alone when a group sits at the
    horizon; their hull holds in every scenario simulated (docs/research_log.md, 2026-12-25)."""
    a, b = _restricted(a_times, horizon), _restricted(b_times, horizon)
    welch = stats.welch(b, a, confidence)
    if math.isnan(welch.low):
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    ra, rb = a[rng.integers(0, len(a), (resamples, len(a)))], b[rng.integers(0, len(b), (resamples, len(b)))]
    with np.errstate(divide="ignore", invalid="ignore"):  # a resample without spread: t = +-inf, or 0 at no shift
        t = (rb.mean(1) - ra.mean(1) - welch.effect) / np.sqrt(ra.var(1, ddof=1) / len(a) + rb.var(1, ddof=1) / len(b))
    lower, upper = np.quantile(np.nan_to_num(t, nan=0.0, posinf=np.inf, neginf=-np.inf),
                               [0.5 - confidence / 2, 0.5 + confidence / 2], method="inverted_cdf")
    low, high = min(welch.low, welch.effect - upper * welch.se), max(welch.high, welch.effect - lower * welch.se)
    return float(max(-horizon, low)), float(min(horizon, high))


def logrank(a_times: Sequence[float | None], b_times: Sequence[float | None], horizon: float) -> float:
    """The log-rank test's two-sided p for equal hazards of reaching the threshold, every seed that had not
    reached by the horizon censored there; tied times share the hypergeometric variance. NaN with no events."""
    times = np.concatenate([_restricted(a_times, horizon), _restricted(b_times, horizon)])
    reached = np.concatenate([_reached(a_times, horizon), _reached(b_times, horizon)])
    in_a = np.arange(len(times)) < len(a_times)
    observed_minus_expected = variance = 0.0
    for moment in np.unique(times[reached]):
        at_risk, at_risk_a = (times >= moment).sum(), (in_a & (times >= moment)).sum()
        events, events_a = (reached & (times == moment)).sum(), (reached & in_a & (times == moment)).sum()
        share = at_risk_a / at_risk
        observed_minus_expected += events_a - events * share
        if at_risk > 1:
            variance += events * share * (1 - share) * (at_risk - events) / (at_risk - 1)
    if variance <= 0:
        return float("nan")
    return float(scipy_stats.chi2.sf(observed_minus_expected ** 2 / variance, 1))


def drop_net_of_trend(condition_before: Sequence[float], condition_after: Sequence[float],
                      scratch_before: Sequence[float], scratch_after: Sequence[float]) -> Comparison:
    """The drop at a curriculum switch net of the learning trend (a difference in differences): each
    curriculum seed's drop (before - after, window means) against each from-scratch seed's change over the
    same env-step windows (before - after), by Welch. A rising trend hides a drop; this puts it back."""
    drops = _changes(condition_before, condition_after, "condition")
    trend = _changes(scratch_before, scratch_after, "scratch")
    return stats.welch(drops, trend)


def _changes(before: Sequence[float], after: Sequence[float], name: str) -> np.ndarray:
    if len(before) != len(after):
        raise ValueError(f"{name} needs one window mean before and after per seed, got {len(before)} and {len(after)}")
    return np.asarray(before, float) - np.asarray(after, float)


@dataclass(frozen=True)
class Coverage:
    """The share of simulated experiments whose nominal 95 % interval held the true effect."""

    scenario: str
    n_a: int
    n_b: int  # 0 for a one-sample interval
    trials: int
    coverage: float  # among the trials that gave an interval
    defined: float  # the share of trials that gave one (not testable, no spread: none)
    meant_to_hold: bool  # False: a known limit at this n, shown rather than hidden


Draw = Callable[[np.random.Generator, int], np.ndarray]


def _normal(sd: float, shift: float = 0.0) -> Draw:
    return lambda rng, n: shift + sd * rng.standard_normal(n)


def _bimodal(failed: float, mode: float, spread: float = 0.05) -> Draw:
    return lambda rng, n: np.where(rng.random(n) < failed, 0.0, rng.normal(mode, spread, n))


def _lognormal(median: float, sigma: float) -> Draw:
    return lambda rng, n: np.exp(rng.normal(math.log(median), sigma, n))


def _restricted_lognormal(median: float, sigma: float, horizon: float = 1.0) -> float:
    """E[min(T, horizon)] for a lognormal T: E[T; T < h] + h P(T >= h)."""
    z = (math.log(horizon) - math.log(median)) / sigma
    return median * math.exp(sigma ** 2 / 2) * scipy_stats.norm.cdf(z - sigma) + horizon * scipy_stats.norm.sf(z)


def _welch(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    result = stats.welch(a, b)
    return result.low, result.high


def _one_sample(a: np.ndarray, _: np.ndarray) -> tuple[float, float]:
    result = stats.one_sample(a)
    return result.low, result.high


def _restricted_interval(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    return restricted_mean_interval(list(a), list(b), 1.0)


# (scenario, n_a, n_b, draw a, draw b, true effect, interval, meant to hold); times on a horizon of 1
SCENARIOS = [
    *[("Welch, normal", n, n, _normal(1.0, 0.4), _normal(1.0), 0.4, _welch, True) for n in (5, 10)],
    ("Welch, normal, the small group 2x the spread", 5, 10, _normal(2.0, 0.4), _normal(1.0), 0.4, _welch, True),
    *[("one-sample t, normal", n, 0, _normal(1.0, 0.4), _normal(1.0), 0.4, _one_sample, True) for n in (5, 10)],
    *[("Welch, bimodal: 20 % failed at 0, the rest ~0.8", n, n, _bimodal(0.2, 0.8), _bimodal(0.2, 0.8), 0.0,
       _welch, True) for n in (5, 10)],
    *[("Welch, bimodal in a only (b never fails)", n, n, _bimodal(0.2, 0.8), _bimodal(0.0, 0.8), -0.16, _welch,
       False) for n in (5, 10)],
    *[(f"restricted mean time, lognormal medians {fast} vs {slow} (sigma {sigma})", n, n, _lognormal(fast, sigma),
       _lognormal(slow, sigma), _restricted_lognormal(slow, sigma) - _restricted_lognormal(fast, sigma),
       _restricted_interval, True)
      for fast, slow, sigma in ((0.5, 0.9, 0.5), (0.3, 2.0, 0.8), (1.2, 2.0, 0.5), (1.5, 1.5, 0.5)) for n in (5, 10)],
]


def coverage_table(trials: int = 2000, seed: int = 0) -> list[Coverage]:
    """Coverage of the intervals the verdicts read, by simulation, per scenario of SCENARIOS (fixed seeds).

    Each scenario's `meant_to_hold` says whether its method should reach the nominal coverage; the measured
    table, and the case no interval can hold (failed seeds in one group only), are in docs/research_log.md
    (2026-12-25).
    """
    rows = []
    for index, (scenario, n_a, n_b, draw_a, draw_b, truth, interval, meant) in enumerate(SCENARIOS):
        rng = np.random.default_rng([seed, index])
        bounds = np.array([interval(draw_a(rng, n_a), draw_b(rng, n_b)) for _ in range(trials)])
        defined = ~np.isnan(bounds).any(1)
        held = (bounds[defined, 0] <= truth) & (truth <= bounds[defined, 1])
        rows.append(Coverage(scenario, n_a, n_b, trials, float(held.mean()) if defined.any() else float("nan"),
                             float(defined.mean()), meant))
    return rows
