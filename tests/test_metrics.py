"""Transfer metrics on synthetic curves with known answers, and their t intervals against scipy's."""

import numpy as np
from scipy import stats as scipy_stats
import pytest

from trifinger_mj import metrics

pytestmark = pytest.mark.unit

STEPS = np.arange(1, 101) * 100.0  # 100 episodes of 100 steps


def test_rolling_mean():
    np.testing.assert_allclose(metrics.rolling_mean([1, 2, 3, 4], 2), [1, 1.5, 2.5, 3.5])
    with pytest.raises(ValueError, match="window"):
        metrics.rolling_mean([1.0], 0)


def test_linear_ramp_has_known_metrics():
    values = np.linspace(0.0, 1.0, 100)  # 0 at the first episode, 1 at the last
    assert metrics.jump_start(values, 10) == pytest.approx(np.mean(values[:10]))
    assert metrics.asymptotic(values, 10) == pytest.approx(np.mean(values[-10:]))
    # With no smoothing the ramp reaches 0.5 at episode 50 (index 49.5 -> 50), i.e. step 5100.
    assert metrics.time_to_threshold(STEPS, values, 0.5, 1) == 5100.0
    # Smoothing delays it by half a window.
    assert metrics.time_to_threshold(STEPS, values, 0.5, 11) == 5600.0
    # The area of a ramp from 0 to 1 is one half of the horizon.
    assert metrics.area_under_curve(STEPS, values, 1) == pytest.approx(0.5, abs=0.01)


def test_run_that_never_reaches_the_threshold():
    assert metrics.time_to_threshold(STEPS, np.full(100, 0.3), 0.5, 5) is None


def test_step_curve():
    values = np.where(STEPS > 3000, 1.0, 0.0)
    assert metrics.time_to_threshold(STEPS, values, 1.0, 1) == 3100.0
    assert metrics.area_under_curve(STEPS, values, 1) == pytest.approx(0.7)
    grid = np.array([0.0, 50.0, 3000.0, 3100.0, 10_000.0])
    np.testing.assert_array_equal(metrics.on_grid(STEPS, values, grid, 1), [np.nan, np.nan, 0.0, 1.0, 1.0])


def test_mean_ci_is_the_t_interval():
    samples = np.array([0.2, 0.35, 0.5, 0.3])
    mean, low, high = metrics.mean_ci(samples)
    expected = scipy_stats.t.interval(0.95, 3, loc=samples.mean(), scale=scipy_stats.sem(samples))
    assert mean == pytest.approx(samples.mean()) and (low, high) == pytest.approx(expected)
    assert metrics.mean_ci([0.2, np.nan, 0.35, 0.5, 0.3]) == pytest.approx((mean, low, high))  # NaNs left out
    for no_interval in ([0.7], [0.4, 0.4, 0.4]):  # one seed, or seeds that all agree
        value, low, high = metrics.mean_ci(no_interval)
        assert value == pytest.approx(no_interval[0]) and np.isnan(low) and np.isnan(high)
    assert all(np.isnan(metrics.mean_ci([])))


def test_time_to_threshold_counts_full_windows_only():
    lucky_start = np.r_[1.0, np.zeros(99)]  # one good first episode, then nothing
    assert metrics.time_to_threshold(STEPS, lucky_start, 0.5, 5) is None
    assert metrics.time_to_threshold(STEPS, lucky_start, 0.5, 1) == 100.0
    assert metrics.time_to_threshold(STEPS[:3], np.ones(3), 0.5, 5) is None  # fewer episodes than a window


def test_compare_ci_is_welchs_interval_and_carries_both_spreads():
    rng = np.random.default_rng(0)
    ours, baseline = rng.normal(1.0, 0.1, 5), rng.normal(0.5, 0.3, 5)
    value, low, high = metrics.compare_ci(ours, baseline)
    expected = scipy_stats.ttest_ind(ours, baseline, equal_var=False).confidence_interval(0.95)
    assert value == pytest.approx(ours.mean() - baseline.mean())
    assert (low, high) == pytest.approx((expected.low, expected.high))
    _, one_low, one_high = metrics.mean_ci(ours - baseline.mean())  # the baseline taken as exact
    assert high - low > 2 * (one_high - one_low)  # its spread (0.3) dominates ours (0.1)
    value, low, high = metrics.compare_ci([0.6], [0.2])
    assert value == pytest.approx(0.4) and np.isnan(low)  # one seed each: no interval
    assert all(np.isnan(metrics.compare_ci([0.6], [])))


def test_the_ratios_interval_covers_the_true_ratio():
    """On synthetic seeds with a known ratio of means (2.0), the 95 % interval covers it about 95 % of the time."""
    rng = np.random.default_rng(4)
    covered = []
    for _ in range(2000):
        value, low, high = metrics.compare_ci(rng.normal(0.6, 0.06, 5), rng.normal(0.3, 0.03, 5), ratio=True)
        covered.append(low <= 2.0 <= high)
    assert 0.92 <= np.mean(covered) <= 0.98
    value, low, high = metrics.compare_ci([0.6, 0.66, 0.57], [0.3, 0.33, 0.28], ratio=True)
    assert value == pytest.approx(np.mean([0.6, 0.66, 0.57]) / np.mean([0.3, 0.33, 0.28])) and low < value < high


def test_a_ratio_against_a_baseline_without_area_is_not_a_number():
    assert all(np.isnan(metrics.compare_ci([0.5, 0.6], [0.0, 0.0], ratio=True)))
    value, low, high = metrics.compare_ci([0.5, 0.6], [0.0, 0.2], ratio=True)
    assert value == pytest.approx(5.5) and np.isfinite(low) and np.isfinite(high)


def test_window_mean_counts_the_episodes_ending_inside():
    steps, values = np.array([100, 200, 300, 400]), np.array([0.0, 1.0, 0.5, 0.25])
    assert metrics.window_mean(steps, values, 100, 300) == pytest.approx(0.75)  # (100, 300]: 200 and 300
    assert np.isnan(metrics.window_mean(steps, values, 400, 500))


def test_steps_to_threshold_counts_from_the_start():
    steps = np.arange(1, 11) * 100.0
    values = np.array([0.9, 0.9, 0.0, 0.0, 0.0, 0.2, 0.6, 0.8, 0.9, 0.9])
    # Before step 300 the curve is high, but only what follows the start counts: the mean of two reaches 0.7
    # at episode 8 (step 800), 500 steps after the start.
    assert metrics.steps_to_threshold(steps, values, 0.7, 2, start=300) == pytest.approx(500)
    assert metrics.steps_to_threshold(steps, values, 0.95, 2, start=300) is None


def test_switch_drop_and_recovery():
    steps = np.arange(1, 21) * 10.0
    values = np.r_[np.full(10, 0.6), [0.0, 0.1, 0.2, 0.4, 0.6, 0.7, 0.7, 0.7, 0.7, 0.7]]
    before, after, recovery = metrics.switch_drop(steps, values, switch=100, span=50, window=1)
    assert before == pytest.approx(0.6)
    assert after == pytest.approx(np.mean([0.0, 0.1, 0.2, 0.4, 0.6]))
    assert recovery == pytest.approx(50)  # episode 15 (step 150) is back at 0.6
