"""Transfer and curriculum metrics on learning curves (Taylor & Stone 2009; Narvekar et al. 2020).

A learning curve is (env steps, value) per episode, the value being return or fractional success. Each
metric is computed per seed on the curve smoothed by a rolling mean over `window` episodes; `analyze`
summarises them across seeds with t intervals (mean_ci, compare_ci; stats.py), as the study's report does.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats as scipy_stats

from trifinger_mj import stats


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


def mean_ci(samples: np.ndarray, confidence: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): the mean over seeds and its t interval (stats.one_sample). NaNs are left out; one
    seed, or seeds that all agree, give no interval (NaN bounds): a handful of equal values is a floor or a
    cap, not certainty."""
    x = _finite(samples)
    if x.size == 0:
        return float("nan"), float("nan"), float("nan")
    result = stats.one_sample(x, confidence)
    return float(x.mean()), result.low, result.high


def compare_ci(samples: np.ndarray, baseline: np.ndarray, ratio: bool = False,
               confidence: float = 0.95) -> tuple[float, float, float]:
    """(value, low, high) for mean(samples) - mean(baseline) with Welch's t interval, or with `ratio` for
    mean(samples) / mean(baseline) with the interval of the log ratio (delta method, Welch-Satterthwaite df)
    mapped back; both groups' spreads count. A ratio needs both means positive."""
    a, b = _finite(samples), _finite(baseline)
    nan = float("nan")
    if a.size == 0 or b.size == 0:
        return nan, nan, nan
    if not ratio:
        result = stats.welch(a, b, confidence)
        return result.effect, result.low, result.high
    if b.mean() <= 0:  # a baseline with no area: no ratio to give
        return nan, nan, nan
    value = float(a.mean() / b.mean())
    if a.size < 2 or b.size < 2 or a.mean() <= 0:
        return value, nan, nan
    va, vb = a.var(ddof=1) / a.size / a.mean() ** 2, b.var(ddof=1) / b.size / b.mean() ** 2
    if va + vb < 1e-24:
        return value, nan, nan
    df = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))
    half = float(scipy_stats.t.ppf(0.5 + confidence / 2, df)) * math.sqrt(va + vb)
    return value, value * math.exp(-half), value * math.exp(half)


def _finite(values: np.ndarray) -> np.ndarray:
    x = np.asarray(values, dtype=float)
    return x[~np.isnan(x)]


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
