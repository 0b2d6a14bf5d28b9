"""The findings report of a study (`python -m trifinger_mj.study`): each of the paper's claims beside our
measurement, judged on the one endpoint the claim fixed before the runs (trifinger_mj/study/claims.py), with
t intervals, p and the smallest effect the design could detect, and figures laid out like the paper's. Built
from the exported results alone (results/<study>/<group>/<condition>/seed=K/), so that a fresh clone without
runs/ rebuilds it (`--report-only`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from trifinger_mj import analyze, stats
from trifinger_mj.study import claims
from trifinger_mj.study.definition import Study, StudyError, load_study, strategy_of, study_path
from trifinger_mj.yaml_files import load_yaml

TASK_TITLES = {"size": "task 1 (random size)", "goal": "task 2 (random goal)", "mass": "task 3 (random mass, hidden)"}
TASK_NUMBERS = {"size": 1, "goal": 2, "mass": 3}


@dataclass
class TaskData:
    task: str
    runs: dict[str, list[analyze.Run]]  # condition -> runs (exported)
    endpoints: claims.Endpoints
    other_budget: list[str] = field(default_factory=list)  # exported runs of another budget, left out
    other_settings: list[str] = field(default_factory=list)  # exported with other settings than the plan's


def load_task(study: Study, results_dir: Path, task: str, stale: dict[str, str] | None = None) -> TaskData:
    """The task's exported runs, less those of another budget and those `stale` names (export key -> why:
    made with other settings than the study file's)."""
    stale = stale or {}
    settings = study.report
    folder = Path(results_dir) / task
    runs: dict[str, list[analyze.Run]] = {}
    other_budget, other_settings = [], []
    wanted = study.tasks[task].total_steps
    if folder.is_dir():
        for run in analyze.find_runs([folder], settings["metric"]):
            cond = study.conditions.get(run.condition)
            if cond is None or (cond.tasks is not None and task not in cond.tasks):
                continue
            key = f"{task}/{run.condition}/seed={run.seed}"
            if key in stale:
                other_settings.append(f"{run.condition}/seed={run.seed}")
                continue
            if wanted and run.summary.get("env_steps") != wanted:  # an export from before a budget change
                steps = run.summary.get("env_steps")
                other_budget.append(f"{run.condition}/seed={run.seed} "
                                    + (f"({steps:,} env steps)" if isinstance(steps, int) else "(no summary)"))
                continue
            runs.setdefault(run.condition, []).append(run)
    for group in runs.values():
        group.sort(key=lambda r: r.seed)
    lengths = [float(r.summary.get("env_steps") or r.steps[-1]) for g in runs.values() for r in g] or [0.0]
    budget = float(wanted or max(lengths))
    endpoints = claims.task_endpoints(task, runs, settings, budget, settings["baseline"])
    return TaskData(task, runs, endpoints, sorted(other_budget), sorted(other_settings))


def strategy_members(study: Study, strategy: str, task: str) -> list[str]:
    return [name for name, cond in study.conditions.items()
            if strategy_of(cond, study) == strategy and (cond.tasks is None or task in cond.tasks)]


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


def figures(study: Study, tasks: dict[str, TaskData], docs_dir: Path) -> dict[str, list[tuple[str, str]]]:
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
        bests = [n for n in claims.NAMED_BEST.get(task, {}).values() if n in study.conditions]
        curves([baseline, *bests], "best", f"{TASK_TITLES[task]}: the condition the paper names best in each "
                                           "strategy (Figs 11, 12b, 13b)")
        evaluated = [r for n in dict.fromkeys([baseline, *bests]) if n for r in data.runs.get(n, []) if r.evaluation]
        if evaluated:
            path = images / f"{prefix}_{task}_evaluation.png"
            if _write_png(lambda p: analyze.plot_evaluation(evaluated, p), path):
                drawn.append((f"{TASK_TITLES[task]}: in- and out-of-distribution fractional success of the final "
                              "agents, the paper's best condition of each strategy (its evaluation figure)",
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


def finetune_groups(study: Study, task: str) -> tuple[list[str], list[str]]:
    """The task's fine-tuning conditions, split into within-task (from the pre-training most conditions start
    from, the fixed push; a tie goes to the one the study declares first) and across-task (the others)."""
    sources = [c.source for c in study.conditions.values() if c.source]
    within_source = max(study.pretrain, key=sources.count) if sources else None
    members = strategy_members(study, "fine-tuning", task)
    within = [c for c in members if study.conditions[c].source == within_source]
    return within, [c for c in members if c not in within]


# ----------------------------------------------------------------------------------------------------------
# The document


def steps_text(value: float, signed: bool = False) -> str:
    """Env steps, in thousands from 10,000 on: 84 k, 4.2 k, 150."""
    sign = "+" if signed else ""
    if abs(value) >= 9999.5:
        return f"{value / 1000:{sign}.0f} k"
    if abs(value) >= 999.5:
        return f"{value / 1000:{sign}.1f} k"
    return f"{value:{sign}.0f}"


def _value(endpoint: str, value: float, signed: bool = False) -> str:
    if math.isnan(value):
        return "-"
    if endpoint == "ttt":
        return steps_text(value, signed)
    return f"{value:+.3f}" if signed else f"{value:.3f}"


def _mean_ci(values: list[float], endpoint: str = "late") -> str:
    """mean [95 % t interval of the mean]; one value: the value alone."""
    if not values:
        return "-"
    result = stats.one_sample(values)
    if math.isnan(result.low):
        return _value(endpoint, result.effect)
    return f"{_value(endpoint, result.effect)} [{_value(endpoint, result.low)}, {_value(endpoint, result.high)}]"


def _p(p: float) -> str:
    return "-" if math.isnan(p) else "< 0.001" if p < 0.001 else f"{p:.3f}"


def result_text(result: claims.Result) -> tuple[str, str, str, str]:
    """(compared, effect, test, detectable) cells of a comparison."""
    c, e = result.comparison, result.endpoint
    label = claims.ENDPOINT_LABELS[e]
    if result.b is None:
        compared = f"{label}: {result.a} {_value(e, c.mean_a)} (n = {c.n_a}; level before {result.reference:.3f})"
    else:
        reached = f" (reached {result.reached[result.a]}, {result.reached[result.b]})" if result.reached else ""
        compared = f"{label}: {result.a} {_value(e, c.mean_a)} vs {result.b} {_value(e, c.mean_b)}{reached} " \
                   f"(n = {c.n_a}, {c.n_b})"
    # No share of a reference that rounds to 0 as shown (an untrained agent's zero-shot level): it would be noise.
    shown_zero = not result.reference or math.isnan(result.reference) or \
        abs(result.reference) < (0.5 if e == "ttt" else 0.0005)
    relative = "" if shown_zero or math.isnan(c.effect) else f" ({100 * c.effect / result.reference:+.0f} %)"
    interval = "" if math.isnan(c.low) else f" [{_value(e, c.low, True)}, {_value(e, c.high, True)}]"
    effect = f"{_value(e, c.effect, True)}{interval}{relative}; m = {_value(e, result.margin)}"
    return compared, effect, f"{c.test}, p {_p(c.p)}", _value(e, c.detectable)


def claim_rows(results: list[claims.Judged]) -> list[str]:
    lines = ["| # | task | paper | the paper's claim | endpoint: a vs b (means) | gain of a [95 % CI] (of b's mean); "
             "margin | test, p | detectable | verdict | secondary, not judged |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        claim = r.claim.text + (f" *({r.claim.note})*" if r.claim.note else "")
        head = f"| {r.claim.number} | {TASK_NUMBERS[r.claim.task]} | {r.claim.section} | {claim} | "
        if r.result is None:
            lines.append(head + f"not run yet: {r.missing} | | | | **not run yet** | |")
            continue
        compared, effect, test, detectable = result_text(r.result)
        detect = detectable if r.verdict == "inconclusive" else ""
        secondary = "<br>".join(f"{result_text(s)[0]}: {result_text(s)[1].split(';')[0]}" for s in r.secondary)
        why = f": {r.missing}" if r.verdict == "not testable" else ""
        lines.append(head + f"{compared} | {effect} | {test} | {detect} | **{r.verdict}** "
                            f"({r.claim.kind.replace('_', ' ')}){why} | {secondary} |")
    return lines


def condition_table(study: Study, data: TaskData) -> list[str]:
    endpoints = ("jump", "late", "ttt", "early_eval", "in", "ood")
    lines = ["| condition | strategy | seeds | " + " | ".join(claims.ENDPOINT_LABELS[e] for e in endpoints) + " |",
             "|---|---|---|" + "---|" * len(endpoints)]
    for name, cond in study.conditions.items():
        if cond.tasks is not None and data.task not in cond.tasks:
            continue
        seeds = data.endpoints.values.get(name)
        if not seeds:
            lines.append(f"| {name} | {strategy_of(cond, study)} | 0 | not run yet |" + " |" * (len(endpoints) - 1))
            continue
        cells = []
        for e in endpoints:
            cell = _mean_ci(list(data.endpoints.of(name, e).values()), e)
            if e == "ttt" and name in data.endpoints.reached:
                hits = data.endpoints.reached[name]
                cell += f" ({sum(hits.values())}/{len(hits)} reached)"
            cells.append(cell)
        lines.append(f"| {name} | {strategy_of(cond, study)} | {len(seeds)} | " + " | ".join(cells) + " |")
    return lines


def switch_table(study: Study, data: TaskData) -> list[str]:
    """Each curriculum's switches: the stage's level when it switched, the drop after it and its recovery."""
    rows = []
    for name, per_seed in data.endpoints.switches.items():
        if not per_seed:
            continue
        for k in range(max(len(v) for v in per_seed.values())):
            at = [v[k] for v in per_seed.values() if len(v) > k]
            # a seed that did not drop is back at its level in its first window: no recovery to time
            dropped = [row for row in at if row["drop"] > 0]
            recovered = [row["recovery"] for row in dropped if row["recovery"] is not None]
            evaluated = [row["eval_before"] for row in at if row["eval_before"] is not None]
            rows.append(f"| {name} | {k + 1} | {steps_text(float(np.median([row['switch'] for row in at])))} | "
                        f"{_mean_ci([row['before'] for row in at])} | {_mean_ci(evaluated)} | "
                        f"{_mean_ci([row['after'] for row in at])} | {_mean_ci([row['drop'] for row in at])} | "
                        + (f"{steps_text(float(np.median(recovered)))} ({len(recovered)} of the {len(dropped)} "
                           "seeds that dropped recovered)" if recovered else
                           f"- (none of the {len(dropped)} seeds that dropped recovered)" if dropped else
                           "- (no seed dropped)") + " |")
    if not rows:
        return []
    span = steps_text(float(study.report["drop_span"]))
    return ["", f"Curricula at their switches (means over seeds [95 % t interval]; levels over {span} env steps "
            "of the training curve before and after; the evaluation is the last during training before the switch, "
            "on the target task; recovery: env steps until the rolling mean is back at the level before, median "
            "over the seeds that dropped and got back):", "",
            "| condition | switch | at env step | level before (the stage's success) | target-task evaluation before "
            "| level after | drop | recovery |", "|---|---|---|---|---|---|---|---|", *rows]


def ranking_lines(tasks: dict[str, TaskData]) -> list[str]:
    rows = []
    for task, data in tasks.items():
        r = claims.ranking(data.endpoints)
        if r is not None:
            rows.append(f"| {TASK_NUMBERS[task]} | {len(r.conditions)} | {r.rho:+.2f} [{r.low:+.2f}, {r.high:+.2f}] | "
                        f"**{r.verdict}** |")
    if not rows:
        return []
    return ["", "5.3: \"the evaluation rankings were highly consistent with the order of rewards\": Spearman's rho "
            "between the conditions' mean late curve and mean out-of-distribution evaluation, with a stratified "
            "bootstrap interval (seeds resampled within each condition; a pooled, exploratory statement, agrees if "
            "the interval lies above 0):", "", "| task | conditions | rho [95 % CI] | verdict |", "|---|---|---|---|", *rows]


def transfer_text(run: analyze.Run) -> str | None:
    """What a fine-tuned run loaded and how it trained, from its exported config and summary; None for a run
    that loaded nothing."""
    loaded = run.summary.get("transfer")
    config = run.path / "config.yaml"
    if not loaded or not loaded.get("parts") or not config.exists():
        return None
    t = load_yaml(config)["config"]["transfer"]
    bits = ["loads the source's " + ", ".join(loaded["parts"])]
    if t.get("replay"):
        bits.append(f"its replay buffer, {t.get('replay_fraction', 0.5):.0%} of every batch")
    if t.get("fresh_critic_layer_norm") and "critic" not in loaded["parts"]:
        bits.append("a fresh layer-normalised critic")
    if t.get("critic_pretrain"):
        bits.append(f"{t['critic_pretrain']:,} critic-only updates before the first regular one")
    if t.get("critic_warmup"):
        bits.append(f"the actor frozen for the first {t['critic_warmup']:,} env steps of updates")
    if t.get("actor_anchor"):
        fade = t.get("anchor_fade_steps", 0)  # 0 (or a config from before the setting): held at anchor_final
        bits.append(f"a KL anchor to the loaded actor ({t['actor_anchor']:g} x mean|Q|, to {t['anchor_final']:g} "
                    f"over {t['anchor_steps']:,} env steps, then " + (f"to 0 over {fade:,})" if fade else "held there)"))
    return "; ".join(bits)


def transfer_lines(tasks: dict[str, TaskData]) -> list[str]:
    """One line per way of fine-tuning, with the conditions that used it: a fine-tuning condition's gain over
    learning from scratch is all of it together, which a reader must know to read the transfer claims."""
    ways: dict[str, list[str]] = {}
    fresh_layer_norm = set()  # the critic of the runs that load nothing: with layer norm or without
    for task, data in tasks.items():
        for condition, runs in data.runs.items():
            text = transfer_text(runs[0])
            if text is not None:
                ways.setdefault(text, []).append(f"{condition} (task {TASK_NUMBERS[task]})")
            elif (runs[0].path / "config.yaml").exists():
                agent = load_yaml(runs[0].path / "config.yaml")["config"].get("agent", {})
                fresh_layer_norm.add(bool(agent.get("critic_layer_norm", False)))
    if not ways:
        return []
    critic = {frozenset({True}): "a fresh critic with layer norm, ",
              frozenset({False}): "a fresh critic without layer norm, "}.get(frozenset(fresh_layer_norm), "")
    return [f"- Fine-tuning, as run: {', '.join(conditions)}: {text}." for text, conditions in ways.items()] + [
        f"- Learning from scratch and the curricula start with none of this ({critic}an empty buffer): a "
        "fine-tuning condition's gain over them is the loaded parts, the source's data and these settings "
        "together, not the transferred policy alone."]


def setup_lines(study: Study, results_dir: Path, tasks: dict[str, TaskData],
                pretrain: dict[str, list[analyze.Run]]) -> list[str]:
    s = study.report
    n_runs = sum(len(g) for d in tasks.values() for g in d.runs.values()) + sum(len(g) for g in pretrain.values())
    lines = [
        f"- Study: `{study.path.name}` ({study.description or study.name}); seeds {study.seeds}, "
        + (f"seeds {study.more_seeds.seeds} too in {', '.join(study.more_seeds.runs)} (and their sources), "
           if study.more_seeds else "")
        + ("trained as populations" if study.population else "one run per seed")
        + f"; {n_runs} finished runs exported to `{_rel(results_dir)}`."
        + (f" It continues study `{study.continues}`: each run here is that study's finished run of the same "
           f"settings, copied and trained on to the budget below (the replay buffer, optimiser and learning-rate "
           f"position carried on), and its sources are that study's"
           + (f", except {', '.join(f'`{r}`' for r in study.new_runs)}, trained here." if study.new_runs else ".")
           if study.continues else ""),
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
    lines += transfer_lines(tasks)
    for task, spec in study.tasks.items():
        threshold = tasks[task].endpoints.threshold
        rule = ("not set: the baseline has not run yet" if threshold is None else
                f"{threshold:.3f} ({s['ttt_of_baseline']:g} x the baseline's mean late level)")
        lines.append(f"- {TASK_TITLES[task]}: `{' '.join(['task=' + task, *spec.overrides])}`"
                     + (f", {spec.total_steps:,} env steps" if spec.total_steps else "")
                     + f"; time-to-threshold level {rule}."
                     + (f" Left out, trained to another budget: {', '.join(tasks[task].other_budget)}."
                        if tasks[task].other_budget else "")
                     + (f" Left out, exported with other settings than this study file's (an earlier version "
                        f"of the study; rerun it to replace them): {', '.join(tasks[task].other_settings)}."
                        if tasks[task].other_settings else ""))
    lines += [
        f"- Curves: last-step `{s['metric']}` per training episode (exported in bins of episodes); rolling means "
        f"over {s['window']} episodes.",
        f"- Endpoints, one per claim, fixed in the study file before the runs (B: the task's budget): **jump**, the "
        "zero-shot level (episodes before any update, deterministic policy); **late**, the training curve's mean "
        f"over the last {1 - s['late_from']:.0%} of B (after every switch: all conditions on the target task); "
        f"**ttt**, env steps from the first step on the target task until the rolling mean reaches "
        f"{s['ttt_of_baseline']:g} x the baseline's mean late level (a run that never does counts as B); "
        f"**early evaluations**, the mean of the evaluations during training (on the target task) in the first "
        f"{s['early_fraction']:.0%} of B; **in / ood**, the final evaluation; **drop**, the curve's mean over "
        f"{steps_text(float(s['drop_span']))} env steps before a switch minus the mean over as many after.",
        *([f"- Registered: {s['registered']}"] if s.get("registered") else []),
        f"- Evaluation: the final agent's deterministic policy, {study.evaluation['episodes']} episodes per split "
        f"from seed {study.evaluation['seed']} (held out from the evaluations during training).",
        "- Statistics (trifinger_mj/stats.py): the gain of a over b (b minus a where lower is better) with a 95 % "
        "Welch t interval, or a paired t interval over common seeds where both conditions fine-tune from the "
        "same source agent in every common seed (the fingerprint each run records; a source trained again is "
        "another) or are curricula sharing their first stage; p two-sided for no difference; "
        "'detectable': the smallest true gain this design finds significant 80 % of the time at the spread "
        "observed (shown where the verdict is inconclusive). The margin m is "
        f"{s['relative_margin']:.0%} of b's mean (for a drop, of the level before the switch, b's where two "
        "drops are compared). A time to threshold is **not testable** where every seed of a compared condition "
        "starts (zero-shot) at or above the threshold: it is then the first window by construction, and the "
        "jump start's claim says what it would.",
    ]
    return lines


def sources_lines(study: Study, tasks: dict[str, TaskData], pretrain: dict[str, list[analyze.Run]]) -> list[str]:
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
        for condition in data.runs:
            levels = data.endpoints.of(condition, "jump")
            if levels:
                rows.append(f"| {TASK_NUMBERS[task]} | {condition} | {len(levels)} | {_mean_ci(list(levels.values()))} "
                            f"({', '.join(f'{v:.2f}' for v in levels.values())}) |")
    if rows:
        lines += ["", "Zero-shot (the jump-start endpoint): each agent on its target task before any update, the "
                  "deterministic policy, mean over seeds [95 % t interval] (each seed's):", "",
                  "| task | condition | seeds | zero-shot fractional success |", "|---|---|---|---|", *rows]
    return lines


def kept_lines(study: Study, tasks: dict[str, TaskData]) -> list[str]:
    """Does fine-tuning keep and build on what it loaded? Each fine-tuned seed's final in-distribution
    evaluation minus its own zero-shot level: the deterministic policy on episodes of the target task before
    and after its updates. Where more_seeds adds seeds to a run, the first look (the study's seeds), the added
    seeds alone (a replication) and all of them (at more_seeds' level) are rows of their own."""
    rows = []
    more = study.more_seeds
    for task, data in tasks.items():
        for condition, seeds in data.endpoints.sources.items():
            if not study.conditions[condition].source:  # a run from scratch has no loaded start to keep
                continue
            values = data.endpoints.values[condition]
            gains = {s: values[s]["in"] - values[s]["jump"] for s in sorted(seeds)
                     if not math.isnan(values[s].get("in", math.nan)) and not math.isnan(values[s].get("jump", math.nan))}
            level = study.report["own_start_alpha"]
            groups = [("all", list(gains.values()), level)]
            if more and f"{task}/{condition}" in more.runs:
                groups = [("first look", [g for s, g in gains.items() if s in study.seeds], level),
                          ("added seeds", [g for s, g in gains.items() if s in more.seeds], level),
                          ("all", list(gains.values()), more.alpha)]
            for name, group, alpha in groups:
                if len(group) < 2:
                    continue
                result = stats.one_sample(group)
                verdict = ("builds" if result.effect > 0 and result.p < alpha else
                           "loses" if result.effect < 0 and result.p < alpha else "keeps")
                rows.append(f"| {TASK_NUMBERS[task]} | {condition} | {name} | {len(group)} | {result.effect:+.3f} "
                            f"[{result.low:+.3f}, {result.high:+.3f}] | {_p(result.p)} | {alpha:g} | {verdict} |")
    if not rows:
        return []
    lines = ["", "Fine-tuning against its own start: each fine-tuned seed's final in-distribution evaluation minus "
             "its zero-shot level (the same agent measured alike before and after its updates: the deterministic "
             "policy on other episodes of the same distribution), mean over seeds [95 % t interval], one-sample t; "
             "**builds** where the mean is above 0 at p below the level α, **loses** where below, **keeps** "
             "otherwise (not significantly below its start)."]
    if more:
        lines[-1] += (f" Seeds {more.seeds} were added to {', '.join(more.runs)} after the first look; each of "
                      f"those has three rows: the first look (seeds {study.seeds}), the added seeds alone (a "
                      f"replication) and all of them, at α = {more.alpha:g}. Registered: {more.registered}")
    return lines + ["", "| task | condition | seeds | n | evaluation - zero-shot | p | α | verdict |",
                    "|---|---|---|---|---|---|---|---|", *rows]


# What a condition is compared on with the study report.compare_with names: the late training curve, then
# the final evaluations (each split)
COMPARED_ENDPOINTS = (("late", "late curve"), ("in", "in"), ("ood", "ood"))


def comparison_lines(study: Study, results_dir: Path, tasks: dict[str, TaskData]) -> list[str]:
    """Each condition's late training curve and final evaluations beside the same condition of the study
    `report.compare_with` names (its exports in the folder beside this study's), Welch's t: what this
    study's departures change."""
    other_name = study.report.get("compare_with")
    if not other_name:
        return []
    other = load_study(study_path(other_name))
    other_dir = Path(results_dir).parent / other.name
    rows = []
    for task, data in tasks.items():
        if task not in other.tasks:
            continue
        theirs = load_task(other, other_dir, task)
        for condition in data.runs:
            for endpoint, label in COMPARED_ENDPOINTS:
                here, there = data.endpoints.of(condition, endpoint), theirs.endpoints.of(condition, endpoint)
                if len(here) < 2 or len(there) < 2:
                    continue
                result = stats.welch(list(here.values()), list(there.values()))
                rows.append(f"| {TASK_NUMBERS[task]} | {condition} | {label} | {len(here)} vs {len(there)} | "
                            f"{result.mean_a:.3f} vs {result.mean_b:.3f} | {result.effect:+.3f} "
                            f"[{result.low:+.3f}, {result.high:+.3f}] | {_p(result.p)} | {result.detectable:.2f} |")
    head = [f"## Against study `{other.name}`", "",
            f"Each condition's late training curve (the claims' endpoint) and final evaluation (100 episodes per "
            f"split, the deterministic policy) here and in study `{other.name}` (`{_rel(other_dir)}`, its exports as "
            "they are), this study's gain with a 95 % Welch t interval; 'detectable': the smallest true gain this "
            "design finds significant 80 % of the time.", ""]
    if not rows:
        return head + ["No condition has two or more evaluated seeds in both studies yet."]
    return head + ["| task | condition | endpoint | seeds | mean here vs there | gain [95 % CI] | p | detectable |",
                   "|---|---|---|---|---|---|---|---|", *rows]


def _rel(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def registration_groups(study: Study, runs: list[analyze.Run]) -> dict[str, list[str]]:
    """The runs by the registration they were trained under (summary.json's launched_under, written when a
    study launched them): "this" (this study file's registration as it stands), "other" (another study's,
    or this one's before its file changed: "<study>@<hash>"), "unrecorded" (trained by hand, or before runs
    recorded it). Each run as condition/seed=K."""
    groups: dict[str, list[str]] = {"this": [], "other": [], "unrecorded": []}
    for run in runs:
        under, name = run.summary.get("launched_under"), f"{run.condition}/seed={run.seed}"
        if not under:
            groups["unrecorded"].append(name)
        elif under.get("study") == study.name and under.get("registration") == study.registration:
            groups["this"].append(name)
        else:
            groups["other"].append(f"{name} ({under.get('study')}@{under.get('registration')})")
    return groups


def registration_lines(study: Study, runs: list[analyze.Run]) -> list[str]:
    """What the report says of the registration its runs were trained under; nothing where no run recorded
    one (runs from before runs recorded it)."""
    groups = registration_groups(study, runs)
    if not groups["this"] and not groups["other"]:
        return []
    lines = ["", "## Registration", "",
             f"This study file's registration is `{study.registration}` (the hash of what it registers: seeds, "
             f"conditions, budgets and the report's endpoints, margins and rules). Of the {len(runs)} runs, "
             f"{len(groups['this'])} were trained under it."]
    if groups["other"]:
        lines.append(f"Trained under another registration: {', '.join(groups['other'])}.")
    if groups["unrecorded"]:
        lines.append(f"Not recorded (trained by hand, or before runs recorded it): {', '.join(groups['unrecorded'])}.")
    return lines


def render(study: Study, results_dir: Path, tasks: dict[str, TaskData], pretrain: dict[str, list[analyze.Run]],
           results: list[claims.Judged], figs: dict[str, list[tuple[str, str]]],
           stale: dict[str, str] | None = None) -> str:
    command = (f"python -m trifinger_mj.study {study.name}" if study.path.parent.name == "study"
               else f"python -m trifinger_mj.study --config {study.path}")
    counts = {v: sum(r.verdict == v for r in results)
              for v in ("agrees", "disagrees", "inconclusive", "not testable", "not run yet")}
    lines = [f"# The paper's findings at laptop scale: study `{study.name}`", "",
             f"Generated by `{command}` from `{_rel(results_dir)}` alone; do not edit by hand (`{command} "
             "--report-only` rebuilds it). Each row sets one of Wang and Jin's section-5 claims beside what this "
             "study measured on the claim's endpoint, with a verdict by the rule of its kind (below).", "",
             f"**{counts['agrees']} agree, {counts['disagrees']} disagree, {counts['inconclusive']} inconclusive at "
             f"this scale, {counts['not testable']} not testable as designed, {counts['not run yet']} not run yet** "
             f"(of {len(results)} claims).", "",
             "## Findings", "", *claim_rows(results)]
    lines += ranking_lines(tasks)
    lines += ["", "Verdict rules (m: the margin):", ""]
    lines += [f"- **{kind.replace('_', ' ')}**: {text}." for kind, text in claims.RULES.items()]
    lines += ["", "## Set-up", ""] + setup_lines(study, results_dir, tasks, pretrain)
    lines += ["", "## Sources", ""] + sources_lines(study, tasks, pretrain) + kept_lines(study, tasks)
    lines += registration_lines(study, [r for data in tasks.values() for g in data.runs.values() for r in g]
                                + [r for g in pretrain.values() for r in g])
    left_out = sorted(key.removeprefix("pretrain/") for key in stale or {} if key.startswith("pretrain/"))
    if left_out:
        lines += ["", f"Left out, exported with other settings than this study file's: {', '.join(left_out)}."]
    comparison = comparison_lines(study, results_dir, tasks)
    if comparison:
        lines += [""] + comparison
    for task, data in tasks.items():
        lines += ["", f"## {TASK_TITLES[task][0].upper() + TASK_TITLES[task][1:]}", ""]
        lines += condition_table(study, data)
        lines += switch_table(study, data)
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


def _load(study: Study, results_dir: Path,
          stale: dict[str, str] | None = None) -> tuple[dict[str, TaskData], dict[str, list[analyze.Run]]]:
    tasks = {task: load_task(study, results_dir, task, stale) for task in study.tasks}
    pretrain: dict[str, list[analyze.Run]] = {}
    if (results_dir / "pretrain").is_dir():
        for run in analyze.find_runs([results_dir / "pretrain"], study.report["metric"]):
            if f"pretrain/{run.condition}/seed={run.seed}" not in (stale or {}):
                pretrain.setdefault(run.condition, []).append(run)
    return tasks, pretrain


def _judge(study: Study, tasks: dict[str, TaskData]) -> list[claims.Judged]:
    judged = [c for c in claims.paper_claims() if c.task in study.tasks]
    return claims.judge_all(judged, {t: d.endpoints for t, d in tasks.items()}, study.conditions, study.report)


def build_report(study: Study, results_dir: Path, docs_dir: Path, stale: dict[str, str] | None = None) -> Path:
    """Write <docs_dir>/<report name>.md and its figures from the exported results, less the `stale` ones
    (study.state.stale_exports); returns the report's path. StudyError, with nothing written, if an export or
    the claims file cannot be read."""
    results_dir, docs_dir = Path(results_dir), Path(docs_dir)
    try:  # everything read (the claims too) before any figure is written
        tasks, pretrain = _load(study, results_dir, stale)
        judged = _judge(study, tasks)
    except ValueError as err:  # a damaged export or claims file: the file and what is wrong with it
        raise StudyError(f"cannot build the report from {results_dir}: {err}") from None
    figs = figures(study, tasks, docs_dir)
    text = render(study, results_dir, tasks, pretrain, judged, figs, stale)
    path = docs_dir / f"{study.report_name}.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path


def claim_results(study: Study, results_dir: Path, stale: dict[str, str] | None = None) -> dict[str, claims.Judged]:
    """The judged claims by number (what the report's table shows), for tests and scripts."""
    tasks, _ = _load(study, Path(results_dir), stale)
    return {r.claim.number: r for r in _judge(study, tasks)}
