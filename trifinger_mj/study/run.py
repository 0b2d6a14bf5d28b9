"""Running a study: the jobs, `jobs` at a time, stopped on a signal; the training, evaluation and report phases;
the lock that keeps a second study process off the same runs."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterable, NamedTuple

from trifinger_mj.lifetime import alive, child_env
from trifinger_mj.provenance import study_env
from trifinger_mj.run_lock import holder
from trifinger_mj.study import report
from trifinger_mj.study.definition import StudyError
from trifinger_mj.study.export import export_run, run_export
from trifinger_mj.study.plan import PLAN_CACHE, Plan, RunSpec, launch_units, sweeps
from trifinger_mj.study.progress import summary_text
from trifinger_mj.study.schedule import duration, measure_rates, ordered_units, training_seconds
from trifinger_mj.study.state import (eval_state, export_problem, finished, read_timings, run_done,
                                      run_settings_problem, stale_exports, trained_steps)


class Runner:
    """Starts commands, `lanes` at a time, each in its own process group with its output in a log file; on
    SIGINT/SIGTERM sends SIGTERM to each of them (a training run checkpoints and exits) and stops. The
    commands stop when the study dies, kill -9 included (trifinger_mj/lifetime.py), and so do their workers."""

    def __init__(self, plan: Plan, lock_path: Path, env: dict[str, str] | None = None) -> None:
        self.plan = plan
        self.env = {**child_env(), **(env or {})}  # what the commands get beside this process's environment
        self.state_path = plan.runs_dir / ".study_state.json"
        self.lock_path = lock_path
        self.running: dict[str, subprocess.Popen] = {}
        self.phase = ""
        self.stopping = False

    def write_state(self) -> None:
        tmp = self.state_path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"pid": os.getpid(), "phase": self.phase, "running": sorted(self.running)}))
        tmp.replace(self.state_path)

    def stop(self, signum: int, _frame: Any) -> None:
        self.stopping = True
        for proc in self.running.values():
            try:
                os.killpg(proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass

    def run(self, jobs: list[tuple[str, list[str], Path]], lanes: int, describe,
            ready: Callable[[str], bool] = lambda name: True,
            on_done: Callable[[str, int, float], None] = lambda name, code, seconds: None,
            busy: Callable[[str], str | None] = lambda name: None,
            ) -> dict[str, tuple[int, float]]:
        """Run (name, command, log) jobs, each once `ready(name)` holds (the first ready one in the queue takes
        a free lane), calling `on_done(name, exit code, seconds)` as each ends; returns name -> (exit code,
        seconds). Jobs that never became ready have no result. A job that fails while `busy(name)` names
        another process training its runs is reported as still running there, not as failed."""
        queue, results, started = list(jobs), {}, {}
        logs = {}
        try:
            while queue or self.running:
                while len(self.running) < lanes and not self.stopping:
                    waiting = [job for job in queue if ready(job[0])]
                    if not waiting:
                        break
                    queue.remove(waiting[0])
                    name, command, log = waiting[0]
                    log.parent.mkdir(parents=True, exist_ok=True)
                    logs[name] = open(log, "a")
                    logs[name].write(f"$ {shlex.join(command)}\n")
                    logs[name].flush()
                    self.running[name] = subprocess.Popen(command, stdout=logs[name], stderr=subprocess.STDOUT,
                                                          start_new_session=True, env=self.env)
                    started[name] = time.monotonic()
                    self.write_state()
                    print(f"{time.strftime('%H:%M:%S')} start  {describe(name)} "
                          f"({len(self.running)} running, {len(queue)} queued)", flush=True)
                if self.stopping and not self.running:
                    break
                time.sleep(0.2)
                for name, proc in list(self.running.items()):
                    if proc.poll() is None:
                        continue
                    seconds = time.monotonic() - started[name]
                    results[name] = (proc.returncode, seconds)
                    del self.running[name]
                    logs.pop(name).close()
                    self.write_state()
                    elsewhere = busy(name) if proc.returncode else None
                    if elsewhere:
                        print(f"{time.strftime('%H:%M:%S')} still running {describe(name)}: in use by {elsewhere}",
                              flush=True)
                    else:
                        status = ("done " if proc.returncode == 0 else "stopped" if self.stopping
                                  else f"FAILED (exit {proc.returncode})")
                        print(f"{time.strftime('%H:%M:%S')} {status} {describe(name)} in {duration(seconds)}",
                              flush=True)
                    try:
                        on_done(name, proc.returncode, seconds)
                    except Exception as err:  # noqa: BLE001 - a failed export must not orphan the other jobs
                        print(f"after {describe(name)}: {type(err).__name__}: {err} (the report phase retries)",
                              flush=True)
                if self.stopping and not self.running:
                    break
                if not self.running and not any(ready(job[0]) for job in queue):
                    break  # what is left waits on jobs that failed
        except BaseException:  # a bug or ^C here: the jobs run in their own sessions, so stop them first
            self.stop(signal.SIGTERM, None)
            for proc in self.running.values():
                proc.wait()
            raise
        finally:
            for handle in logs.values():
                handle.close()
        return results


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.=-]+", "_", name)


def run_training_phase(plan: Plan, runner: Runner, phases: tuple[str, ...], runs: list[RunSpec]) -> list[str]:
    """Train the unfinished runs of `phases`, each once its source has finished (with launch: runs, a
    fine-tuning job starts as soon as its pre-training has, while the other lanes train what needs none);
    returns problems (failed or blocked runs, and runs still running in another process)."""
    study = plan.study
    todo, problems = [], []
    for run in runs:
        if run.phase not in phases:
            continue
        if run_done(run) and (problem := run_settings_problem(run)):
            problems.append(f"{run.key}: {problem}")
            continue
        if finished(plan, run):
            continue
        if plan.study.inherits(run.group, run.condition) and (problem := start_from_base(plan, run)):
            problems.append(f"{run.key}: {problem}")
            continue
        if run.source is not None and not run_done(run.source) and run.source not in todo:
            problems.append(f"{run.key}: not started, its source {run.source.key} has not finished")
            continue
        todo.append(run)
        why = export_problem(plan, run)
        if why not in (None, "not exported"):
            print(f"{run.key}: {plan.results_dir / run.export_key} {why}: trained again")
    problems += _leave_out_runs_in_use(plan, todo)
    phase = "+".join(phases)
    if not todo:
        for name in phases:
            print(f"phase {name}: nothing to train")
        return problems
    rates = measure_rates(plan)
    log_dir = plan.runs_dir / "logs" / phase
    if study.launch == "sweeps":
        batches = [(f"sweep {n + 1}", sweep) for n, sweep in enumerate(sweeps(plan, todo))]
        lanes, n_jobs = (len(batches) if plan.concurrent_sweeps else 1), study.jobs
    else:
        units = ordered_units(plan, todo, rates)
        batches = [(u[0].key if len(u) == 1 else f"{u[0].group}/{u[0].condition} (population)", u) for u in units]
        lanes, n_jobs = study.jobs, 1
    members = dict(batches)
    jobs = [(name, plan.launch_command(unit, n_jobs), log_dir / f"{_safe(name)}.log") for name, unit in batches]
    # With single jobs, each run is evaluated and exported as soon as it has trained (first in the queue, so
    # they go before the next training job): results/ grows as the study goes, and a study stopped for the
    # night leaves the results of every run it has evaluated behind (--report-only then builds the report).
    evaluations = {} if study.launch == "sweeps" else {
        f"eval:{r.key}": r for r in runs if r.phase in phases and eval_state(plan, r) != "done"}
    jobs = [_evaluation_job(plan, name, run) for name, run in evaluations.items()] + jobs

    def describe(name: str) -> str:
        if name in evaluations:
            return f"evaluate {evaluations[name].key}"
        unit = members[name]
        steps = sum(r.total_steps for r in unit)
        what = ", ".join(r.key for r in unit) if len(unit) <= 3 else f"{len(unit)} runs ({unit[0].key}, ...)"
        return f"{what} ({steps:,} env steps)"

    trained_by = {run.key: name for name, unit in batches for run in unit}

    def ready(name: str) -> bool:
        if name in evaluations:  # once its training job has exited, not merely written its final checkpoint
            run = evaluations[name]
            return run_done(run) and trained_by.get(run.key) not in runner.running
        return all(r.source is None or run_done(r.source) for r in members[name])

    def on_done(name: str, code: int, seconds: float) -> None:
        if name in evaluations and code == 0:  # a failed evaluation is retried (and reported) by its phase
            _after_evaluation(plan, evaluations[name], seconds)

    def busy(name: str) -> str | None:
        """Who else trains the job's runs (taken by another process since the check above), if anyone."""
        if name in evaluations:
            return None
        return next((line for run in members[name] if (line := holder(run.run_dir))), None)

    seconds = training_seconds(plan, todo, rates, remaining=True)
    print(f"phase {phase}: training {len(todo)} runs ({sum(r.total_steps for r in todo):,} env steps; "
          f"about {duration(seconds)}); logs in {log_dir}")
    results = runner.run(jobs, lanes, describe, ready, on_done, busy)
    if runner.stopping:
        _wait_until_stopped([run for name, unit in batches if name in results for run in unit])
    for name, unit in batches:
        for run in unit:
            if run_done(run):
                continue
            code = results.get(name, (None, 0))[0]
            log = log_dir / f"{_safe(name)}.log"
            elsewhere = holder(run.run_dir) if code else None
            if elsewhere:
                problems.append(f"{run.key}: still running in another process ({elsewhere}); not trained here: "
                                "rerun the study once it has finished")
            elif not run.run_dir.exists() and code == 0:
                problems.append(f"{run.key}: the launcher finished but {run.run_dir} was not made; the run folder "
                                f"naming of trifinger_mj.train may have changed (log: {log})")
            elif code is None and name not in results and run.source is not None and not run_done(run.source):
                problems.append(f"{run.key}: not started, its source {run.source.key} did not finish")
            elif code is None:
                problems.append(f"{run.key}: not finished (stopped); rerun the study to resume it")
            else:
                problems.append(f"{run.key}: not finished (exit {code}); last lines of {log}:\n"
                                + _tail(log, 8))
    return problems


def start_from_base(plan: Plan, run: RunSpec) -> str | None:
    """In a study that continues another: a run not started here begins as a copy of the other study's
    finished run of the same folder (its checkpoints and replay buffer), which training then extends to this
    study's budget; the sources are the other study's runs and are not trained here (`new_runs` are this
    study's own and do not come here). Returns why the run cannot start, or None."""
    base = plan.study.continues
    again = f"run `python -m trifinger_mj.study {base} --select '{run.key}'` first"
    if run.phase == "pretrain":
        return None if run_done(run) else f"a source of study {base}, which this study continues, not finished " \
                                          f"in {run.run_dir}: {again}"
    if run.run_dir.exists():
        return None
    origin = plan.base_run_dir(run)
    if not (origin / "checkpoints" / "final.pt").is_file() or not (origin / "summary.json").is_file():
        return (f"this study extends study {base}'s finished run of the same settings, and {origin} holds none "
                f"(only a run of exactly these settings, total_steps aside, has this folder there): {again}")
    partial = run.run_dir.with_name(run.run_dir.name + ".copying")  # a copy cut short is never a run folder
    shutil.rmtree(partial, ignore_errors=True)
    shutil.copytree(origin, partial)
    partial.rename(run.run_dir)
    print(f"{run.key}: copied from {origin}; it goes on from {trained_steps(run):,} env steps", flush=True)
    return None


def _leave_out_runs_in_use(plan: Plan, todo: list[RunSpec]) -> list[str]:
    """Take out of `todo` the runs another process trains (an earlier study's job, a run started by hand): a
    launch would be refused. In a population the other members of the run's condition wait with it. Returns
    what was left out, as problems."""
    in_use = {run.key: line for run in todo if (line := holder(run.run_dir))}
    problems = []
    for unit in launch_units(plan, list(todo)):
        taken = [run.key for run in unit if run.key in in_use]
        if not taken:
            continue
        for run in unit:
            todo.remove(run)
            if run.key in in_use:
                problem = (f"{run.key}: still running in another process ({in_use[run.key]}); not started here: "
                           "rerun the study once it has finished")
            else:
                problem = f"{run.key}: not started: it trains in one process with {taken[0]}, which is still running"
            print(problem, flush=True)
            problems.append(problem)
    return problems


STOP_WAIT_S = 60.0


def _wait_until_stopped(runs: list[RunSpec]) -> None:
    """After a stop signal: wait until no process trains `runs` any more (a sweep's workers write their
    checkpoints after its launcher has exited), so that the study exits with its runs stopped."""
    deadline = time.monotonic() + STOP_WAIT_S
    while any(holder(run.run_dir) for run in runs):
        if time.monotonic() > deadline:
            left = ", ".join(run.key for run in runs if holder(run.run_dir))
            print(f"still stopping after {STOP_WAIT_S:g} s: {left}", flush=True)
            return
        time.sleep(0.2)


def _tail(path: Path, lines: int) -> str:
    try:
        text = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return "    (no log)"
    return "\n".join("    " + line for line in text[-lines:])


def _evaluation_job(plan: Plan, name: str, run: RunSpec) -> tuple[str, list[str], Path]:
    return name, plan.evaluate_command(run), plan.runs_dir / "logs" / "evaluate" / f"{_safe(run.key)}.log"


def _after_evaluation(plan: Plan, run: RunSpec, seconds: float) -> None:
    """Record an evaluation's time (for the estimates) and export the run, now that it is complete."""
    if eval_state(plan, run) != "done" or trained_steps(run) > run.total_steps:
        return
    timings = read_timings(plan.runs_dir)
    timings[run.key] = {"eval_seconds": round(seconds, 2), "eval_steps": plan.eval_steps(run)}
    (plan.runs_dir / "study_timings.json").write_text(json.dumps(timings, indent=1, sort_keys=True))
    export_run(plan, run)  # if it fails, the runner says so and the report phase exports again


def run_evaluation_phase(plan: Plan, runner: Runner, runs: list[RunSpec]) -> list[str]:
    todo = [r for r in runs if eval_state(plan, r) in ("left", "stale")]
    waiting = [r for r in runs if eval_state(plan, r) == "waiting"]
    problems = [f"{r.key}: not evaluated, the run has not finished" for r in waiting]
    if not todo:
        print("phase evaluate: nothing to evaluate")
        return problems
    by_name = {f"eval:{r.key}": r for r in todo}
    jobs = [_evaluation_job(plan, name, r) for name, r in by_name.items()]
    print(f"phase evaluate: {len(todo)} evaluations ({plan.study.evaluation['episodes']} episodes per split); "
          f"logs in {plan.runs_dir / 'logs' / 'evaluate'}")

    def on_done(name: str, code: int, seconds: float) -> None:
        if code == 0:
            _after_evaluation(plan, by_name[name], seconds)

    results = runner.run(jobs, plan.study.jobs, lambda name: f"evaluate {by_name[name].key}", on_done=on_done)
    for (name, _, log), run in zip(jobs, by_name.values()):
        code, _ = results.get(name, (None, 0.0))
        if code == 0 and eval_state(plan, run) == "done":
            continue
        if code is None:
            problems.append(f"{run.key}: evaluation stopped before it finished")
        else:
            problems.append(f"{run.key}: evaluation failed (exit {code}):\n" + _tail(log, 8))
    return problems


def run_analysis(plan: Plan, runner: Runner) -> list[str]:
    """`python -m trifinger_mj.analyze` per task on the exported results, into <runs>/analysis/<task>/ (again
    only where results are newer than the analysis)."""
    problems = []
    baseline = plan.study.report["baseline"]
    for task in plan.study.tasks:
        folder = plan.results_dir / task
        out = plan.runs_dir / "analysis" / task
        if not (folder / baseline).exists() or _latest_mtime(folder.rglob("*")) < _latest_mtime([out / "report.md"]):
            continue
        command = [sys.executable, "-m", "trifinger_mj.analyze", str(folder), "--baseline", baseline,
                   "--window", str(plan.study.report["window"]), "--out", str(out)]
        log = plan.runs_dir / "logs" / "analyze" / f"{task}.log"
        result = runner.run([(f"analyze:{task}", command, log)], 1, lambda name: f"analyze {task} -> {out}")
        if result.get(f"analyze:{task}", (1, 0))[0] != 0:
            problems.append(f"analyze {task} failed:\n" + _tail(log, 8))
    return problems


def _latest_mtime(paths: Iterable[Path]) -> float:
    return max((p.stat().st_mtime for p in paths if p.exists()), default=0.0)


STUDY_LOCK = ".study.lock"


def study_locks(plan: Plan) -> list[tuple[Path, str]]:
    """The lock files a study process holds while it runs, each with what a second process is told the first
    is doing: its runs folder, its results folder (exported into), and its report (other studies' reports may
    share the docs folder)."""
    return [(plan.runs_dir / STUDY_LOCK, f"working on {plan.runs_dir}"),
            (plan.results_dir / STUDY_LOCK, f"exporting to {plan.results_dir}"),
            (plan.docs_dir / f".{plan.study.report_name}{STUDY_LOCK}",
             f"writing {plan.docs_dir / plan.study.report_name}.md")]


class HeldLocks(NamedTuple):
    files: list[Path]  # the lock files taken
    made: list[Path]  # the folders made for them, innermost first


def acquire_locks(locks: list[tuple[Path, str]]) -> HeldLocks:
    """Take every lock or none: StudyError naming the process that holds one (checked for all before any folder
    is made), or a folder that cannot be made."""
    for path, doing in locks:
        pid = _holder(path)
        if pid is not None:
            raise StudyError(f"another study process (pid {pid}) is {doing}; wait for it, or use --status")
    held = HeldLocks([], [])
    try:
        for path, doing in locks:
            missing = [p for p in (path.parent, *path.parent.parents) if not p.exists()]
            _acquire(path, doing)
            held.files.append(path)
            held.made.extend(missing)
    except BaseException:
        release_locks(held)
        raise
    return held


def release_locks(held: HeldLocks) -> None:
    """Remove the lock files, then the folders made for them that are still empty."""
    for path in held.files:
        path.unlink(missing_ok=True)
    for path in held.made:
        with contextlib.suppress(OSError):  # not empty: a run, an export or a report went into it
            path.rmdir()


def _holder(lock: Path) -> int | None:
    """The pid of the live study process (not this one) that holds `lock`, or None."""
    try:
        pid = int(lock.read_text().strip() or 0)
    except (OSError, ValueError):
        return None
    return pid if alive(pid) and pid != os.getpid() else None


def _acquire(lock: Path, doing: str) -> None:
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            pid = _holder(lock)
            if pid is not None:
                raise StudyError(f"another study process (pid {pid}) is {doing}; wait for it, or use --status") from None
            lock.unlink(missing_ok=True)  # left by a process that died
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except OSError as err:
        raise StudyError(f"cannot write {lock.parent} ({err.strerror or err}): choose another folder with --runs, "
                         "--results or --docs") from None
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)


def run_study(plan: Plan, runs: list[RunSpec]) -> int:
    locks = study_locks(plan)
    taken = acquire_locks(locks)
    lock = locks[0][0]
    if plan.cache is not None:
        (plan.runs_dir / PLAN_CACHE).write_text(json.dumps(plan.cache))
    # Each run records the registration it was trained under (trifinger_mj/provenance.py).
    runner = Runner(plan, lock, study_env(plan.study.name, plan.study.registration))
    previous = {s: signal.signal(s, runner.stop) for s in (signal.SIGINT, signal.SIGTERM)}
    problems: list[str] = []
    try:
        print(summary_text(plan, runs), flush=True)
        # Sweeps are launched phase by phase (a sweep's jobs start together); single jobs as their sources finish.
        phases = [("pretrain",), ("target",)] if plan.study.launch == "sweeps" else [("pretrain", "target")]
        for group in phases:
            runner.phase = "+".join(group)
            problems += run_training_phase(plan, runner, group, runs)
            if runner.stopping:
                break
            print(summary_text(plan, runs), flush=True)
        if not runner.stopping:
            runner.phase = "evaluate"
            problems += run_evaluation_phase(plan, runner, runs)
        if not runner.stopping:
            runner.phase = "report"
            problems += run_export(plan, plan.runs)
            problems += run_analysis(plan, runner)
            try:
                path = report.build_report(plan.study, plan.results_dir, plan.docs_dir, stale_exports(plan))
                print(f"report: {path}")
            except StudyError as err:  # a damaged export or claims file
                problems.append(str(err))
        print(summary_text(plan, runs), flush=True)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        (plan.runs_dir / ".study_state.json").unlink(missing_ok=True)
        release_locks(taken)
    if runner.stopping:
        print("stopped: the runs in progress wrote checkpoints; rerun the same command to continue", file=sys.stderr)
        return 130
    if problems:
        print(f"{len(problems)} problem(s):\n" + "\n".join(f"- {p}" for p in problems), file=sys.stderr)
        return 1
    return 0
