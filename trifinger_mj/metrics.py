"""Transfer and curriculum metrics on learning curves (Taylor & Stone 2009; Narvekar et al. 2020).

A learning curve is (env steps, value) per episode, the value being return or fractional success. Each
metric is computed per seed on the curve smoothed by a rolling mean over `window` episodes; `analyze`
summarises them across seeds with a bootstrap interval, the study's report with t intervals (stats.py).
"""

from __future__ import annotations

import numpy as np


def rolling_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last `window` values at each point (fewer at the start)."""
    values = np.asarray(values, dtype=float)
    if window < 1:
        raise ValueError(f"window={window!r} must be a positive number of episodes")
    sums = np.cumsum(np.insert(values, 0, 0.0))
    ends = np.arange(1, values.size + 1)
    starts = np.maximum(ends - window, 0)
    return (sums[ends] - sums[starts]) / (ends - starts)


def jump_start(values: np.ndarray, window: int) -> float:
    """Performance at the start of training: the mean of the first `window` episodes."""
    return float(np.mean(np.asarray(values, dtype=float)[:window]))


def asymptotic(values: np.ndarray, window: int) -> float:
    """Final performance: the mean of the last `window` episodes."""
    return float(np.mean(np.asarray(values, dtype=float)[-window:]))


def first_reaching(values: np.ndarray, threshold: float, window: int) -> int | None:
    """The first episode whose rolling mean of `window` episodes reaches `threshold`; None if none does.

    Only full windows count: otherwise one lucky first episode would "reach" the threshold at once.
    """
    reached = np.nonzero(rolling_mean(values, window)[window - 1 :] >= threshold)[0]
    return int(reached[0]) + window - 1 if reached.size else None


def time_to_threshold(steps: np.ndarray, values: np.ndarray, threshold: float, window: int) -> float | None:
    """Env steps until the rolling mean first reaches `threshold` (full windows only); None if it never does."""
    episode = first_reaching(values, threshold, window)
    return None if episode is None else float(np.asarray(steps)[episode])


def area_under_curve(steps: np.ndarray, values: np.ndarray, window: int, horizon: float | None = None) -> float:
    """Area under the smoothed curve from step 0 to `horizon` (the last step by default), held piecewise
    constant between episodes, divided by the horizon: the mean performance over training."""
    steps = np.asarray(steps, dtype=float)
    smoothed = rolling_mean(values, window)
    horizon = steps[-1] if horizon is None else float(horizon)
    edges = np.clip(np.concatenate([[0.0], steps]), 0.0, horizon)
    return float(np.sum(np.diff(edges) * smoothed) / horizon)


def on_grid(steps: np.ndarray, values: np.ndarray, grid: np.ndarray, window: int) -> np.ndarray:
    """The smoothed curve at each grid step (the last episode ending at or before it; NaN before the first)."""
    smoothed = rolling_mean(values, window)
    index = np.searchsorted(np.asarray(steps), grid, side="right") - 1
    return np.where(index >= 0, smoothed[np.maximum(index, 0)], np.nan)


def bootstrap_compare(samples: np.ndarray, baseline: np.ndarray, ratio: bool = False, confidence: float = 0.95,
                      resamples: int = 10_000, seed: int = 0) -> tuple[float, float, float]:
    """(value, low, high) for mean(samples) - mean(baseline), or their ratio: both groups are resampled,
    each on its own, so that the interval carries the seed-to-seed spread of the baseline too."""
    samples, baseline = (np.asarray(x, dtype=float) for x in (samples, baseline))
    samples, baseline = samples[~np.isnan(samples)], baseline[~np.isnan(baseline)]
    if samples.size == 0 or baseline.size == 0:
        return float("nan"), float("nan"), float("nan")

    if ratio and baseline.mean() == 0:  # a baseline with no area: no ratio to give
        return float("nan"), float("nan"), float("nan")

    def compare(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return a / b if ratio else a - b

    value = float(compare(samples.mean(), baseline.mean()))
    if samples.size == 1 and baseline.size == 1:
        return value, value, value
    rng = np.random.default_rng(seed)
    ours = samples[rng.integers(0, samples.size, (resamples, samples.size))].mean(axis=1)
    theirs = baseline[rng.integers(0, baseline.size, (resamples, baseline.size))].mean(axis=1)
    if ratio:  # resamples that drew only zero-area baseline seeds have no ratio
        ours, theirs = ours[theirs != 0], theirs[theirs != 0]
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(compare(ours, theirs), [tail, 100 - tail])
    return value, float(low), float(high)


def bootstrap_ci(samples: np.ndarray, confidence: float = 0.95, resamples: int = 10_000,
                 seed: int = 0) -> tuple[float, float, float]:
    """(mean, low, high): the mean and its percentile-bootstrap confidence interval. One sample: no width."""
    samples = np.asarray(samples, dtype=float)
    samples = samples[~np.isnan(samples)]
    if samples.size == 0:
        return float("nan"), float("nan"), float("nan")
    mean = float(samples.mean())
    if samples.size == 1:
        return mean, mean, mean
    rng = np.random.default_rng(seed)
    means = samples[rng.integers(0, samples.size, (resamples, samples.size))].mean(axis=1)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(means, [tail, 100 - tail])
    return mean, float(low), float(high)


# The study's endpoints (trifinger_mj.study.report): each fixed before the runs, on spans of env steps so
# that every condition of a task is measured on the same stretch of its target task.


def window_mean(steps: np.ndarray, values: np.ndarray, start: float, end: float) -> float:
    """The mean of the episodes that end in (start, end] env steps; NaN if none does."""
    steps, values = np.asarray(steps, dtype=float), np.asarray(values, dtype=float)
    inside = (steps > start) & (steps <= end)
    return float(values[inside].mean()) if inside.any() else float("nan")


def steps_to_threshold(steps: np.ndarray, values: np.ndarray, threshold: float, window: int,
                       start: float = 0.0) -> float | None:
    """Env steps from `start` until the rolling mean of the episodes after it first reaches `threshold` (full
    windows only); None if it never does."""
    steps, values = np.asarray(steps, dtype=float), np.asarray(values, dtype=float)
    after = steps > start
    reached = time_to_threshold(steps[after], values[after], threshold, window)
    return None if reached is None else reached - start


def switch_drop(steps: np.ndarray, values: np.ndarray, switch: float, span: float,
                window: int) -> tuple[float, float, float | None]:
    """What a curriculum's switch at env step `switch` costs: the mean over `span` env steps before it (the
    level the stage had reached), the mean over `span` after it, and the env steps after the switch until the
    rolling mean of `window` episodes is back at the level before (None if never)."""
    before = window_mean(steps, values, switch - span, switch)
    after = window_mean(steps, values, switch, switch + span)
    return before, after, steps_to_threshold(steps, values, before, window, start=switch)
