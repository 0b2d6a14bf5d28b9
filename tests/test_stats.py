"""The study's statistics (trifinger_mj.stats) against scipy's t-tests and on synthetic data with a known answer."""

import math

import numpy as np
import pytest
from scipy import stats as scipy_stats

from trifinger_mj import stats

pytestmark = pytest.mark.unit

A = [0.61, 0.55, 0.70, 0.48, 0.66]
B = [0.42, 0.51, 0.30, 0.47, 0.39]


def test_welch_matches_scipy():
    result = stats.welch(A, B)
    reference = scipy_stats.ttest_ind(A, B, equal_var=False)
    interval = reference.confidence_interval(0.95)
    assert result.effect == pytest.approx(np.mean(A) - np.mean(B))
    assert result.p == pytest.approx(reference.pvalue)
    assert result.df == pytest.approx(reference.df)
    assert (result.low, result.high) == pytest.approx((interval.low, interval.high))


def test_paired_matches_scipy():
    result = stats.paired(A, B)
    reference = scipy_stats.ttest_rel(A, B)
    interval = reference.confidence_interval(0.95)
    assert result.test == "paired" and result.df == 4
    assert result.p == pytest.approx(reference.pvalue)
    assert (result.low, result.high) == pytest.approx((interval.low, interval.high))
    with pytest.raises(ValueError, match="as many values"):
        stats.paired(A, B[:3])


def test_one_sample_matches_scipy():
    result = stats.one_sample(A)
    reference = scipy_stats.ttest_1samp(A, 0.0)
    assert result.p == pytest.approx(reference.pvalue)
    assert (result.low, result.high) == pytest.approx(tuple(reference.confidence_interval(0.95)))


def test_degenerate_groups():
    flat = stats.welch([0.2, 0.2, 0.2], [0.1, 0.1])  # no spread at all: a floor or a cap, no interval
    assert flat.effect == pytest.approx(0.1) and math.isnan(flat.low) and math.isnan(flat.p)
    one_seed = stats.welch([0.5], [0.1, 0.3])  # one seed: no interval rather than a false one
    assert one_seed.effect == pytest.approx(0.3) and math.isnan(one_seed.low) and math.isnan(one_seed.p)


@pytest.mark.parametrize("method, sd_b, correlation", [(stats.welch, 1.0, 0.0), (stats.welch, 3.0, 0.0),
                                                       (stats.paired, 2.0, 0.6)])
def test_intervals_cover_at_n5(method, sd_b, correlation):
    """Normal data, 5 seeds against 5: the nominal 95 % intervals hold the true effect at least 93 % of the time."""
    share = stats.coverage(method, 5, 5, sd_a=1.0, sd_b=sd_b, effect=0.4, correlation=correlation, trials=4000)
    assert 0.93 <= share <= 0.97


def test_coverage_catches_a_percentile_bootstrap_at_n3():
    """The simulation is sharp enough to fail a method that is too narrow: a percentile bootstrap of 3 vs 3."""
    rng = np.random.default_rng(0)

    def bootstrap(a, b):  # both groups resampled, the 2.5 and 97.5 percentiles of the difference of means
        diffs = (a[rng.integers(0, len(a), (400, len(a)))].mean(1) - b[rng.integers(0, len(b), (400, len(b)))].mean(1))
        low, high = np.percentile(diffs, [2.5, 97.5])
        return stats.Comparison("bootstrap", a.mean() - b.mean(), low, high, *[float("nan")] * 4, 3, 3, 0.0, 0.0)

    assert stats.coverage(bootstrap, 3, 3, trials=600) < 0.9


def test_detectable_effect_has_its_power():
    """A true effect of the reported detectable size is found significant about POWER of the time."""
    rng = np.random.default_rng(1)
    design = stats.welch(*(x / x.std(ddof=1) for x in (rng.standard_normal(5), rng.standard_normal(5))))
    found = [stats.welch(rng.standard_normal(5) + design.detectable, rng.standard_normal(5)).p < 0.05
             for _ in range(4000)]
    assert 0.72 <= np.mean(found) <= 0.88
