"""The time estimates: training and evaluation rates (measured, or the study's assumed ones), and the wall time
of the jobs as the study schedules them on its lanes."""

from __future__ import annotations

import json
from dataclasses import dataclass

from trifinger_mj.study.plan import Plan, RunSpec, launch_units, sweeps
from trifinger_mj.study.state import eval_state, finished, last_step, read_timings, run_done


@dataclass
class Rates:
    steps_per_s: float  # env steps/s of one training job, evaluations during training included
    eval_steps_per_s: float
    measured_runs: int  # 0: the study's assumed rate
    measured_evals: int
    population_speedup: float
    startup_s: float


def measure_rates(plan: Plan) -> Rates:
    rate = plan.study.rate
    train_rates = []
    for run in plan.runs:
        if run_done(run):
            try:
                summary = json.loads((run.run_dir / "summary.json").read_text())
                if summary.get("wall_time_s", 0) > 1 and summary.get("env_steps", 0) > 0:
                    member_rate = summary["env_steps"] / summary["wall_time_s"]
                    if plan.pooled(run):  # K members in one process: as one run's rate at the assumed speed-up
                        member_rate *= len(plan.population_seeds(run)) / rate["population_speedup"]
                    train_rates.append(member_rate)
            except (OSError, ValueError):
                pass
    timings = read_timings(plan.runs_dir)
    eval_rates = [t["eval_steps"] / t["eval_seconds"] for t in timings.values()
                  if t.get("eval_seconds", 0) > 0 and t.get("eval_steps", 0) > 0]
    return Rates(float(sorted(train_rates)[len(train_rates) // 2]) if train_rates else rate["steps_per_s"],
                 float(sorted(eval_rates)[len(eval_rates) // 2]) if eval_rates else rate["eval_steps_per_s"],
                 len(train_rates), len(eval_rates), rate["population_speedup"], rate["startup_s"])


def train_seconds(plan: Plan, run: RunSpec, rates: Rates, steps: int | None = None) -> float:
    steps = run.total_steps if steps is None else steps
    seconds = steps / rates.steps_per_s
    if not rates.measured_runs:  # a measured rate has the evaluations during training in it already
        seconds += run.train_eval_steps * steps / max(run.total_steps, 1) / rates.eval_steps_per_s
    if plan.pooled(run):
        seconds /= rates.population_speedup
    return seconds


def makespan(durations: list[float], lanes: int) -> float:
    """Wall time of jobs started in the given order, each on the first free one of `lanes` workers."""
    free = [0.0] * max(1, lanes)
    for d in durations:
        i = free.index(min(free))
        free[i] += d
    return max(free) if durations else 0.0


def phase_seconds(plan: Plan, phase: str, runs: list[RunSpec], rates: Rates, remaining: bool) -> float:
    """Estimated wall time of a phase's (remaining) work, scheduled as the study launches it."""
    study, lanes = plan.study, plan.study.jobs
    if phase in ("pretrain", "target"):
        todo = [r for r in runs if r.phase == phase and not (remaining and finished(plan, r))]
        jobs = []
        for unit in launch_units(plan, todo):
            left = sum(max(0, r.total_steps - (last_step(r) if remaining else 0)) for r in unit)
            jobs.append(rates.startup_s + train_seconds(plan, unit[0], rates, left))
        if study.launch == "sweeps" and not plan.concurrent_sweeps:  # one sweep after the other
            return sum(makespan(durations, lanes) for durations in _sweep_durations(plan, todo, rates, remaining))
        return makespan(sorted(jobs, reverse=True), lanes)
    if phase == "evaluate":
        todo = [r for r in runs if not (remaining and eval_state(plan, r) == "done")]
        startup = 0.0 if rates.measured_evals else rates.startup_s / 2  # a measured rate has it in already
        return makespan(sorted((startup + plan.eval_steps(r) / rates.eval_steps_per_s for r in todo),
                               reverse=True), lanes)
    return 0.0


def ordered_units(plan: Plan, runs: list[RunSpec], rates: Rates) -> list[list[RunSpec]]:
    """The launch units of `runs` in the order single jobs start: pre-training first, then what an earlier
    sitting started (its results come soonest), longest first."""
    units = launch_units(plan, runs)
    units.sort(key=lambda u: (u[0].phase != "pretrain", not any(last_step(r) for r in u),
                              -train_seconds(plan, u[0], rates, sum(r.total_steps - last_step(r) for r in u))))
    return units


def makespan_with_needs(durations: list[float], needs: list[set[int]], lanes: int) -> float:
    """Wall time of jobs on `lanes` workers where job j may start only once the jobs in needs[j] have ended:
    each free worker takes the first job in the list that is ready then (as Runner.run does)."""
    free, finish, queue = [0.0] * max(1, lanes), {}, list(range(len(durations)))
    while queue:
        lane = free.index(min(free))
        now = free[lane]
        ready = [j for j in queue if all(d in finish and finish[d] <= now for d in needs[j])]
        if ready:
            finish[ready[0]] = now + durations[ready[0]]
            free[lane] = finish[ready[0]]
            queue.remove(ready[0])
            continue
        later = [finish[d] for j in queue for d in needs[j] if d in finish and finish[d] > now]
        if not later:
            break  # what is left needs a job that is not in the list
        free[lane] = min(later)
    return max(finish.values(), default=0.0)


def training_seconds(plan: Plan, runs: list[RunSpec], rates: Rates, remaining: bool) -> float:
    """Estimated wall time of the (remaining) training of `runs`: sweeps phase after phase; single jobs in one
    pass, a fine-tuning job starting when its pre-training ends."""
    if plan.study.launch == "sweeps":
        return sum(phase_seconds(plan, phase, runs, rates, remaining) for phase in ("pretrain", "target"))
    todo = [r for r in runs if r.phase in ("pretrain", "target") and not (remaining and finished(plan, r))]
    units = ordered_units(plan, todo, rates)
    index = {r.key: n for n, unit in enumerate(units) for r in unit}
    durations = [rates.startup_s + train_seconds(plan, u[0], rates, sum(
        max(0, r.total_steps - (last_step(r) if remaining else 0)) for r in u)) for u in units]
    needs = [{index[r.source.key] for r in u if r.source is not None and r.source.key in index} for u in units]
    return makespan_with_needs(durations, needs, plan.study.jobs)


def _sweep_durations(plan: Plan, runs: list[RunSpec], rates: Rates, remaining: bool) -> list[list[float]]:
    out = []
    for sweep in sweeps(plan, runs):
        units = launch_units(plan, sweep)
        out.append([rates.startup_s + train_seconds(plan, u[0], rates, sum(
            max(0, r.total_steps - (last_step(r) if remaining else 0)) for r in u)) for u in units])
    return out


def duration(seconds: float) -> str:
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    return f"{hours}h {rest // 60:02d}m" if hours else f"{rest // 60}m {rest % 60:02d}s"
