"""The paper's section-5 claims, each with one endpoint fixed before the runs, and their verdicts. The claims
are data (conf/claims/paper.yaml, read by load_claims); this module gives them their endpoints and rules.

Every claim names the two conditions it compares (the ones the paper names: the 1200 switch where it says 1200,
policy-only where it says policy-only; no condition is picked by its results) and one primary endpoint. The
effect is a minus b (b minus a where lower is better), with a Welch t interval, or a paired one where the
seeds share a source agent or a first curriculum stage (trifinger_mj.stats); margins are relative to b's mean.
Secondary comparisons are shown beside a claim and do not change its verdict.

Endpoints, per seed (the exported runs of trifinger_mj.analyze; spans in env steps of the task's budget B):
- jump: the zero-shot level, the mean fractional success of the episodes evaluated before any update;
- late: the training curve's mean over (late_from x B, B], where every condition is on its target task;
- ttt: env steps from the first step on the target task until the curve's rolling mean reaches ttt_of_baseline
  x the baseline's mean late level; a run that never does counts as B (worse than any it could show);
- early_eval: the mean of the evaluations during training (always on the target task) up to early_fraction x B;
- in, ood: the final evaluation's fractional success (held-out episodes);
- drop: the curve's mean over drop_span env steps before a curriculum's switch into the target task minus its
  mean over drop_span after it (lower is better; none without a switch, so that a claim on a condition that
  never switched is not run rather than judged on a drop of 0 by construction); first_drop: the same at its
  first switch. A drop's margin is relative to the level before the switch (b's, where two are compared).
A time to threshold where every seed of a compared condition starts (zero-shot) at or above the threshold is
"not testable": it is the first window by construction, and the jump start's claim says what it would.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats as scipy_stats

from trifinger_mj import analyze, metrics, stats
from trifinger_mj.paths import data_dir
from trifinger_mj.yaml_files import load_yaml

LOWER_IS_BETTER = ("ttt", "drop", "first_drop")
ENDPOINT_LABELS = {"jump": "zero-shot jump start", "late": "late training curve", "ttt": "time to threshold",
                   "early_eval": "early evaluations", "in": "in-distribution evaluation",
                   "ood": "out-of-distribution evaluation", "drop": "drop at the switch into the target task",
                   "first_drop": "drop at the first switch"}

# a is better than b / brings no gain / matches / is at least as good; m = relative_margin x |mean of b|.
RULES = {
    "better": "agrees if the interval of the gain lies above 0; disagrees if it lies below 0, or within (-m, +m) "
              "(no effect as large as the margin); else inconclusive",
    "no_gain": "agrees if the interval lies below +m (any gain is smaller than the margin); disagrees if it lies "
               "above 0 (a significant gain); else inconclusive",
    "matches": "agrees if the interval lies within (-m, +m); disagrees if it excludes 0 and is not within the "
               "margin; else inconclusive",
    "not_worse": "agrees if the interval lies above -m; disagrees if it lies below 0; else inconclusive",
    # a small gain the paper calls slight: an effect within the margin does not contradict it
    "slightly_better": "agrees if the interval of the gain lies above 0; disagrees if it lies below 0; else "
                       "inconclusive",
    # one condition's drop at a switch, m relative to its level before the switch
    "drops": "agrees if the interval of the drop lies above 0; disagrees if it lies below 0 or within (-m, +m); "
             "else inconclusive",
    # one-sided: a level that rises after the switch is no drop
    "no_drop": "agrees if the interval of the drop lies below +m (any drop is smaller than the margin); disagrees "
               "if it lies above 0; else inconclusive",
}


# What the paper names as each strategy's best condition on each task (section 5.2 and 5.3), drawn together in
# the report's comparison figure: the task-1 optimum switch at 1200, task 3's switch at 400 and its policy-only
# fine-tuning; on task 2 the paper names no 2-stage switch, so the claims take task 1's, named here before the runs.
NAMED_BEST = {
    "size": {"fine-tuning": "whole", "2-stage curriculum": "two_stage_middle", "3-stage curriculum": "three_stage"},
    "goal": {"fine-tuning": "whole", "2-stage curriculum": "two_stage_middle", "3-stage curriculum": "three_stage"},
    "mass": {"fine-tuning": "policy", "2-stage curriculum": "two_stage_400", "3-stage curriculum": "three_stage"},
}


@dataclass(frozen=True)
class Claim:
    number: str
    task: str
    section: str  # where the paper says it
    text: str  # the paper's claim in one sentence
    kind: str  # a key of RULES
    endpoint: str  # a key of ENDPOINT_LABELS
    a: str
    b: str | None  # None: a's values alone (the drop at a switch)
    secondary: tuple[tuple[str, str, str | None], ...] = ()  # (endpoint, a, b), shown, not judged
    note: str = ""


PAPER_CLAIMS = data_dir("conf") / "claims" / "paper.yaml"
CLAIM_KEYS = {"number": str, "task": str, "section": str, "text": str, "kind": str, "endpoint": str, "a": str,
              "b": (str, type(None)), "secondary": list, "note": str}
REQUIRED_KEYS = ("number", "task", "section", "text", "kind", "endpoint", "a", "b")
SECONDARY_KEYS = ("endpoint", "a", "b")


def load_claims(path: Path | None = None) -> list[Claim]:
    """The claims of a claims file (conf/claims/paper.yaml: a list under `claims:`), checked: every key known
    and of its type, every kind a rule, every endpoint known, every number once. ValueError names the file,
    the claim and what is wrong. `path` defaults to the paper's (PAPER_CLAIMS)."""
    path = PAPER_CLAIMS if path is None else path
    raw = load_yaml(path)
    entries = raw.get("claims") if isinstance(raw, dict) else None
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{path}: expected a non-empty list under 'claims:'")
    found, numbers = [], set()
    for index, entry in enumerate(entries):
        where = f"{path}: claim {entry.get('number', index + 1) if isinstance(entry, dict) else index + 1}"
        if not isinstance(entry, dict):
            raise ValueError(f"{where}: expected a mapping of {', '.join(CLAIM_KEYS)}")
        unknown = sorted(set(entry) - set(CLAIM_KEYS))
        missing = [key for key in REQUIRED_KEYS if key not in entry]
        if unknown or missing:
            raise ValueError(f"{where}: " + "; ".join([f"unknown key(s) {', '.join(unknown)}"] * bool(unknown)
                                                      + [f"missing {', '.join(missing)}"] * bool(missing))
                             + f" (keys: {', '.join(CLAIM_KEYS)})")
        for key, kind in CLAIM_KEYS.items():
            if key in entry and not isinstance(entry[key], kind):
                raise ValueError(f"{where}: {key}={entry[key]!r} has the wrong type")
        if entry["kind"] not in RULES:
            raise ValueError(f"{where}: kind={entry['kind']!r} is unknown; allowed: {', '.join(RULES)}")
        secondary = []
        for item in entry.get("secondary", []):
            if not isinstance(item, dict) or set(item) != set(SECONDARY_KEYS):
                raise ValueError(f"{where}: a secondary comparison needs exactly {', '.join(SECONDARY_KEYS)}")
            secondary.append((item["endpoint"], item["a"], item["b"]))
        for endpoint in [entry["endpoint"], *(e for e, _, _ in secondary)]:
            if endpoint not in ENDPOINT_LABELS:
                raise ValueError(f"{where}: endpoint {endpoint!r} is unknown; allowed: {', '.join(ENDPOINT_LABELS)}")
        if entry["number"] in numbers:
            raise ValueError(f"{where}: the number {entry['number']!r} is given twice")
        numbers.add(entry["number"])
        found.append(Claim(entry["number"], entry["task"], entry["section"], entry["text"], entry["kind"],
                           entry["endpoint"], entry["a"], entry["b"], tuple(secondary), entry.get("note", "")))
    return found


@functools.cache
def paper_claims() -> tuple[Claim, ...]:
    """The paper's section-5 claims (PAPER_CLAIMS), read once."""
    return tuple(load_claims())


# ----------------------------------------------------------------------------------------------------------
# Endpoints per seed


@dataclass
class Endpoints:
    """What the claims of one task are judged on: per condition, per seed, per endpoint."""

    task: str
    budget: float
    threshold: float | None  # the ttt level: ttt_of_baseline x the baseline's mean late level
    values: dict[str, dict[int, dict[str, float]]] = field(default_factory=dict)  # condition -> seed -> endpoint
    reached: dict[str, dict[int, bool]] = field(default_factory=dict)  # condition -> seed -> reached the threshold
    switches: dict[str, dict[int, list[dict[str, float | None]]]] = field(default_factory=dict)  # per switch
    sources: dict[str, dict[int, str | None]] = field(default_factory=dict)  # condition -> seed -> source agent

    def of(self, condition: str, endpoint: str) -> dict[int, float]:
        """{seed: value} of the seeds that have the endpoint."""
        return {seed: v[endpoint] for seed, v in self.values.get(condition, {}).items()
                if endpoint in v and not math.isnan(v[endpoint])}


def late_window(settings: dict[str, Any], budget: float) -> tuple[float, float]:
    return float(settings["late_from"]) * budget, budget


def run_endpoints(run: analyze.Run, settings: dict[str, Any], budget: float) -> dict[str, float]:
    """The endpoints that need no threshold (all but ttt)."""
    out: dict[str, float] = {}
    zero_shot = run.summary.get("transfer", {}).get("zero_shot")
    if zero_shot:
        out["jump"] = float(zero_shot["fractional_success_mean"])
    out["late"] = metrics.window_mean(run.steps, run.values, *late_window(settings, budget))
    early = [value for step, value in run.eval_curve if 0 < step <= float(settings["early_fraction"]) * budget]
    if early:
        out["early_eval"] = float(np.mean(early))
    for split in ("in", "ood"):
        if split in run.evaluation:
            out[split] = float(run.evaluation[split]["fractional_success_mean"])
    for name, switch in (("first_drop", run.switches[:1]), ("drop", run.switches[-1:])):
        if switch:
            before, after, _ = metrics.switch_drop(run.steps, run.values, switch[0], float(settings["drop_span"]),
                                                   int(settings["window"]))
            out[name] = before - after
    return out


def switch_rows(run: analyze.Run, settings: dict[str, Any]) -> list[dict[str, float | None]]:
    """Per switch: the env step, the stage's level before it (training curve, and the last evaluation on the
    target task at or before it), the level after it, the drop and the env steps to recover the level."""
    rows = []
    for switch in run.switches:
        before, after, recovery = metrics.switch_drop(run.steps, run.values, switch, float(settings["drop_span"]),
                                                      int(settings["window"]))
        evaluated = [value for step, value in run.eval_curve if step <= switch]
        rows.append({"switch": float(switch), "before": before, "eval_before": evaluated[-1] if evaluated else None,
                     "after": after, "drop": before - after, "recovery": recovery})
    return rows


def task_endpoints(task: str, runs: dict[str, list[analyze.Run]], settings: dict[str, Any], budget: float,
                   baseline: str) -> Endpoints:
    """Every endpoint of every exported run of a task; the time to threshold once the baseline has a late level."""
    data = Endpoints(task=task, budget=budget, threshold=None)
    for condition, group in runs.items():
        data.values[condition] = {r.seed: run_endpoints(r, settings, budget) for r in group}
        data.switches[condition] = {r.seed: switch_rows(r, settings) for r in group if r.switches}
        data.sources[condition] = {r.seed: r.source_fingerprint for r in group if r.summary.get("transfer", {})
                                   .get("mode", "none") != "none"}
    base_late = list(data.of(baseline, "late").values())
    if base_late:
        data.threshold = float(settings["ttt_of_baseline"]) * float(np.mean(base_late))
        for condition, group in runs.items():
            data.reached[condition] = {}
            for r in group:
                start = float(r.switches[-1]) if r.switches else 0.0
                steps = metrics.steps_to_threshold(r.steps, r.values, data.threshold, int(settings["window"]), start)
                data.values[condition][r.seed]["ttt"] = budget if steps is None else steps
                data.reached[condition][r.seed] = steps is not None
    return data


# ----------------------------------------------------------------------------------------------------------
# Comparisons and verdicts


@dataclass
class Result:
    """One comparison: the endpoint, its conditions and their test."""

    endpoint: str
    a: str
    b: str | None
    comparison: stats.Comparison  # effect = the gain of a over b (b - a where lower is better)
    margin: float
    reference: float  # |mean of b| (or of the level before a switch) that the margin is relative to
    reached: dict[str, str] = field(default_factory=dict)  # for ttt: "k/n" per condition


def compare(data: Endpoints, endpoint: str, a: str, b: str | None, paired: bool, relative_margin: float,
            seeds_before: dict[int, float] | None = None) -> Result | None:
    """The gain of a over b on `endpoint` (None where either has no values yet); paired over their common seeds
    where `paired`, at least two seeds are common and each common seed of both loaded one source agent."""
    va = data.of(a, endpoint)
    if b is None:  # the drop itself, against none
        if len(va) < 1:
            return None
        before = [v for s, v in (seeds_before or {}).items() if s in va]
        reference = abs(float(np.mean(before))) if before else 0.0
        return Result(endpoint, a, None, stats.one_sample(list(va.values())), relative_margin * reference, reference)
    vb = data.of(b, endpoint)
    if not va or not vb:
        return None
    common = sorted(set(va) & set(vb))
    if paired and len(common) >= 2 and same_sources(data, a, b, common):
        comparison = stats.paired([va[s] for s in common], [vb[s] for s in common])
    else:
        comparison = stats.welch(list(va.values()), list(vb.values()))
    if endpoint in LOWER_IS_BETTER:  # the gain is b - a: the steps or the drop a saves
        comparison = dataclasses.replace(comparison, effect=-comparison.effect, low=-comparison.high,
                                         high=-comparison.low)
    # A drop's margin is relative to the level it drops from (b's, before its switch), not to b's drop,
    # which may be near 0 and leave no margin at all.
    before = [v for seed, v in (seeds_before or {}).items() if seed in vb]
    reference = abs(float(np.mean(before))) if endpoint in ("drop", "first_drop") and before else \
        abs(float(np.mean(list(vb.values()))))
    reached = {}
    if endpoint == "ttt":
        hits = {name: [data.reached.get(name, {}).get(s, False) for s in data.of(name, "ttt")] for name in (a, b)}
        reached = {name: f"{sum(h)}/{len(h)}" for name, h in hits.items()}
        if not any(hits[a]) and not any(hits[b]):
            # every seed of both counts as the budget: the zero difference is the censoring's, not a measure
            nan = float("nan")
            comparison = dataclasses.replace(comparison, low=nan, high=nan, p=nan, detectable=nan)
    return Result(endpoint, a, b, comparison, relative_margin * reference, reference, reached)


def verdict(kind: str, result: Result) -> str:
    lo, hi, m = result.comparison.low, result.comparison.high, result.margin
    if any(math.isnan(v) for v in (lo, hi)):
        return "inconclusive"
    if kind == "slightly_better":
        return "agrees" if lo > 0 else "disagrees" if hi < 0 else "inconclusive"
    if kind in ("better", "drops"):
        return "agrees" if lo > 0 else "disagrees" if hi < 0 or (-m < lo and hi < m) else "inconclusive"
    if kind == "no_gain":
        return "agrees" if hi < m else "disagrees" if lo > 0 else "inconclusive"
    if kind == "no_drop":
        return "agrees" if hi < m else "disagrees" if lo > 0 else "inconclusive"
    if kind == "matches":
        return "agrees" if -m < lo and hi < m else "disagrees" if lo > 0 or hi < 0 else "inconclusive"
    if kind == "not_worse":
        return "agrees" if lo > -m else "disagrees" if hi < 0 else "inconclusive"
    raise ValueError(f"unknown claim kind {kind!r}; expected one of {sorted(RULES)}")


def same_sources(data: Endpoints, a: str, b: str, seeds: list[int]) -> bool:
    """Whether seed k of a and of b loaded the same source agent for each of `seeds` (true of conditions that
    load none, as two curricula). A source trained again is another agent (a fresh clone retrains them), and
    a seed whose run did not record its source's fingerprint cannot be paired."""
    sa, sb = data.sources.get(a, {}), data.sources.get(b, {})
    if not sa and not sb:
        return True
    return all(sa.get(s) is not None and sa.get(s) == sb.get(s) for s in seeds)


def shares_seeds(conditions: dict[str, Any], a: str, b: str | None) -> bool:
    """Whether seed k of a and of b share something that makes them dependent: the same source agent (two
    fine-tuning conditions from one pre-training) or the same first stage (two curricula)."""
    if b is None or a not in conditions or b not in conditions:
        return False
    ca, cb = conditions[a], conditions[b]
    return (bool(ca.source) and ca.source == cb.source) or (bool(ca.switch_at) and bool(cb.switch_at))


@dataclass
class Judged:
    claim: Claim
    verdict: str  # agrees / disagrees / inconclusive / not testable (missing says why) / not run yet
    result: Result | None
    secondary: list[Result]
    missing: str = ""


def judge(claim: Claim, data: Endpoints | None, conditions: dict[str, Any], settings: dict[str, Any]) -> Judged:
    """A claim's primary comparison and verdict, and its secondary comparisons (shown, not judged)."""
    if data is None:
        return Judged(claim, "not run yet", None, [], f"task {claim.task} is not in this study")
    for name in (claim.a, claim.b):
        if name is not None and name not in conditions:
            return Judged(claim, "not run yet", None, [], f"{name} is not a condition of this study")
    if claim.endpoint == "ttt" and data.threshold is None:
        return Judged(claim, "not run yet", None, [], "the baseline has not run yet (the threshold is relative to it)")
    margin = float(settings["relative_margin"])

    def one(endpoint: str, a: str, b: str | None) -> Result | None:
        before = None
        if endpoint in ("drop", "first_drop"):  # the margin of a drop is relative to the level before the switch
            which = 0 if endpoint == "first_drop" else -1
            before = {s: rows[which]["before"] for s, rows in data.switches.get(b or a, {}).items() if rows}
        return compare(data, endpoint, a, b, shares_seeds(conditions, a, b), margin, before)

    result = one(claim.endpoint, claim.a, claim.b)
    if result is None:
        missing = [n for n in (claim.a, claim.b) if n is not None and not data.of(n, claim.endpoint)]
        return Judged(claim, "not run yet", None, [], f"no {ENDPOINT_LABELS[claim.endpoint]} yet for "
                                                      f"{' or '.join(missing) or claim.a}")
    secondary = [r for e, a, b in claim.secondary if (e != "ttt" or data.threshold is not None)
                 and (r := one(e, a, b)) is not None]
    started_past = started_past_threshold(data, claim) if claim.endpoint == "ttt" else ""
    if started_past:
        return Judged(claim, "not testable", result, secondary, started_past)
    return Judged(claim, verdict(claim.kind, result), result, secondary)


def started_past_threshold(data: Endpoints, claim: Claim) -> str:
    """Why a time to threshold measures nothing beyond the jump start, or "": a condition whose every seed
    starts (zero-shot) at or above the threshold reaches it in its first window by construction."""
    for name in (claim.a, claim.b):
        jumps = data.of(name, "jump") if name is not None else {}
        if jumps and len(jumps) == len(data.of(name, "ttt")) and min(jumps.values()) >= data.threshold:
            return (f"every seed of {name} starts at or above the threshold (zero-shot {min(jumps.values()):.3f} "
                    f"and up, threshold {data.threshold:.3f}): its time to threshold is its first window by "
                    "construction, a restatement of the jump start")
    return ""


def judge_all(claims: Sequence[Claim], tasks: dict[str, Endpoints], conditions: dict[str, Any],
              settings: dict[str, Any]) -> list[Judged]:
    return [judge(c, tasks.get(c.task), conditions, settings) for c in claims]


# ----------------------------------------------------------------------------------------------------------
# A pooled claim: the evaluations rank the conditions as their learning curves do (5.3)


@dataclass
class Ranking:
    task: str
    conditions: list[str]
    rho: float  # Spearman's correlation of the conditions' mean late curve and mean OOD evaluation
    low: float  # its stratified bootstrap interval: seeds resampled within each condition
    high: float
    verdict: str


def ranking(data: Endpoints, confidence: float = stats.CONFIDENCE, resamples: int = 2000,
            seed: int = 0) -> Ranking | None:
    """Whether the out-of-distribution evaluations rank a task's conditions in the order of their late curves
    (learning and generalization go together): agrees if the interval of Spearman's rho lies above 0, disagrees
    if below, else inconclusive. None with under 3 conditions."""
    pairs = {}
    for condition in data.values:
        late, evaluated = data.of(condition, "late"), data.of(condition, "ood")
        seeds = sorted(set(late) & set(evaluated))
        if len(seeds) >= 2:
            pairs[condition] = (np.array([late[s] for s in seeds]), np.array([evaluated[s] for s in seeds]))
    if len(pairs) < 3:
        return None

    def rho(groups: list[tuple[np.ndarray, np.ndarray]]) -> float:
        return float(scipy_stats.spearmanr([x.mean() for x, _ in groups], [y.mean() for _, y in groups]).statistic)

    rng = np.random.default_rng(seed)
    groups = list(pairs.values())
    draws = []
    for _ in range(resamples):
        resampled = []
        for x, y in groups:
            pick = rng.integers(0, len(x), len(x))
            resampled.append((x[pick], y[pick]))
        draws.append(rho(resampled))
    draws = np.array(draws)
    draws = draws[~np.isnan(draws)]  # a draw with every condition tied has no rank order
    tail = 100 * (1 - confidence) / 2
    low, high = (np.percentile(draws, [tail, 100 - tail]) if draws.size else (float("nan"),) * 2)
    verdict = "agrees" if low > 0 else "disagrees" if high < 0 else "inconclusive"
    return Ranking(data.task, list(pairs), rho(groups), float(low), float(high), verdict)
