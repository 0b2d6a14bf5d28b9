"""The study's verdict building blocks (trifinger_mj.verdicts) on hand-computed cases, synthetic data with a
known answer, and simulations of their intervals' coverage."""

import itertools
import math

import numpy as np
import pytest
from scipy import stats as scipy_stats

from trifinger_mj import verdicts

pytestmark = pytest.mark.unit

NAN = float("nan")


def test_holm_by_hand():
    # sorted: 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 = 0.02, 0.03, 0.06, 0.04; made monotone: 0.04 -> 0.06
    assert verdicts.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    # a NaN stays NaN and is not counted: the family is still of four
    adjusted = verdicts.holm([0.01, NAN, 0.04, 0.03, 0.005])
    assert math.isnan(adjusted[1]) and [adjusted[i] for i in (0, 2, 3, 4)] == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert verdicts.holm([0.5, 0.6]) == [1.0, 1.0]  # 0.5 * 2 = 1.0 caps, and monotone carries it to 0.6
    assert verdicts.holm([]) == []


def test_benjamini_hochberg_by_hand():
    # sorted: 0.005, 0.01, 0.03, 0.04 times 4/1, 4/2, 4/3, 4/4 = 0.02, 0.02, 0.04, 0.04, already monotone
    assert verdicts.benjamini_hochberg([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.02, 0.04, 0.04, 0.02])
    # 0.04 * 2/1 = 0.08 but 0.05 * 2/2 = 0.05 above it: the smaller p takes the larger one's 0.05
    assert verdicts.benjamini_hochberg([0.05, NAN, 0.04]) == pytest.approx([0.05, NAN, 0.05], nan_ok=True)
    with pytest.raises(ValueError, match="1.5"):
        verdicts.benjamini_hochberg([0.2, 1.5])


def test_adjustments_reject_as_the_step_procedures_do():
    """Adjusted p <= alpha rejects exactly the hypotheses Holm's step-down and BH's step-up procedures reject."""
    rng = np.random.default_rng(0)
    for _ in range(200):
        p = np.where(rng.random(8) < 0.5, rng.random(8) * 0.05, rng.random(8))
        order, m = np.argsort(p), len(p)
        for alpha in (0.01, 0.05, 0.1):
            failing = [i for i in range(m) if p[order[i]] > alpha / (m - i)]  # Holm: stop at the first failure
            holm_set = set(order[:failing[0] if failing else m])
            passing = [i + 1 for i in range(m) if p[order[i]] <= (i + 1) * alpha / m]  # BH: the largest that passes
            bh_set = set(order[:max(passing, default=0)])
            assert {i for i, q in enumerate(verdicts.holm(p)) if q <= alpha} == holm_set
            assert {i for i, q in enumerate(verdicts.benjamini_hochberg(p)) if q <= alpha} == bh_set
        assert np.all(np.array(verdicts.benjamini_hochberg(p)) <= np.array(verdicts.holm(p)) + 1e-15)


def test_headroom_margin():
    assert verdicts.headroom_margin(0.975, 0.2) == pytest.approx(0.005)  # 20 % of the 0.025 left, not of 0.975
    assert verdicts.headroom_margin(0.5, 0.2) == pytest.approx(0.1)
    assert verdicts.headroom_margin(0.02, 0.5) == pytest.approx(0.01)  # near the floor: 0.02 to lose
    assert verdicts.headroom_margin(1.0, 0.2, floor=0.01) == 0.01
    with pytest.raises(ValueError, match="1.2"):
        verdicts.headroom_margin(1.2, 0.2)
    for fraction in (0.0, 1.5):
        with pytest.raises(ValueError, match=str(fraction)):
            verdicts.headroom_margin(0.5, fraction)


M = 0.1  # the margin of the rule tests


@pytest.mark.parametrize("kind, interval, verdict", [
    ("better", (0.02, 0.3), "agrees"), ("better", (-0.05, 0.08), "disagrees"), ("better", (-0.05, 0.2), "inconclusive"),
    ("better", (0.01, 0.05), "agrees"),  # a real gain, smaller than the margin: still a gain
    ("no_gain", (-0.05, 0.08), "agrees"), ("no_gain", (0.02, 0.3), "disagrees"),
    ("no_gain", (-0.05, 0.2), "inconclusive"),
    ("no_gain", (0.01, 0.05), "disagrees"),
    ("not_worse", (-0.08, 0.2), "agrees"), ("not_worse", (-0.3, -0.12), "disagrees"),
    ("not_worse", (-0.2, 0.1), "inconclusive"),
    ("matches", (-0.05, 0.08), "agrees"), ("matches", (0.1, 0.3), "disagrees"), ("matches", (-0.4, -0.1), "disagrees"),
    ("matches", (-0.05, 0.2), "inconclusive"), ("matches", (-0.2, 0.2), "inconclusive"),
])
def test_rules_reach_each_verdict(kind, interval, verdict):
    assert verdicts.judge(kind, *interval, M) == verdict
    assert verdicts.judge(kind, NAN, NAN, M) == "inconclusive"


def test_judge_refuses_what_it_cannot_judge():
    with pytest.raises(ValueError, match="'best'.*better, no_gain, not_worse, matches"):
        verdicts.judge("best", 0.0, 1.0, M)
    with pytest.raises(ValueError, match="margin"):
        verdicts.judge("better", 0.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="low=0.5"):
        verdicts.judge("matches", 0.5, 0.1, M)


def test_no_rule_agrees_and_disagrees_on_a_grid():
    """Every interval on a grid (its bounds on and between 0 and +-m) gets one verdict per rule without the
    rule's conditions clashing, and the rules keep to each other's logic."""
    bounds = np.unique(np.concatenate([np.linspace(-3 * M, 3 * M, 61), [-M, 0.0, M]]))
    for low, high in itertools.combinations_with_replacement(bounds, 2):
        said = {kind: rule(low, high, M) for kind, rule in verdicts.RULES.items()}  # a clash would raise here
        mirror = {"agrees": "disagrees", "disagrees": "agrees", "inconclusive": "inconclusive"}
        assert said["no_gain"] == mirror[said["better"]]
        if said["matches"] == "agrees":
            assert said["not_worse"] == "agrees"
        if said["not_worse"] == "disagrees":
            assert said["better"] == "disagrees" and said["matches"] == "disagrees"


def test_equivalence_power_against_simulated_one_sample_t():
    """Exact for a one-sample t on normal data: 9 seeds, spread 0.06 (se 0.02), margin 0.06."""
    rng = np.random.default_rng(0)
    x = rng.normal(0.01, 0.06, (40000, 9))
    se = x.std(1, ddof=1) / 3
    critical = scipy_stats.t.ppf(0.975, 8)
    inside = np.mean((x.mean(1) - critical * se > -0.06) & (x.mean(1) + critical * se < 0.06))
    assert verdicts.equivalence_power(0.02, 8, 0.06, true_effect=0.01) == pytest.approx(inside, abs=0.01)


def test_equivalence_power_says_when_matches_cannot_agree():
    assert verdicts.equivalence_power(0.05, 4, 0.05) < 0.05  # an interval wider than 2m nearly always
    assert verdicts.equivalence_power(0.01, 18, 0.05) > 0.9
    assert verdicts.equivalence_power(0.01, 18, 0.05, true_effect=0.04) < verdicts.equivalence_power(0.01, 18, 0.05)
    normal = scipy_stats.norm.cdf((0.05 - 1.96 * 0.01) / 0.01) - scipy_stats.norm.cdf((-0.05 + 1.96 * 0.01) / 0.01)
    assert verdicts.equivalence_power(0.01, math.inf, 0.05) == pytest.approx(normal, abs=1e-3)


def test_restricted_mean_time():
    assert verdicts.restricted_mean_time([1.0, None, 3.0], horizon=4.0) == pytest.approx(8 / 3)
    assert verdicts.restricted_mean_time([5.0, 2.0], horizon=4.0) == pytest.approx(3.0)  # past the horizon: capped
    with pytest.raises(ValueError, match="None"):
        verdicts.restricted_mean_time([NAN, 1.0], horizon=4.0)
    with pytest.raises(ValueError, match="horizon"):
        verdicts.restricted_mean_time([1.0], horizon=0.0)


def test_compare_restricted_mean_on_known_cases():
    times = [1.0, 2.0, None, 3.5, 2.5]
    same = verdicts.compare_restricted_mean(times, times, horizon=4.0)
    assert same.difference == 0.0 and same.p == 1.0 and same.low <= 0.0 <= same.high
    assert same.reached_a == same.reached_b == "4/5" and same.testable

    never = verdicts.compare_restricted_mean([None] * 5, [None, 9.0, None], horizon=4.0)
    assert not never.testable and math.isnan(never.low) and math.isnan(never.p) and never.reached_b == "0/3"

    fast = verdicts.compare_restricted_mean([1.0, 1.4, 0.9, 1.2, 1.1], [None, 3.9, None, None, 3.5], horizon=4.0)
    assert fast.difference == pytest.approx(3.88 - 1.12) and fast.low > 0  # a saves 2.76 of the 4 steps
    assert fast.p == pytest.approx(2 / 252)  # all 252 splits: only the observed one and its mirror are as far apart
    assert (fast.reached_a, fast.reached_b) == ("5/5", "2/5")


def test_permutation_p_exact_and_monte_carlo():
    # 3 vs 3, 20 splits: only {1,2,3} | {4,5,6} and its mirror differ by 3
    assert verdicts.compare_restricted_mean([1, 2, 3], [4, 5, 6], horizon=10.0).p == pytest.approx(0.1)
    rng = np.random.default_rng(2)
    a, b = list(rng.uniform(0, 6, 8)), list(rng.uniform(2, 10, 8))
    exact = verdicts.compare_restricted_mean(a, b, horizon=8.0, permutations=20000)  # 12870 splits
    sampled = verdicts.compare_restricted_mean(a, b, horizon=8.0, permutations=4000)
    assert 0.001 < exact.p < 0.5 and sampled.p == pytest.approx(exact.p, abs=0.02)


def test_logrank():
    times = [1.0, 2.0, None, 3.0, 2.0]
    assert verdicts.logrank(times, times, horizon=4.0) == pytest.approx(1.0)
    assert math.isnan(verdicts.logrank([None, 5.0], [None], horizon=4.0))
    assert verdicts.logrank([1, 1.5, 0.8, 1.2, 1.1, 0.9], [None, 3.9, None, None, 3.5, None], horizon=4.0) < 0.01


def test_logrank_matches_scipy():
    if not hasattr(scipy_stats, "logrank"):  # scipy >= 1.11
        pytest.skip("scipy has no logrank")
    a, b = [1.0, 2.0, 2.0, None, 3.0, 5.0], [2.0, 3.0, 3.5, None, None, 2.0, 4.5]  # ties, and 5.0 past the horizon
    horizon = 4.0

    def censored(times):
        return scipy_stats.CensoredData(uncensored=[t for t in times if t is not None and t <= horizon],
                                        right=[horizon for t in times if t is None or t > horizon])

    reference = scipy_stats.logrank(censored(a), censored(b)).pvalue
    assert verdicts.logrank(a, b, horizon) == pytest.approx(reference)


def test_drop_net_of_trend():
    rng = np.random.default_rng(0)
    before_c, before_s = rng.normal(0.5, 0.05, 8), rng.normal(0.5, 0.05, 8)
    # a pure learning trend: both rise by 0.2 over the windows, the curriculum's raw "drop" is -0.2
    trend = verdicts.drop_net_of_trend(before_c, before_c + 0.2 + rng.normal(0, 0.02, 8),
                                       before_s, before_s + 0.2 + rng.normal(0, 0.02, 8))
    assert abs(trend.effect) < 0.03 and trend.low < 0 < trend.high
    # a real drop of 0.15 hidden by the same trend: the raw drop (-0.05) looks like a gain, net of trend it is back
    after_c = before_c + 0.2 - 0.15 + rng.normal(0, 0.02, 8)
    hidden = verdicts.drop_net_of_trend(before_c, after_c, before_s, before_s + 0.2 + rng.normal(0, 0.02, 8))
    assert np.mean(before_c - after_c) < 0 and hidden.low > 0 and hidden.low <= 0.15 <= hidden.high
    with pytest.raises(ValueError, match="condition"):
        verdicts.drop_net_of_trend([0.5, 0.6], [0.4], [0.5], [0.5])


@pytest.fixture(scope="module")
def coverage():
    return verdicts.coverage_table(trials=1000)


def test_intervals_cover_where_they_are_meant_to(coverage):
    """Welch, the one-sample t and the restricted-mean interval hold >= 0.93 in every scenario meant to hold."""
    held = [row for row in coverage if row.meant_to_hold]
    assert len(held) == 15
    assert [(row.scenario, row.n_a, row.coverage) for row in held if not row.coverage >= 0.93] == []
    assert all(row.defined > 0.85 for row in held)  # an interval in nearly every trial (untestable: none)


def test_coverage_shows_where_welch_cannot_hold(coverage):
    """Failures in one group only: at 5 seeds that group shows none a third of the time, and an interval built
    from the seeds cannot know; the simulation is sharp enough to show it."""
    limits = [row for row in coverage if not row.meant_to_hold]
    assert [(row.n_a, row.coverage < 0.93) for row in limits] == [(5, True), (10, True)]
