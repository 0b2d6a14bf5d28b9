"""What --status and --dry-run print: each phase's progress and time left, and every run with its command and
status."""

from __future__ import annotations

import os
import shlex
import time

from trifinger_mj.study.plan import Plan, RunSpec, sweeps
from trifinger_mj.study.schedule import duration, measure_rates, phase_seconds, training_seconds
from trifinger_mj.study.state import (eval_state, finished, last_step, read_state, resume_step, run_done,
                                      run_settings_problem, run_state)


def summary_text(plan: Plan, runs: list[RunSpec] | None = None) -> str:
    runs = plan.runs if runs is None else runs
    state = read_state(plan.runs_dir)
    running = set(state.get("running", []))
    rates = measure_rates(plan)
    lines = [f"study {plan.study.name}: {len(runs)} runs in {plan.runs_dir}; results in {plan.results_dir}; "
             f"report {plan.report_path}",
             f"{'phase':<9} {'done':>6} {'running':>8} {'left':>6}   {'env steps left':>15}   {'time left':>10}"]
    total = training_seconds(plan, runs, rates, remaining=True)  # the phases overlap with single jobs
    for phase in ("pretrain", "target"):
        group = [r for r in runs if r.phase == phase]
        if not group:
            continue
        states = [run_state(plan, r, running) for r in group]
        left_steps = sum(r.total_steps if s == "other settings" else max(0, r.total_steps - last_step(r))
                         for r, s in zip(group, states) if s != "done")
        seconds = phase_seconds(plan, phase, group, rates, remaining=True)
        interrupted, other = states.count("interrupted"), states.count("other settings")
        notes = ([f"{interrupted} interrupted: they resume"] if interrupted else []) + \
            ([f"{other} hold finished runs of other settings: move them away (--dry-run names them)"] if other else [])
        note = f" ({'; '.join(notes)})" if notes else ""
        lines.append(f"{phase:<9} {states.count('done'):>6} {states.count('running'):>8} "
                     f"{len(group) - states.count('done') - states.count('running'):>6}   {left_steps:>15,}   "
                     f"{duration(seconds):>10}{note}")
    evals = [eval_state(plan, r) for r in runs]
    eval_left = [r for r, s in zip(runs, evals) if s != "done"]
    seconds = phase_seconds(plan, "evaluate", runs, rates, remaining=True)
    total += seconds
    running_evals = sum(1 for r in eval_left if f"eval:{r.key}" in running)
    lines.append(f"{'evaluate':<9} {evals.count('done'):>6} {running_evals:>8} {len(eval_left) - running_evals:>6}   "
                 f"{sum(plan.eval_steps(r) for r in eval_left):>15,}   {duration(seconds):>10}"
                 + (f" ({evals.count('waiting')} wait for training)" if evals.count("waiting") else ""))
    report = plan.report_path
    built = time.strftime("%Y-%m-%d %H:%M", time.localtime(report.stat().st_mtime)) if report.exists() else None
    lines.append(f"{'report':<9} {'built ' + built if built else 'not built yet'}")
    measured = (f"measured over {rates.measured_runs} finished runs" if rates.measured_runs
                else "assumed: the study's rate.steps_per_s, nothing measured yet")
    lines.append(f"time left: about {duration(total)}, {plan.study.jobs} jobs side by side at "
                 f"{rates.steps_per_s:.0f} env steps/s each ({measured})"
                 + (f", x{rates.population_speedup:g} as populations" if plan.study.population else ""))
    if state and state.get("pid") != os.getpid():
        lines.append(f"a study process (pid {state['pid']}) is working on this folder: {state.get('phase', '?')}")
    return "\n".join(lines)


def dry_run_text(plan: Plan, runs: list[RunSpec]) -> str:
    study = plan.study
    rates = measure_rates(plan)
    running = set(read_state(plan.runs_dir).get("running", []))
    lines = [f"study {study.name} ({study.path}): {len(runs)} runs, seeds {study.seeds}, "
             f"{'populations' if study.population else 'one run per seed'}, launched as {study.launch} through "
             f"{'hydra/launcher=' + study.launcher if study.launcher else 'Hydra’s basic launcher'}, "
             f"{study.jobs} at a time", ""]
    for phase in ("pretrain", "target"):
        group = [r for r in runs if r.phase == phase]
        if not group:
            continue
        lines.append(f"phase {phase}: {len(group)} runs, {sum(r.total_steps for r in group):,} env steps")
        for run in group:
            state = run_state(plan, run, running)
            if state == "other settings":
                state = run_settings_problem(run)
            elif state == "done" and not run_done(run):
                state = f"done: exported to {plan.results_dir / run.export_key}"
            elif state != "done" and run.source is not None and not run_done(run.source):
                state = f"blocked until {run.source.key} finishes"
            elif state == "interrupted":
                step = resume_step(run)
                state = ("interrupted before its first checkpoint: starts over" if step == 0 else
                         f"interrupted at step {step:,}: resumes" if step else
                         "interrupted; its checkpoints/latest.pt cannot be read (its rerun says what to do)")
            lines.append(f"  {run.key:<32} {run.total_steps:>9,} steps  {state}")
            lines.append(f"      {run.run_dir}")
            inherited = study.inherits(run.group, run.condition)
            if inherited and phase == "pretrain":
                lines.append(f"      (a run of study {study.continues}: not trained here)")
                continue
            if inherited and not run.run_dir.exists():
                lines.append(f"      (starts as a copy of {plan.base_run_dir(run)})")
            if plan.pooled(run) and run.seed != plan.population_seeds(run)[0]:
                lines.append(f"      (trains in the population of seed {plan.population_seeds(run)[0]}'s command)")
            else:
                lines.append(f"      {shlex.join(plan.train_command(run))}")
        if study.launch == "sweeps":
            todo = [r for r in group if not finished(plan, r)]
            for sweep in sweeps(plan, todo):
                lines.append(f"  sweep of {len(sweep)}: {shlex.join(plan.launch_command(sweep, study.jobs))}")
        lines.append("")
    lines.append(f"phase evaluate: {len(runs)} evaluations, {study.evaluation['episodes']} episodes per split, "
                 f"seed {study.evaluation['seed']}")
    for run in runs:
        lines.append(f"  {run.key:<32} {','.join(run.splits):<7} {eval_state(plan, run)}")
        lines.append(f"      {shlex.join(plan.evaluate_command(run))}")
    lines += ["", f"phase report: export to {plan.results_dir}, analyze per task, write {plan.report_path} and "
              f"{plan.docs_dir / 'images'}/{study.report_name}_*.png", ""]
    total = training_seconds(plan, runs, rates, remaining=False) + phase_seconds(plan, "evaluate", runs, rates,
                                                                                 remaining=False)
    train_steps = sum(r.total_steps for r in runs)
    lines.append(f"estimated total wall time: {duration(total)} ({train_steps:,} training env steps on "
                 f"{study.jobs} jobs at {rates.steps_per_s:.0f} env steps/s each"
                 + (f" x{rates.population_speedup:g} as populations" if study.population else "")
                 + f", {sum(plan.eval_steps(r) for r in runs):,} evaluation env steps at "
                   f"{rates.eval_steps_per_s:.0f}/s, {rates.startup_s:g} s start-up per job)")
    lines += ["", summary_text(plan, runs)]
    return "\n".join(lines)
