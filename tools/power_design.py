"""Power and budget for the confirmatory version of the study, from the per-seed data of study `small_ln`.

    python tools/power_design.py                      # the tables, Markdown, on stdout (a few seconds)
    python tools/power_design.py --family-size 12     # K, the number of primary claims Holm corrects over
                                                      # (default: the recommended family's size)

Reads results/small_ln/ (each run's curve.csv, evaluations.csv, summary.json, eval/results.json, through
trifinger_mj.study.report.load_task and trifinger_mj.study.claims) and conf/study/small_ln.yaml, nothing else.

What it prints:

1. Per candidate primary claim: each compared condition's per-seed SD of the claim's endpoint in small_ln, the
   planning SD, the observed effect (the gain of a over b; b - a where lower is better), and for n seeds per
   group in {5, 8, 10, 12, 15}: the smallest effect found with 80 % power and the power at the observed
   (planning) effect, at the worst-case Holm level alpha / K (the first step of Holm's procedure; later steps
   test at alpha / (K - j) and have more power, so these numbers are a floor).
2. The measured training rates (env steps/s per job, from summary.json's wall_time_s and env_steps).
3. The budget of the confirmatory design at each n (sources included), and which n fits 10-12 hours.
4. The recommended family with its margins and the power of its margin claims.

Extrapolation (small_ln fine-tuned with the project's pipeline: source replay buffer, critic warm-up, KL
anchor; the confirmatory study uses the paper's, transfer=whole_paper / policy_paper, of which small_ln has no
runs):
- planning SD = the larger of the two conditions' SDs, used for both groups (the paper's pipeline drops what
  held the fine-tuned agents near their source, so their spread is not expected to be smaller than
  small_ln's); the groups as independent (Welch), even where small_ln's seeds shared a source: its
  correlations (r = 0.86-0.95 whole vs policy on tasks 1 and 3) came with the anchor that held both near the
  same source;
- task 1 runs 300 k env steps instead of 150 k (the zero-shot level, measured before any update, is not
  scaled; nor is it changed by the pipeline: the source is the same). For the time to threshold both the
  effect and the SD are doubled (censoring at the budget scales with it: small_ln_long measured the whole-vs-
  scratch effect at 300 k as 171 k against 79 k at 150 k, scratch's SD 69 k against 39 k). For fractional
  success the SD is x1.5 and the effect x0.5: from 150 k to 300 k (docs/study_small_ln_long.md) scratch's
  late-curve SD went 0.131 -> 0.258 (the larger of whole's and scratch's 0.169 -> 0.258) while the gains of
  whole and policy over scratch shrank 0.202 -> 0.092 and 0.147 -> 0.077, as scratch caught up (0.253 ->
  0.554). These factors are constants here (SIZE_300K), not read from results/small_ln_long, and are applied
  alike to every fractional endpoint of task 1 (late curve, evaluations, their means), a rough rule;
- time to threshold: 0.8 x the baseline's mean late level, counted from env step 0 for every condition
  (a curriculum's steps on its earlier stages count; claims.py counts from the switch), a run that never
  reaches it counts as the budget;
- failure rate: 1 - success (binary success, the final 100-episode evaluation), for task 3, whose
  fractional success from scratch is at 0.95-0.975;
- two learning-speed endpoints beside claims.py's: "early evaluations" (claims.py's early_eval: the mean of the
  deterministic evaluations during training, always on the target task, in the first 30 % of the budget) and
  "mean of the evaluations in training" (the same over the whole budget: an area under the evaluation curve).

Tests: a "better" claim is a two-sided Welch t at alpha / K; a margin claim is judged on the two-sided
(1 - alpha / K) interval, as the study's rules judge theirs on the 95 % one: "no gain" agrees if its upper end
is below +m, "matches" if the interval lies within (-m, +m) (two one-sided tests at alpha / 2K each).
Power from the noncentral t (df 2n - 2: equal planning SDs and n); for "matches" P(lower > -m) + P(upper < m)
- 1 (a Monte Carlo of Welch's t agrees to 0.01). Margins: m = max(0.05, 0.25 x min(b, 1 - b)), b the
reference condition's mean (task 1's late curve: scratch's level at 300 k, SIZE_300K["baseline"]; a time to
threshold on [0, budget] alike), so that a margin never exceeds a quarter of the headroom on either side; for
a "better" claim m is the smallest gain of interest (an interval within (-m, +m): no effect that large).

Budget: each condition a population of its n seeds (one process, as the study launches them), two jobs side
by side (the study's `jobs: 2`, one thread each), the fine-tuning runs starting when their source population
has ended (trifinger_mj.study.schedule.makespan_with_needs); a job's rate is the median over small_ln's
populations whose update count per env step is the paper pipeline's (scratch-like: policy-only there had 20 k
extra critic-only updates, which policy_paper does not), the slowest such population for the pessimistic
column (it ran beside a third process); the population rate at K = 5 for every n (a larger population is at
most a few % faster per job, docs/benchmarks.md). Final evaluations: 100 episodes per split at the study
file's assumed rate.eval_steps_per_s, two lanes.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import optimize
from scipy import stats as st

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from trifinger_mj.study import definition, report  # noqa: E402
from trifinger_mj.study.schedule import makespan_with_needs  # noqa: E402

STUDY_FILE = ROOT / "conf" / "study" / "small_ln.yaml"
RESULTS = ROOT / "results" / "small_ln"
NS = (5, 8, 10, 12, 15)
POWER = 0.8
LOWER_IS_BETTER = {"ttt0", "fail_in", "fail_ood"}
# Task 1 at 300 k env steps from small_ln's 150 k (module docstring; docs/study_small_ln_long.md, 10 seeds).
SIZE_300K = {"budget": 300_000, "sd_frac": 1.5, "effect_frac": 0.5, "scale_ttt": 2.0, "baseline": 0.55}
BUDGETS = {"size": 300_000, "goal": 150_000, "mass": 150_000}
LABELS = {"jump": "zero-shot", "late": "late curve", "ttt0": "time to threshold from step 0",
          "eval_auc": "mean of the evaluations in training",
          "in": "in-dist. eval", "ood": "OOD eval", "fail_in": "failure rate in-dist.",
          "fail_ood": "failure rate OOD", "early_eval": "early evaluations"}
TASK_NO = {"size": 1, "goal": 2, "mass": 3}


@dataclass(frozen=True)
class Candidate:
    cid: str
    section: str
    task: str
    text: str
    kind: str  # better / no_gain / matches
    endpoint: str
    a: str  # the paper's pipeline condition; small_ln's condition of the same name is the proxy
    b: str


CANDIDATES = [
    # 5.1.1 whole-model fine-tuning against learning from scratch ("jump starts and reducing the time to
    # convergence" on tasks 1 and 2, "the asymptotic performance ... exceeded that of the baseline in task 2")
    Candidate("W1j", "5.1.1", "size", "whole-model gives a jump start", "better", "jump", "whole", "scratch"),
    Candidate("W2j", "5.1.1", "goal", "whole-model gives a jump start", "better", "jump", "whole", "scratch"),
    Candidate("W1", "5.1.1", "size", "whole-model converges faster than scratch", "better", "ttt0", "whole", "scratch"),
    Candidate("W1a", "5.1.1", "size", "whole-model learns faster than scratch", "better", "eval_auc", "whole",
              "scratch"),
    Candidate("W2", "5.1.1", "goal", "whole-model converges faster than scratch", "better", "ttt0", "whole", "scratch"),
    Candidate("W2e", "5.1.1", "goal", "whole-model learns faster than scratch", "better", "early_eval", "whole",
              "scratch"),
    Candidate("W2a", "5.1.1", "goal", "whole-model: higher asymptote than scratch", "better", "late", "whole",
              "scratch"),
    # "the policy-only transfer method did not show significant improvement" (tasks 1 and 2)
    Candidate("P1", "5.1.1", "size", "policy-only: no gain over scratch", "no_gain", "late", "policy", "scratch"),
    Candidate("P2", "5.1.1", "goal", "policy-only: no gain over scratch", "no_gain", "late", "policy", "scratch"),
    # 5.1.2 "across-task fine-tuning achieved performance very similar to that of within-task fine-tuning"
    Candidate("X2", "5.1.2", "goal", "across-task (grasp) whole matches within-task whole", "matches", "late",
              "across_whole", "whole"),
    # 5.2 each task's best strategy
    Candidate("C1", "5.2", "size", "2-stage (1200) beats scratch", "better", "late", "two_stage_middle", "scratch"),
    Candidate("C1a", "5.2", "size", "2-stage (1200) learns faster than scratch", "better", "eval_auc",
              "two_stage_middle", "scratch"),
    Candidate("C1b", "5.2", "size", "2-stage (1200) beats whole-model (best strategy)", "better", "late",
              "two_stage_middle", "whole"),
    Candidate("C1o", "5.3", "size", "2-stage (1200) generalizes better than scratch", "better", "ood",
              "two_stage_middle", "scratch"),
    Candidate("F2", "5.2", "goal", "whole-model beats the 3-stage curriculum (best strategy)", "better", "late",
              "whole", "three_stage"),
    Candidate("F2a", "5.2", "goal", "whole-model beats the 3-stage curriculum (best strategy)", "better",
              "eval_auc", "whole", "three_stage"),
    Candidate("F2e", "5.2", "goal", "whole-model learns faster than the 3-stage curriculum", "better", "early_eval",
              "whole", "three_stage"),
    Candidate("C3", "5.2", "mass", "2-stage (400) converges faster than scratch", "better", "ttt0", "two_stage_400",
              "scratch"),
    Candidate("C3a", "5.2", "mass", "2-stage (400) learns faster than scratch", "better", "eval_auc",
              "two_stage_400", "scratch"),
    # conclusions: "whole network transfer demonstrated superiority over policy-only transfer in scenarios
    # requiring context-awareness"; context-unaware: whole "detrimental", policy-only "more effective" and
    # "enhanced generalization" (5.3: better than the baseline in and out of distribution)
    Candidate("WP1", "6", "size", "whole-model beats policy-only (context-aware)", "better", "late", "whole",
              "policy"),
    Candidate("WP2", "6", "goal", "whole-model beats policy-only (context-aware)", "better", "late", "whole",
              "policy"),
    Candidate("M3", "5.1.1", "mass", "whole-model ends below scratch (unobserved change)", "better", "fail_in",
              "scratch", "whole"),
    Candidate("PW3", "5.1.1", "mass", "policy-only beats whole-model", "better", "fail_in", "policy", "whole"),
    Candidate("PG3", "5.3", "mass", "policy-only generalizes better than scratch", "better", "fail_ood", "policy",
              "scratch"),
]
# The recommended primary family: one endpoint per claim, the candidates with power >= 0.6 at their plan
# effect at n = 12 (either way), the best-powered endpoint where a claim has several (W1 over W1a, W2e over W2,
# C1a over C1 / C1o, F2e over F2 / F2a), and X2 / P2, whose margins are met at a true difference of 0. W1j is
# near-certain (and the zero-shot level does not depend on the fine-tuning pipeline): under Holm a claim that
# is rejected first costs the others nothing, so the worst case alpha / K understates their power.
RECOMMENDED = ["W1j", "W1", "W2e", "P2", "X2", "C1a", "F2e", "WP2", "M3", "PG3"]

# The confirmatory design's runs per seed: target-task conditions (the paper's pipeline for fine-tuning) and
# the sources they need. "full" runs every condition a candidate names; "recommended" those RECOMMENDED names.
DESIGNS = {
    "full": {"size": ["scratch", "whole", "policy", "two_stage_middle"],
             "goal": ["scratch", "whole", "policy", "across_whole", "three_stage"],
             "mass": ["scratch", "whole", "policy", "two_stage_400"]},
}
SOURCE_OF = {"whole": "fixed", "policy": "fixed", "across_whole": "grasp"}


# ------------------------------------------------------------------------------------------------------------
# Data


def load() -> tuple[definition.Study, dict[str, dict[str, dict[int, float]]], dict]:
    """Per task, per condition, per endpoint: {seed: value} (small_ln's 150 k runs), and the loaded tasks."""
    study = definition.load_study(STUDY_FILE)
    values: dict[str, dict[str, dict[str, dict[int, float]]]] = {}
    tasks = {}
    for task in BUDGETS:
        data = report.load_task(study, RESULTS, task)
        tasks[task] = data
        e = data.endpoints
        per = values.setdefault(task, {})
        for cond, runs in data.runs.items():
            out = per.setdefault(cond, {})
            for ep in ("jump", "late", "in", "ood", "early_eval"):
                out[ep] = e.of(cond, ep)
            out["ttt0"], out["fail_in"], out["fail_ood"], out["eval_auc"] = {}, {}, {}, {}
            for r in runs:
                # the deterministic evaluations during training (10 episodes each 10 k, on the target task)
                out["eval_auc"][r.seed] = float(np.mean([v for step, v in r.eval_curve if 0 < step <= e.budget]))
                if e.reached[cond][r.seed]:  # from env step 0: the earlier stages' steps count
                    start = float(r.switches[-1]) if r.switches else 0.0
                    out["ttt0"][r.seed] = min(e.budget, start + e.values[cond][r.seed]["ttt"])
                else:
                    out["ttt0"][r.seed] = e.budget
                for split in ("in", "ood"):
                    if split in r.evaluation:
                        out[f"fail_{split}"][r.seed] = 1.0 - float(r.evaluation[split]["success_mean"])
    return study, values, tasks


def mean_sd(v: dict[int, float]) -> tuple[float, float, int]:
    x = np.array(list(v.values()), float)
    return float(x.mean()), float(x.std(ddof=1)) if len(x) > 1 else float("nan"), len(x)


# ------------------------------------------------------------------------------------------------------------
# Power


def t_crit(alpha: float, df: float) -> float:
    return float(st.t.ppf(1 - alpha / 2, df))


def power_better(delta: float, sd: float, n: int, alpha: float) -> float:
    """Two-sided Welch t at alpha with equal SDs and n: P(reject) at true gain delta (either direction)."""
    df, se = 2 * n - 2, sd * math.sqrt(2 / n)
    c, nc = t_crit(alpha, df), abs(delta) / se
    wrong_way = float(st.nct.cdf(-c, df, nc))  # rejecting in the other direction: NaN in the far tail
    return float(st.nct.sf(c, df, nc)) + (wrong_way if math.isfinite(wrong_way) else 0.0)


def power_no_gain(delta: float, m: float, sd: float, n: int, alpha: float) -> float:
    """P(the upper end of the two-sided 1 - alpha interval lies below +m) at true gain delta."""
    df, se = 2 * n - 2, sd * math.sqrt(2 / n)
    return float(st.nct.cdf(-t_crit(alpha, df), df, (delta - m) / se))


def power_matches(delta: float, m: float, sd: float, n: int, alpha: float) -> float:
    """P(the two-sided 1 - alpha interval lies within (-m, +m)) at true difference delta."""
    df, se = 2 * n - 2, sd * math.sqrt(2 / n)
    c = t_crit(alpha, df)
    return max(0.0, float(st.nct.cdf(-c, df, (delta - m) / se) + st.nct.sf(c, df, (delta + m) / se) - 1))


def detectable(kind: str, sd: float, n: int, alpha: float) -> float:
    """'better': the smallest gain found with 80 % power; margin claims: the smallest margin met with 80 % power
    where the true difference is 0."""
    if kind == "better":
        f = lambda d: power_better(d, sd, n, alpha) - POWER  # noqa: E731
    elif kind == "no_gain":
        f = lambda m: power_no_gain(0.0, m, sd, n, alpha) - POWER  # noqa: E731
    else:
        f = lambda m: power_matches(0.0, m, sd, n, alpha) - POWER  # noqa: E731
    return float(optimize.brentq(f, 1e-6 * sd, 15 * sd))


def margin(b: float, ceiling: float = 1.0) -> float:
    """A quarter of the reference level's headroom on its nearer side, at least 5 % of the scale: fractional
    success and failure rates on [0, 1], a time to threshold on [0, budget]."""
    return max(0.05 * ceiling, 0.25 * min(b, ceiling - b))


@dataclass
class Planned:
    c: Candidate
    sd_a: float
    sd_b: float
    n_a: int
    n_b: int
    mean_a: float
    mean_b: float
    observed: float  # at 150 k, the gain of a over b
    effect: float  # the planning effect (task 1 scaled to 300 k)
    sd: float  # the planning SD
    m: float  # the margin (for "better" claims the smallest gain of interest: within +-m is "no effect")
    unit: str


def plan(c: Candidate, values) -> Planned:
    ma, sa, na = mean_sd(values[c.task][c.a][c.endpoint])
    mb, sb, nb = mean_sd(values[c.task][c.b][c.endpoint])
    observed = (mb - ma) if c.endpoint in LOWER_IS_BETTER else (ma - mb)
    sd, effect = max(sa, sb), observed
    unit = "k steps" if c.endpoint.startswith("ttt") else ""
    b_level = mb
    if c.task == "size" and c.endpoint != "jump":  # the zero-shot level is measured before any update
        if c.endpoint.startswith("ttt"):
            sd, effect = sd * SIZE_300K["scale_ttt"], effect * SIZE_300K["scale_ttt"]
        else:
            sd, effect = sd * SIZE_300K["sd_frac"], effect * SIZE_300K["effect_frac"]
            if c.b == "scratch" and c.endpoint == "late":
                b_level = SIZE_300K["baseline"]
    if c.endpoint.startswith("ttt"):
        scale = SIZE_300K["scale_ttt"] if c.task == "size" else 1.0
        m = margin(b_level * scale, BUDGETS[c.task])
    else:
        m = margin(b_level)
    return Planned(c, sa, sb, na, nb, ma, mb, observed, effect, sd, m, unit)


def fmt(x: float, unit: str) -> str:
    if unit:
        return f"{x / 1000:+.0f}k" if abs(x) >= 1000 else f"{x / 1000:+.1f}k"
    return f"{x:+.3f}"


def fmt_sd(x: float, unit: str) -> str:
    return f"{x / 1000:.1f}k" if unit else f"{x:.3f}"


def power_of(p: Planned, n: int, alpha: float) -> float:
    if p.c.kind == "better":
        return power_better(p.effect, p.sd, n, alpha)
    if p.c.kind == "no_gain":
        return power_no_gain(p.effect, p.m, p.sd, n, alpha)
    return power_matches(p.effect, p.m, p.sd, n, alpha)


def direction(p: Planned) -> str:
    if p.c.kind == "better":
        return "for" if p.effect > 0 else "AGAINST"
    if p.c.kind == "no_gain":
        return "for" if p.effect < p.m else "AGAINST"
    return "for" if abs(p.effect) < p.m else "AGAINST"


def claims_table(planned: list[Planned], alpha_step: float, k: int) -> list[str]:
    head = ("| id | § | task | claim (a vs b) | endpoint | kind | SD a / b (n) | plan SD | observed (150 k) | "
            "plan effect | " + " | ".join(f"MDE n={n}" for n in NS) + " | " + " | ".join(f"pow n={n}" for n in NS)
            + " |")
    lines = [f"### Candidate primary claims: worst-case Holm level alpha/K = 0.05/{k} = {alpha_step:.4f}", "",
             "MDE: the smallest gain found with 80 % power (for no_gain / matches: the smallest margin met with "
             "80 % power at a true difference of 0); pow: the power at the plan effect (for margin claims: of "
             "agreeing, with the margin m shown under kind). AGAINST: the plan effect points against the paper, "
             "and pow is the power of finding it so.", "", head, "|" + "---|" * (10 + 2 * len(NS))]
    for p in planned:
        c = p.c
        kind = f"{c.kind} (m={fmt_sd(p.m, p.unit)})"
        sds = f"{fmt_sd(p.sd_a, p.unit)} / {fmt_sd(p.sd_b, p.unit)} ({p.n_a}, {p.n_b})"
        mdes = [fmt(detectable(c.kind, p.sd, n, alpha_step), p.unit).lstrip("+") for n in NS]
        pows = [f"{power_of(p, n, alpha_step):.2f}" for n in NS]
        lines.append(f"| {c.cid} | {c.section} | {TASK_NO[c.task]} | {c.text} ({c.a} vs {c.b}) | {LABELS[c.endpoint]} "
                     f"| {kind} | {sds} | {fmt_sd(p.sd, p.unit)} | {fmt(p.observed, p.unit)} | "
                     f"{fmt(p.effect, p.unit)} {direction(p)} | " + " | ".join(mdes) + " | " + " | ".join(pows) + " |")
    return lines


# ------------------------------------------------------------------------------------------------------------
# Rates and budget


@dataclass
class Population:
    group: str
    condition: str
    seeds: list[int]
    steps: int
    wall: float
    updates_per_step: float
    seed_steps: list[int]

    @property
    def rate(self) -> float:
        return self.steps / self.wall


def populations() -> list[Population]:
    """small_ln's populations: a condition's consecutive seed block (0-4, 5-9) trained in one process; its wall
    time is its slowest member's wall_time_s (the members of one process share the clock)."""
    out = []
    for group_dir in sorted(RESULTS.iterdir()):
        for cond_dir in sorted(p for p in group_dir.iterdir() if p.is_dir()):
            runs = []
            for seed_dir in sorted(cond_dir.glob("seed=*")):
                s = json.loads((seed_dir / "summary.json").read_text())
                runs.append((int(seed_dir.name.split("=")[1]), s))
            blocks: dict[int, list] = {}
            for seed, s in runs:
                blocks.setdefault(seed // 5, []).append((seed, s))
            for block in blocks.values():
                steps = sum(s["env_steps"] for _, s in block)
                updates = sum(s["updates"] for _, s in block)
                out.append(Population(group_dir.name, cond_dir.name, [x for x, _ in block], steps,
                                      max(s["wall_time_s"] for _, s in block), updates / steps,
                                      [s["env_steps"] for _, s in block]))
    return out


def rate_table(pops: list[Population]) -> tuple[list[str], dict[str, tuple[float, float]]]:
    """Per task the median and the slowest rate of the populations with scratch's updates per env step."""
    rates: dict[str, tuple[float, float]] = {}
    lines = ["### Training rates in small_ln (one population of 5 seeds = one one-thread job, beside another)", "",
             "| group | populations (condition seeds: env steps/s per job) | rate used: median "
             "| pessimistic: slowest |",
             "|---|---|---|---|"]
    for group in ("pretrain", "size", "goal", "mass"):
        mine = [p for p in pops if p.group == group]
        if group == "pretrain":
            for cond in ("fixed", "grasp"):
                ps = [p for p in mine if p.condition == cond]
                r = [p.rate for p in ps]
                rates[cond] = (statistics.median(r), min(r))
                steps = [x for p in ps for x in p.seed_steps]
                walls = [p.wall for p in ps]
                lines.append(f"| pretrain/{cond} | " + ", ".join(
                    f"seeds {p.seeds[0]}-{p.seeds[-1]}: {p.rate:.0f} ({p.steps / len(p.seeds) / 1000:.0f} k steps "
                    f"per seed, {p.wall / 60:.1f} min)" for p in ps)
                    + f" | {rates[cond][0]:.0f} | {rates[cond][1]:.0f} |")
                rates[cond + "_steps"] = (float(np.mean(steps)), float(np.max(steps)))
                rates[cond + "_wall"] = (float(np.mean(walls)), float(np.max(walls)))
            continue
        base = statistics.median(p.updates_per_step for p in mine if p.condition == "scratch")
        eligible = [p for p in mine if abs(p.updates_per_step - base) < 0.01]
        r = [p.rate for p in eligible]
        rates[group] = (statistics.median(r), min(r))
        listed = ", ".join(f"{p.condition} {p.seeds[0]}-{p.seeds[-1]}: {p.rate:.0f}"
                           + ("" if p in eligible else f" (left out: {p.updates_per_step:.2f} updates/step)")
                           for p in mine)
        lines.append(f"| {group} | {listed} | {rates[group][0]:.0f} | {rates[group][1]:.0f} |")
    return lines, rates


def design_seconds(design: dict[str, list[str]], n: int, rates, eval_rate: float, startup: float,
                   which: int) -> tuple[float, int, float]:
    """(wall seconds on 2 lanes, env steps, job-seconds) of the design at n seeds; which = 0 median, 1 slowest."""
    sources = sorted({SOURCE_OF[c] for conds in design.values() for c in conds if c in SOURCE_OF})
    units, needs, steps = [], [], 0
    index = {}
    for src in sources:  # a source population of n; its stopping steps as small_ln's mean (fixed: stop_at)
        per_seed = rates[src + "_steps"][0]
        index[src] = len(units)
        units.append(startup + n * per_seed / rates[src][which])
        needs.append(set())
        steps += int(n * per_seed)
    target = []
    for task, conds in design.items():
        for cond in conds:
            seconds = startup + n * BUDGETS[task] / rates[task][which]
            target.append((seconds, {index[SOURCE_OF[cond]]} if cond in SOURCE_OF else set()))
            steps += n * BUDGETS[task]
    target.sort(key=lambda t: -t[0])  # longest first, as the study orders its units
    for seconds, need in target:
        units.append(seconds)
        needs.append(need)
    train = makespan_with_needs(units, needs, 2)
    runs = n * sum(len(c) for c in design.values())
    eval_steps = runs * 2 * 100 * 125 + n * len(sources) * 100 * 125  # in + ood per target run; in per source
    evaluate = eval_steps / eval_rate / 2 + (runs + n * len(sources)) * startup / 2 / 2
    return train + evaluate, steps, sum(units)


def budget_tables(designs, rates, study) -> list[str]:
    eval_rate = float(study.rate["eval_steps_per_s"])
    startup = float(study.rate["startup_s"])
    lines = ["### Env steps per condition and seed", "",
             "| run | env steps per seed | source |", "|---|---|---|"]
    lines.append(f"| pretrain/fixed (stop_at 0.9, cap 600 k) | {rates['fixed_steps'][0] / 1000:.0f} k "
                 f"(small_ln: mean of 10, max {rates['fixed_steps'][1] / 1000:.0f} k) | - |")
    lines.append(f"| pretrain/grasp | {rates['grasp_steps'][0] / 1000:.0f} k | - |")
    for task, conds in designs["full"].items():
        for cond in conds:
            lines.append(f"| task {TASK_NO[task]} ({task})/{cond} | {BUDGETS[task] / 1000:.0f} k | "
                         f"{SOURCE_OF.get(cond, '-')} |")
    lines += ["", f"### Wall time of the whole confirmatory design on 2 parallel one-thread jobs (training + final "
              f"evaluations at {eval_rate:.0f} env steps/s)", "",
              "| design | n | runs | env steps | job-hours | wall h (median rate) | wall h (slowest rate) | "
              "fits 10-12 h |", "|---|---|---|---|---|---|---|---|"]
    for name, design in designs.items():
        for n in NS:
            wall, steps, job_s = design_seconds(design, n, rates, eval_rate, startup, 0)
            wall_slow, _, _ = design_seconds(design, n, rates, eval_rate, startup, 1)
            runs = n * (sum(len(c) for c in design.values())
                        + len({SOURCE_OF[c] for cs in design.values() for c in cs if c in SOURCE_OF}))
            fits = "yes" if wall_slow <= 12 * 3600 else ("at median rate" if wall <= 12 * 3600 else "no")
            lines.append(f"| {name} | {n} | {runs} | {steps / 1e6:.2f} M | {job_s / 3600:.1f} | {wall / 3600:.1f} | "
                         f"{wall_slow / 3600:.1f} | {fits} |")
    return lines


def recommended_table(planned: list[Planned], n_rec: tuple[int, ...], alpha_step: float, k: int) -> list[str]:
    lines = [f"### Recommended family (K = {k}, worst-case step alpha/K = {alpha_step:.4f})", "",
             "| id | task | claim | endpoint | test | margin | plan effect | " +
             " | ".join(f"MDE n={n}" for n in n_rec) + " | " + " | ".join(f"pow n={n}" for n in n_rec)
             + " | matches / no-gain at true 0: pow " + " / ".join(f"n={n}" for n in n_rec) + " |",
             "|" + "---|" * (8 + 2 * len(n_rec))]
    for p in planned:
        c = p.c
        test = {"better": "Welch, two-sided", "no_gain": "upper end < +m", "matches": "interval in (-m, +m)"}[c.kind]
        mdes = [fmt(detectable(c.kind, p.sd, n, alpha_step), p.unit).lstrip("+") for n in n_rec]
        pows = [f"{power_of(p, n, alpha_step):.2f}" for n in n_rec]
        if c.kind == "no_gain":
            zero = " / ".join(f"{power_no_gain(0.0, p.m, p.sd, n, alpha_step):.2f}" for n in n_rec)
        elif c.kind == "matches":
            zero = " / ".join(f"{power_matches(0.0, p.m, p.sd, n, alpha_step):.2f}" for n in n_rec)
        else:
            zero = "-"
        lines.append(f"| {c.cid} | {TASK_NO[c.task]} | {c.text} ({c.a} vs {c.b}) | {LABELS[c.endpoint]} | {test} | "
                     f"{fmt_sd(p.m, p.unit)} | {fmt(p.effect, p.unit)} {direction(p)} | "
                     + " | ".join(mdes) + " | " + " | ".join(pows) + f" | {zero} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--family-size", type=int, default=len(RECOMMENDED), help="K for Holm's first step")
    parser.add_argument("--alpha", type=float, default=0.05, help="family-wise error rate")
    args = parser.parse_args(argv)
    k = args.family_size
    alpha_step = args.alpha / k
    study, values, tasks = load()
    planned = [plan(c, values) for c in CANDIDATES]
    pops = populations()
    rate_lines, rates = rate_table(pops)
    needed = {}
    for cid in RECOMMENDED:
        c = next(x for x in CANDIDATES if x.cid == cid)
        needed.setdefault(c.task, set()).update({c.a, c.b})
    designs = {"full": DESIGNS["full"],
               "recommended": {t: [c for c in DESIGNS["full"][t] if c in needed.get(t, set())] for t in BUDGETS}}
    n_runs = sum(len(group) for data in tasks.values() for group in data.runs.values())
    out = [f"## Power and budget for the confirmatory study (from results/small_ln, {n_runs} target runs)", ""]
    out += claims_table(planned, alpha_step, k) + [""]
    out += rate_lines + [""]
    out += budget_tables(designs, rates, study) + [""]
    out += recommended_table([p for p in planned if p.c.cid in RECOMMENDED], (10, 12, 15), alpha_step, k)
    out += ["", "Left out of the family (secondary, reported beside it), with their power at n = 12: " + "; ".join(
        f"{p.c.cid} {power_of(p, 12, alpha_step):.2f}" for p in planned if p.c.cid not in RECOMMENDED) + ".",
        "Conditions the family does not need, per seed: " + "; ".join(
            f"task {TASK_NO[t]} {c} ({BUDGETS[t] // 1000} k)" for t in BUDGETS for c in DESIGNS["full"][t]
            if c not in designs["recommended"][t]) + "."]
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
