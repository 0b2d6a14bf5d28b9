"""The findings report of a study (`python -m trifinger_mj.study`): each of the paper's claims beside our
measurement, with 95 % bootstrap intervals and a verdict by a stated rule, and figures laid out like the
paper's. Built from the exported results alone (results/<study>/<group>/<condition>/seed=K/), so that a fresh
clone without runs/ rebuilds it (`--report-only`).

Per seed, on the training curve (last-step fractional success per episode, smoothed by a rolling mean of
`window` episodes; trifinger_mj.analyze.per_seed_metrics): start (the first window of the target task's
episodes), final (the last window), area (the curve's mean over the run), early (its mean over the first
`early_fraction` of the budget), time to threshold (env steps until the target task's curve first reaches the
threshold; a run that never does counts with its length), and the final evaluation's in- and out-of-
distribution fractional success. Differences between two conditions are bootstrapped with both groups
resampled (trifinger_mj.metrics.bootstrap_compare).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from trifinger_mj import analyze, metrics
from trifinger_mj.study.definition import strategy_of

TASK_TITLES = {"size": "task 1 (random size)", "goal": "task 2 (random goal)", "mass": "task 3 (random mass, hidden)"}
TASK_NUMBERS = {"size": 1, "goal": 2, "mass": 3}
METRIC_LABELS = {"start": "start", "final": "final (asymptote)", "area": "area (mean over the run)",
                 "early": "early area", "early_eval": "early evaluations on the target task",
                 "ttt": "time to threshold", "ttt_charged": "time to threshold, charged",
                 "in": "in-distribution evaluation", "ood": "out-of-distribution evaluation"}
LOWER_IS_BETTER = ("ttt", "ttt_charged")
STRATEGIES = ("fine-tuning", "2-stage curriculum", "3-stage curriculum")

# Verdict rules: the gain is "a minus b" where higher is better (b minus a for time to threshold), and
# [lo, hi] its 95 % bootstrap interval; m is the margin of the metric (report.margin in fractional success,
# report.steps_margin of the budget for time to threshold).
RULES = {
    "better": "a is better than b: agrees if the interval of the gain lies above 0, disagrees if below 0, "
              "else inconclusive",
    "no_gain": "a brings no gain over b: disagrees if the interval of the gain lies above 0 (a significant gain), "
               "agrees if it lies below +m (any gain is smaller than the margin), else inconclusive",
    "matches": "a matches b: agrees if the interval of the difference lies within (-m, +m), disagrees if it lies "
               "beyond +m or below -m, else inconclusive",
    "not_worse": "a is at least as good as b: agrees if the interval of the gain lies above -m, disagrees if it "
                 "lies below -m, else inconclusive",
}


@dataclass
class Claim:
    number: str
    task: str
    text: str  # the paper's claim in one sentence
    kind: str  # a key of RULES
    comparisons: list[tuple[str, str, str]]  # (metric, a, b); a or b "best:<strategy>"
    context: list[tuple[str, str, str]] = field(default_factory=list)  # shown, not judged
    note: str = ""


CLAIMS = [
    Claim("1", "size", "Whole-model transfer from the fixed push gives a jump start on task 1.", "better",
          [("start", "whole", "baseline")]),
    Claim("2", "size", "Whole-model transfer converges faster than learning from scratch on task 1.", "better",
          [("ttt", "whole", "baseline")], [("ttt_charged", "whole", "baseline"), ("area", "whole", "baseline")]),
    Claim("3", "goal", "Whole-model transfer gives a jump start on task 2.", "better",
          [("start", "whole", "baseline")]),
    Claim("4", "goal", "Whole-model transfer converges faster than learning from scratch on task 2.", "better",
          [("ttt", "whole", "baseline")], [("ttt_charged", "whole", "baseline"), ("area", "whole", "baseline")]),
    Claim("5", "goal", "Whole-model transfer reaches a higher asymptote than learning from scratch on task 2.",
          "better", [("final", "whole", "baseline")]),
    Claim("6", "size", "Policy-only transfer brings no significant gain on task 1 (start, speed, asymptote).",
          "no_gain", [("start", "policy", "baseline"), ("ttt", "policy", "baseline"), ("final", "policy", "baseline")]),
    Claim("7", "goal", "Policy-only transfer brings no significant gain on task 2 (start, speed, asymptote).",
          "no_gain", [("start", "policy", "baseline"), ("ttt", "policy", "baseline"), ("final", "policy", "baseline")]),
    Claim("8", "mass", "On task 3 (mass hidden) policy-only transfer does better than whole-model transfer.",
          "better", [("area", "policy", "whole")], [("final", "policy", "whole")]),
    Claim("9", "mass", "On task 3 whole-model transfer gives a jump start ...", "better",
          [("start", "whole", "baseline")]),
    Claim("10", "mass", "... then oscillates and ends below the baseline.", "better",
          [("final", "baseline", "whole")]),
    Claim("11", "goal", "Across-task whole-model fine-tuning (grasp pre-training, a tenth of the steps) matches "
          "within-task whole-model fine-tuning on task 2.", "matches", [("final", "across_whole", "whole")],
          [("area", "across_whole", "whole"), ("ttt", "across_whole", "whole"),
           ("ttt_charged", "across_whole", "whole")]),
    Claim("12", "goal", "Across-task policy-only fine-tuning matches within-task policy-only fine-tuning on task 2.",
          "matches", [("final", "across_policy", "policy")],
          [("area", "across_policy", "policy"), ("ttt", "across_policy", "policy"),
           ("ttt_charged", "across_policy", "policy")]),
    Claim("13", "size", "The 3-stage curriculum helps early on task 1 ...", "better",
          [("early", "three_stage", "baseline")], [("early_eval", "three_stage", "baseline")],
          note="a curriculum's early curve is its easier first stage, as in the paper's figures"),
    Claim("14", "size", "... but not in time to threshold ...", "no_gain", [("ttt", "three_stage", "baseline")]),
    Claim("15", "size", "... nor in asymptotic performance.", "no_gain", [("final", "three_stage", "baseline")]),
    Claim("16", "size", "The middle switch point of the 2-stage curriculum beats the early and the late one on task 1 "
          "(time to threshold and asymptote).", "better",
          [("ttt", "two_stage_middle", "two_stage_early"), ("final", "two_stage_middle", "two_stage_early"),
           ("ttt", "two_stage_middle", "two_stage_late"), ("final", "two_stage_middle", "two_stage_late")]),
    Claim("17", "size", "The 2-stage curriculum is the best strategy on task 1.", "better",
          [("area", "best:2-stage curriculum", "best:fine-tuning"),
           ("area", "best:2-stage curriculum", "best:3-stage curriculum"),
           ("area", "best:2-stage curriculum", "baseline")]),
    Claim("18", "mass", "The 2-stage curriculum is the best strategy on task 3.", "better",
          [("area", "best:2-stage curriculum", "best:fine-tuning"),
           ("area", "best:2-stage curriculum", "best:3-stage curriculum"),
           ("area", "best:2-stage curriculum", "baseline")]),
    Claim("19", "goal", "Fine-tuning is the best strategy on task 2.", "better",
          [("area", "best:fine-tuning", "best:2-stage curriculum"),
           ("area", "best:fine-tuning", "best:3-stage curriculum"), ("area", "best:fine-tuning", "baseline")]),
    Claim("20", "goal", "The 3-stage curriculum does better than the 2-stage one on task 2.", "better",
          [("area", "three_stage", "best:2-stage curriculum")]),
    Claim("21", "size", "Each strategy's best condition generalizes at least as well as the baseline out of "
          "distribution on task 1.", "not_worse",
          [("ood", "best:fine-tuning", "baseline"), ("ood", "best:2-stage curriculum", "baseline"),
           ("ood", "best:3-stage curriculum", "baseline")], [("in", "best:fine-tuning", "baseline")]),
    Claim("22", "goal", "Fine-tuning generalizes at least as well as the baseline out of distribution on task 2 (the "
          "paper leaves curricula out there).", "not_worse", [("ood", "best:fine-tuning", "baseline")],
          [("ood", "best:2-stage curriculum", "baseline"), ("ood", "best:3-stage curriculum", "baseline")]),
    Claim("23", "mass", "Each strategy's best condition generalizes at least as well as the baseline out of "
          "distribution on task 3.", "not_worse",
          [("ood", "best:fine-tuning", "baseline"), ("ood", "best:2-stage curriculum", "baseline"),
           ("ood", "best:3-stage curriculum", "baseline")], [("in", "best:fine-tuning", "baseline")]),
]


# ----------------------------------------------------------------------------------------------------------
# Per-seed metrics


@dataclass
class TaskData:
    task: str
    runs: dict[str, list[analyze.Run]]  # condition -> runs (exported)
    seeds: dict[str, list[dict[str, float]]]  # condition -> per-seed metrics
    threshold: float | None
    budget: float  # the baseline's (or the longest) run length in env steps
    threshold_rule: str
    other_budget: list[str] = field(default_factory=list)  # exported runs of another budget, left out


def per_seed(run: analyze.Run, window: int, threshold: float | None, early_fraction: float) -> dict[str, float]:
    length = float(run.summary.get("env_steps") or run.steps[-1])
    out: dict[str, float] = {"length": length}
    if threshold is not None:
        plain = analyze.per_seed_metrics(run, window, threshold, count_source_steps=False)
        charged = analyze.per_seed_metrics(run, window, threshold, count_source_steps=True)
        out["start"], out["final"], out["area"] = plain["start"], plain["final"], plain["area"]
        out["ttt"] = plain["length"] if plain["time_to_threshold"] is None else plain["time_to_threshold"]
        out["ttt_charged"] = charged["length"] if charged["time_to_threshold"] is None else charged["time_to_threshold"]
        out["reached"] = float(plain["time_to_threshold"] is not None)
    else:
        basic = analyze.per_seed_metrics(run, window, 2.0, count_source_steps=False)  # never reached
        out["start"], out["final"], out["area"] = basic["start"], basic["final"], basic["area"]
    out["early"] = metrics.area_under_curve(run.steps, run.values, window, horizon=early_fraction * length)
    early_evals = [value for step, value in run.eval_curve if step <= early_fraction * length]
    if early_evals:  # the evaluations during training, always on the target task
        out["early_eval"] = float(np.mean(early_evals))
    out["source_steps"] = float(run.source_steps)
    for split in ("in", "ood"):
        if split in run.evaluation:
            out[split] = float(run.evaluation[split]["fractional_success_mean"])
    return out


def load_task(study, results_dir: Path, task: str) -> TaskData:
    settings = study.report
    folder = Path(results_dir) / task
    runs: dict[str, list[analyze.Run]] = {}
    other_budget = []
    wanted = study.tasks[task].total_steps
    if folder.is_dir():
        for run in analyze.find_runs([folder], settings["metric"]):
            if run.condition not in study.conditions:
                continue
            if wanted and run.summary.get("env_steps") != wanted:  # an export from before a budget change
                steps = run.summary.get("env_steps")
                other_budget.append(f"{run.condition}/seed={run.seed} "
                                    + (f"({steps:,} env steps)" if isinstance(steps, int) else "(no summary)"))
                continue
            runs.setdefault(run.condition, []).append(run)
    for group in runs.values():
        group.sort(key=lambda r: r.seed)
    window, early = int(settings["window"]), float(settings["early_fraction"])
    baseline = settings["baseline"]
    lengths = [float(r.summary.get("env_steps") or r.steps[-1]) for r in runs.get(baseline, [])] or \
              [float(r.summary.get("env_steps") or r.steps[-1]) for g in runs.values() for r in g] or [0.0]
    budget = max(lengths)
    threshold, rule = None, "not set: the baseline has not run yet"
    given = settings.get("threshold")
    if isinstance(given, dict):
        given = given.get(task)
    if given is not None:
        threshold, rule = float(given), f"{float(given):g} (set in the study)"
    elif baseline in runs:
        finals = [analyze.per_seed_metrics(r, window, 2.0, False)["final"] for r in runs[baseline]]
        level = float(settings["threshold_of_baseline"]) * float(np.mean(finals))
        threshold = max(float(settings["threshold_floor"]), level)
        rule = (f"{threshold:.3f}: {settings['threshold_of_baseline']:g} x the baseline's mean final "
                f"{np.mean(finals):.3f}, at least {settings['threshold_floor']:g}")
    seeds = {c: [per_seed(r, window, threshold, early) for r in group] for c, group in runs.items()}
    return TaskData(task, runs, seeds, threshold, budget, rule, sorted(other_budget))


# ----------------------------------------------------------------------------------------------------------
# Comparisons and verdicts


def strategy_members(study, strategy: str, task: str) -> list[str]:
    return [name for name, cond in study.conditions.items()
            if strategy_of(cond, study) == strategy and (cond.tasks is None or task in cond.tasks)]


def best_of(study, data: TaskData, strategy: str) -> str | None:
    """The strategy's condition with the highest mean area on this task (None if none has results)."""
    candidates = [c for c in strategy_members(study, strategy, data.task) if data.seeds.get(c)]
    if not candidates:
        return None
    return max(candidates, key=lambda c: np.mean([m["area"] for m in data.seeds[c]]))


def resolve(study, data: TaskData, name: str) -> tuple[str | None, str]:
    """A claim's condition reference as (condition or None, why it is missing)."""
    if name == "baseline":
        name = study.report["baseline"]
    if name.startswith("best:"):
        strategy = name[5:]
        if not strategy_members(study, strategy, data.task):
            return None, f"no {strategy} condition in this study"
        best = best_of(study, data, strategy)
        return best, f"no {strategy} condition has run yet"
    if name not in study.conditions or (study.conditions[name].tasks is not None
                                        and data.task not in study.conditions[name].tasks):
        return None, f"{name} is not a condition of this study on {data.task}"
    return (name if data.seeds.get(name) else None), f"{name} has not run yet"


def compare(data: TaskData, metric: str, a: str, b: str) -> dict[str, Any] | None:
    """The gain of a over b in `metric` (positive: a is better), with its bootstrap CI; None if a metric is missing."""
    va = [m[metric] for m in data.seeds[a] if metric in m]
    vb = [m[metric] for m in data.seeds[b] if metric in m]
    if not va or not vb:
        return None
    if metric in LOWER_IS_BETTER:
        gain, lo, hi = metrics.bootstrap_compare(vb, va)
    else:
        gain, lo, hi = metrics.bootstrap_compare(va, vb)
    reached = {c: int(sum(m.get("reached", 0) for m in data.seeds[c])) for c in (a, b)}
    return {"metric": metric, "a": a, "b": b, "gain": gain, "lo": lo, "hi": hi, "a_mean": float(np.mean(va)),
            "b_mean": float(np.mean(vb)), "n_a": len(va), "n_b": len(vb), "reached": reached}


def margin_of(study, data: TaskData, metric: str) -> float:
    if metric in LOWER_IS_BETTER:
        return float(study.report["steps_margin"]) * data.budget
    return float(study.report["margin"])


def verdict(kind: str, lo: float, hi: float, m: float) -> str:
    if any(math.isnan(v) for v in (lo, hi)):
        return "inconclusive"
    if kind == "better":
        return "agrees" if lo > 0 else "disagrees" if hi < 0 else "inconclusive"
    if kind == "no_gain":
        return "disagrees" if lo > 0 else "agrees" if hi < m else "inconclusive"
    if kind == "matches":
        return "agrees" if -m < lo and hi < m else "disagrees" if lo >= m or hi <= -m else "inconclusive"
    if kind == "not_worse":
        return "agrees" if lo > -m else "disagrees" if hi < -m else "inconclusive"
    raise ValueError(f"unknown claim kind {kind!r}")


def combine(verdicts: list[str]) -> str:
    """One verdict for a claim judged on several comparisons: all agree -> agrees; any disagrees -> disagrees."""
    if verdicts and all(v == "agrees" for v in verdicts):
        return "agrees"
    return "disagrees" if "disagrees" in verdicts else "inconclusive"


def steps_text(value: float, signed: bool = False) -> str:
    """Env steps, in thousands from 10,000 on: 84 k, 4.2 k, 150."""
    sign = "+" if signed else ""
    if abs(value) >= 9999.5:
        return f"{value / 1000:{sign}.0f} k"
    if abs(value) >= 999.5:
        return f"{value / 1000:{sign}.1f} k"
    return f"{value:{sign}.0f}"


def _fmt(metric: str, value: float, signed: bool = False) -> str:
    if metric in LOWER_IS_BETTER:
        return steps_text(value, signed)
    return f"{value:+.3f}" if signed else f"{value:.3f}"


def describe(study, data: TaskData, c: dict[str, Any], judged: str | None) -> str:
    metric = c["metric"]
    label = METRIC_LABELS[metric]
    if metric in LOWER_IS_BETTER:
        label += f" {data.threshold:.2f}"
    lower = " (steps saved)" if metric in LOWER_IS_BETTER else ""

    def side(name: str, mean: float, n: int) -> str:
        bound = ""
        if metric in LOWER_IS_BETTER and c["reached"][name] < n:
            bound = f" (>=; {c['reached'][name]}/{n} reached)"
        return f"{name} {_fmt(metric, mean)}{bound}"

    text = (f"{label}: {side(c['a'], c['a_mean'], c['n_a'])} vs {side(c['b'], c['b_mean'], c['n_b'])}; gain{lower} "
            f"{_fmt(metric, c['gain'], True)} [{_fmt(metric, c['lo'], True)}, {_fmt(metric, c['hi'], True)}]"
            f" (n = {c['n_a']}, {c['n_b']})")
    return text + (f": {judged}" if judged else "")


@dataclass
class ClaimResult:
    claim: Claim
    verdict: str  # agrees / disagrees / inconclusive / not run yet
    lines: list[str]
    missing: str = ""


def judge(study, tasks: dict[str, TaskData], claim: Claim) -> ClaimResult:
    if claim.task not in study.tasks:
        return ClaimResult(claim, "not run yet", [], f"task {claim.task} is not in this study")
    data = tasks[claim.task]
    if data.threshold is None and any(m in LOWER_IS_BETTER for m, _, _ in claim.comparisons):
        return ClaimResult(claim, "not run yet", [], f"{study.report['baseline']} has not run yet (the threshold "
                                                     "is relative to it)")
    verdicts, lines = [], []
    for metric, a_ref, b_ref in claim.comparisons:
        (a, why_a), (b, why_b) = resolve(study, data, a_ref), resolve(study, data, b_ref)
        if a is None or b is None:
            return ClaimResult(claim, "not run yet", [], why_a if a is None else why_b)
        result = compare(data, metric, a, b)
        if result is None:
            what = "evaluated" if metric in ("in", "ood") else "measured"
            return ClaimResult(claim, "not run yet", [], f"{metric} not {what} yet for {a} or {b}")
        v = verdict(claim.kind, result["lo"], result["hi"], margin_of(study, data, metric))
        verdicts.append(v)
        lines.append(describe(study, data, result, v if len(claim.comparisons) > 1 else None))
    for metric, a_ref, b_ref in claim.context:
        (a, _), (b, _) = resolve(study, data, a_ref), resolve(study, data, b_ref)
        if a is not None and b is not None and (data.threshold is not None or metric not in LOWER_IS_BETTER):
            result = compare(data, metric, a, b)
            if result is not None:
                lines.append("(" + describe(study, data, result, None) + ")")
    return ClaimResult(claim, combine(verdicts), lines)


# ----------------------------------------------------------------------------------------------------------
# Figures


def _write_png(figure_fn, path: Path) -> bool:
    """Draw with figure_fn(tmp_path) and keep the new file only if its bytes differ (no needless rewrites)."""
    tmp = path.with_name(path.stem + ".tmp.png")
    path.parent.mkdir(parents=True, exist_ok=True)
    drawn = figure_fn(tmp)
    if drawn is False or not tmp.exists():
        tmp.unlink(missing_ok=True)
        return False
    if path.exists() and path.read_bytes() == tmp.read_bytes():
        tmp.unlink()
    else:
        tmp.replace(path)
    return True


FIGURE_KINDS = ("finetune", "across", "curriculum", "best", "evaluation")  # <report>_<task>_<kind>.png


def figures(study, tasks: dict[str, TaskData], docs_dir: Path) -> dict[str, list[tuple[str, str]]]:
    """Per task, the figures drawn: (caption, path relative to docs_dir)."""
    out: dict[str, list[tuple[str, str]]] = {}
    window, metric = int(study.report["window"]), study.report["metric"]
    baseline = study.report["baseline"]
    prefix = study.report_name
    images = Path(docs_dir) / "images"
    colors = {name: f"C{index % 10}" for index, name in enumerate(study.conditions)}  # the same in every figure
    for task, data in tasks.items():
        drawn = []

        def curves(names: list[str], kind: str, caption: str) -> None:
            runs = [r for n in dict.fromkeys(names) if n for r in data.runs.get(n, [])]
            if not runs:
                return
            path = images / f"{prefix}_{task}_{kind}.png"
            if _write_png(lambda p: analyze.plot_curves(runs, window, metric, p, colors=colors), path):
                drawn.append((caption, f"images/{path.name}"))

        within, across = finetune_groups(study, task)
        fine = [baseline, *within]
        curves(fine, "finetune", f"{TASK_TITLES[task]}: fine-tuning from the fixed push against learning from "
                                 "scratch (Figs 5-7)")
        if across:
            curves([*fine[1:], *across], "across", f"{TASK_TITLES[task]}: across-task (grasp) against within-task "
                                                   "fine-tuning (Fig 8), pre-training steps not drawn")
        curricula = [*strategy_members(study, "2-stage curriculum", task),
                     *strategy_members(study, "3-stage curriculum", task)]
        curves([baseline, *curricula], "curriculum", f"{TASK_TITLES[task]}: curricula, dashed lines at the switches "
                                                     "(Figs 9, 10, 12a, 13a)")
        bests = [best_of(study, data, s) for s in STRATEGIES]
        curves([baseline, *bests], "best", f"{TASK_TITLES[task]}: the best condition of each strategy "
                                           "(Figs 11, 12b, 13b)")
        evaluated = [r for n in dict.fromkeys([baseline, *bests]) if n for r in data.runs.get(n, []) if r.evaluation]
        if evaluated:
            path = images / f"{prefix}_{task}_evaluation.png"
            if _write_png(lambda p: analyze.plot_evaluation(evaluated, p), path):
                drawn.append((f"{TASK_TITLES[task]}: in- and out-of-distribution fractional success of the final "
                              "agents, each strategy's best condition (the paper's evaluation figure)",
                              f"images/{path.name}"))
        out[task] = drawn
    # figures of an earlier report that this one no longer draws would otherwise linger beside it
    kept = {Path(rel).name for drawn in out.values() for _, rel in drawn}
    for task in study.tasks:
        for kind in FIGURE_KINDS:
            stale = images / f"{prefix}_{task}_{kind}.png"
            if stale.name not in kept:
                stale.unlink(missing_ok=True)
    return out


def finetune_groups(study, task: str) -> tuple[list[str], list[str]]:
    """The task's fine-tuning conditions, split into within-task (from the pre-training most conditions start
    from, the fixed push; a tie goes to the one the study declares first) and across-task (the others)."""
    sources = [c.source for c in study.conditions.values() if c.source]
    within_source = max(study.pretrain, key=sources.count) if sources else None
    members = strategy_members(study, "fine-tuning", task)
    within = [c for c in members if study.conditions[c].source == within_source]
    return within, [c for c in members if c not in within]


# ----------------------------------------------------------------------------------------------------------
# The document


def _ci(values: list[float], digits: int = 3) -> str:
    mean, lo, hi = metrics.bootstrap_ci(values)
    if math.isnan(mean):
        return "-"
    return f"{mean:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _ci_steps(values: list[float]) -> str:
    mean, lo, hi = metrics.bootstrap_ci(values)
    return "-" if math.isnan(mean) else f"{steps_text(mean)} [{steps_text(lo)}, {steps_text(hi)}]"


def condition_table(study, data: TaskData) -> list[str]:
    lines = ["| condition | strategy | seeds | start | final | area | early | time to threshold (reached) | "
             "charged | in-distribution | out-of-distribution |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, cond in study.conditions.items():
        if cond.tasks is not None and data.task not in cond.tasks:
            continue
        seeds = data.seeds.get(name)
        if not seeds:
            lines.append(f"| {name} | {strategy_of(cond, study)} | 0 | not run yet |  |  |  |  |  |  |  |")
            continue

        def col(key: str) -> list[float]:
            return [m[key] for m in seeds if key in m]

        reached = int(sum(m.get("reached", 0) for m in seeds))
        bound = "" if reached == len(seeds) else ">= "
        ttt = "-" if data.threshold is None else f"{bound}{_ci_steps(col('ttt'))} ({reached}/{len(seeds)})"
        charged = "-" if data.threshold is None or not cond.source else _ci_steps(col("ttt_charged"))
        lines.append(f"| {name} | {strategy_of(cond, study)} | {len(seeds)} | {_ci(col('start'))} | "
                     f"{_ci(col('final'))} | {_ci(col('area'))} | {_ci(col('early'))} | {ttt} | {charged} | "
                     f"{_ci(col('in'))} | {_ci(col('ood'))} |")
    return lines


def setup_lines(study, results_dir: Path, tasks: dict[str, TaskData],
                pretrain: dict[str, list[analyze.Run]]) -> list[str]:
    s = study.report
    n_runs = sum(len(g) for d in tasks.values() for g in d.runs.values()) + sum(len(g) for g in pretrain.values())
    lines = [
        f"- Study: `{study.path.name}` ({study.description or study.name}); seeds {study.seeds}, "
        + ("trained as populations" if study.population else "one run per seed")
        + f"; {n_runs} finished runs exported to `{_rel(results_dir)}`.",
        "- Every run: `" + " ".join(study.overrides) + "` (the study's overrides, pre-training included)."
        if study.overrides else "- No study-wide overrides.",
    ]
    for name, spec in study.pretrain.items():
        steps = [r.summary.get("env_steps") for r in pretrain.get(name, [])]
        lines.append(f"- Pre-training `{name}`: `{' '.join(spec.overrides)}`"
                     + (f", {spec.total_steps:,} env steps" if spec.total_steps else "")
                     + f"; {len(steps)} finished.")
    source = ("seed K of a fine-tuning condition starts from seed K of its pre-training run (each seed replicates "
              "pre-training and fine-tuning, so the intervals carry the pre-training's spread too)"
              if study.source_seed == "same" else
              f"every seed of a fine-tuning condition starts from pre-training seed {study.source_seed}")
    lines.append(f"- Sources: {source}.")
    for task, spec in study.tasks.items():
        lines.append(f"- {TASK_TITLES[task]}: `{' '.join(['task=' + task, *spec.overrides])}`"
                     + (f", {spec.total_steps:,} env steps" if spec.total_steps else "")
                     + f"; threshold {tasks[task].threshold_rule}."
                     + (f" Left out, trained to another budget: {', '.join(tasks[task].other_budget)}."
                        if tasks[task].other_budget else ""))
    lines += [
        f"- Curves: last-step `{s['metric']}` per training episode, rolling mean of {s['window']} episodes "
        "(exported in bins, read back as episodes). Start: the target task's first window; final: the last window; "
        f"area: the curve's mean over the run; early: its mean over the first {s['early_fraction']:g} of the budget "
        "(a curriculum's curve is then on its easier first stage, as in the paper's figures; 'early evaluations' "
        "are the evaluations during training in that time, on the target task); "
        "time to threshold: env steps until the target task's curve reaches the threshold (a run that never does "
        "counts with its length: '>='); charged: plus the source's pre-training steps.",
        f"- Evaluation: the final agent's deterministic policy, {study.evaluation['episodes']} episodes per split "
        f"from seed {study.evaluation['seed']} (held out from the evaluations during training).",
        "- Intervals: 95 % percentile bootstrap (10,000 resamples); a difference resamples both groups. "
        "'best:' picks the strategy's condition with the highest mean area on the task, on the same data it is "
        "then judged on (which favours it a little).",
        f"- Margins m: {s['margin']:g} in fractional success, {s['steps_margin']:g} of the budget in time to "
        "threshold.",
    ]
    return lines


def sources_lines(study, tasks: dict[str, TaskData], pretrain) -> list[str]:
    """Each pre-training run's length, why it stopped and its held-out evaluation; then each transferred
    condition's zero-shot level on its target task (the loaded agent before any update)."""
    lines = ["| source | seed | env steps | stopped | in-distribution evaluation: fractional success, success rate |",
             "|---|---|---|---|---|"]
    for name in study.pretrain:
        for run in sorted(pretrain.get(name, []), key=lambda r: r.seed):
            stopped = run.summary.get("stopped")
            why = (f"at {stopped['env_step']:,}: {stopped['reason']} (confirmed on "
                   f"{int(stopped['confirm']['episodes'])} episodes)" if stopped else "at its budget")
            split = run.evaluation.get("in", {})
            result = (f"{split['fractional_success_mean']:.3f}, {split['success_mean']:.2f}"
                      + (f"; grasp success {split['grasp_success_mean']:.2f}" if "grasp_success_mean" in split else "")
                      + f" ({int(split['episodes'])} episodes)") if split else "not evaluated"
            lines.append(f"| {name} | {run.seed} | {int(run.summary.get('env_steps', 0)):,} | {why} | {result} |")
    rows = []
    for task, data in tasks.items():
        for condition, runs in data.runs.items():
            levels = [r.summary["transfer"]["zero_shot"]["fractional_success_mean"] for r in runs
                      if "zero_shot" in r.summary.get("transfer", {})]
            if levels:
                rows.append(f"| {TASK_NUMBERS[task]} | {condition} | {len(levels)} | {sum(levels) / len(levels):.3f} "
                            f"({', '.join(f'{v:.2f}' for v in levels)}) |")
    if rows:
        lines += ["", "Zero-shot: each transferred agent on its target task before any update (100 episodes, the "
                  "deterministic policy), mean over seeds (each seed's):", "",
                  "| task | condition | seeds | zero-shot fractional success |", "|---|---|---|---|", *rows]
    return lines


def _rel(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def render(study, results_dir: Path, tasks: dict[str, TaskData], pretrain, results: list[ClaimResult],
           figs: dict[str, list[tuple[str, str]]]) -> str:
    command = (f"python -m trifinger_mj.study {study.name}" if study.path.parent.name == "study"
               else f"python -m trifinger_mj.study --config {study.path}")
    counts = {v: sum(r.verdict == v for r in results) for v in ("agrees", "disagrees", "inconclusive", "not run yet")}
    lines = [f"# The paper's findings at laptop scale: study `{study.name}`", "",
             f"Generated by `{command}` from `{_rel(results_dir)}` alone; do not edit by hand (`{command} "
             "--report-only` rebuilds it). Each row sets one of Wang and Jin's claims beside what this study "
             "measured, with a verdict by the rule of its kind (below).", "",
             f"**{counts['agrees']} agree, {counts['disagrees']} disagree, {counts['inconclusive']} inconclusive at "
             f"this scale, {counts['not run yet']} not run yet** (of {len(results)} claims).", "",
             "## Findings", "",
             "| # | task | the paper's claim | our result: gain of a over b, mean [95 % CI] | verdict |",
             "|---|---|---|---|---|"]
    for r in results:
        measured = "<br>".join(r.lines) if r.lines else f"not run yet: {r.missing}"
        claim = r.claim.text + (f" *({r.claim.note})*" if r.claim.note else "")
        lines.append(f"| {r.claim.number} | {TASK_NUMBERS[r.claim.task]} | {claim} | {measured} | "
                     f"**{r.verdict}** ({r.claim.kind.replace('_', ' ')}) |")
    lines += ["", "Verdict rules (gain = a minus b where higher is better, b minus a for time to threshold; "
              "[lo, hi] its 95 % interval; several comparisons: agrees if all agree, disagrees if any disagrees, "
              "else inconclusive):", ""]
    lines += [f"- **{kind.replace('_', ' ')}**: {text}." for kind, text in RULES.items()]
    lines += ["", "## Set-up", ""] + setup_lines(study, results_dir, tasks, pretrain)
    lines += ["", "## Sources", ""] + sources_lines(study, tasks, pretrain)
    for task, data in tasks.items():
        lines += ["", f"## {TASK_TITLES[task][0].upper() + TASK_TITLES[task][1:]}", ""]
        lines += condition_table(study, data)
        for caption, path in figs.get(task, []):
            lines += ["", f"![{caption}]({path})", "", f"*{caption}.*"]
    lines += ["", "## Reproduce", "", "```bash",
              f"{command}                 # trains, evaluates, exports, writes this report (resumes)",
              f"{command} --status        # done / running / left per phase, time left",
              f"{command} --dry-run       # every run with its command and status; runs nothing",
              f"{command} --report-only   # this report from {_rel(results_dir)} alone",
              f"python -m trifinger_mj.analyze {_rel(results_dir)}/goal --baseline {study.report['baseline']}"
              "   # analyze reads the exported runs too",
              "```", ""]
    return "\n".join(lines)


def build_report(study, results_dir: Path, docs_dir: Path) -> Path:
    """Write <docs_dir>/<report name>.md and its figures from the exported results; returns the report's path."""
    results_dir, docs_dir = Path(results_dir), Path(docs_dir)
    tasks = {task: load_task(study, results_dir, task) for task in study.tasks}
    pretrain: dict[str, list[analyze.Run]] = {}
    if (results_dir / "pretrain").is_dir():
        for run in analyze.find_runs([results_dir / "pretrain"], study.report["metric"]):
            pretrain.setdefault(run.condition, []).append(run)
    results = [judge(study, tasks, claim) for claim in CLAIMS if claim.task in study.tasks]
    figs = figures(study, tasks, docs_dir)
    text = render(study, results_dir, tasks, pretrain, results, figs)
    path = docs_dir / f"{study.report_name}.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path


def claim_results(study, results_dir: Path) -> dict[str, ClaimResult]:
    """The judged claims by number (what the report's table shows), for tests and scripts."""
    tasks = {task: load_task(study, Path(results_dir), task) for task in study.tasks}
    return {c.number: judge(study, tasks, c) for c in CLAIMS if c.task in study.tasks}
