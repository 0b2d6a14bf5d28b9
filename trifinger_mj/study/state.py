"""What is on disk: how far each run and its evaluation got, what a live study process runs, the measured
evaluation times."""

from __future__ import annotations

import json
import os
from pathlib import Path


from trifinger_mj.lifetime import alive
from trifinger_mj.run_lock import holder
from trifinger_mj.study.plan import Plan, RunSpec
from trifinger_mj.yaml_files import load_yaml


def trained_steps(run: RunSpec) -> int:
    """The env steps of the run's last finish (0 if it has not finished)."""
    if not (run.run_dir / "checkpoints" / "final.pt").is_file():
        return 0
    try:
        return int(json.loads((run.run_dir / "summary.json").read_text()).get("env_steps", 0))
    except (OSError, ValueError, TypeError):
        return 0


def run_done(run: RunSpec) -> bool:
    """Finished at the study's budget, or before it by its stop rule (stop_at); a run finished at a smaller
    budget is extended when the study reruns."""
    return trained_steps(run) >= max(run.total_steps, 1) or stopped_early(run)


# Settings an exported run may differ in from the plan and still be its result: the seed's own.
PER_SEED_SETTINGS = ("seed", "transfer.source")


def export_problem(plan: Plan, run: RunSpec) -> str | None:
    """Why results/ holds no finished result of `run` as the study now plans it, or None where it does: its
    budget reached (or its stop rule met), the same settings, and its final evaluation with this study's
    episodes and seed."""
    if run.key not in plan.exports:
        plan.exports[run.key] = _export_problem(plan, run)
    return plan.exports[run.key]


def _settings_changed(record: dict, run: RunSpec) -> str:
    """How a saved config record differs from the run's planned config, seed aside ('' where it does not)."""
    from trifinger_mj.config import changed_settings, config_from_dict, config_to_dict

    saved = config_to_dict(config_from_dict(record))
    changed = [c for c in changed_settings(saved, run.config) if c.split(":")[0] not in PER_SEED_SETTINGS]
    return "; ".join(changed[:3]) + (", ..." if len(changed) > 3 else "")


def _export_problem(plan: Plan, run: RunSpec) -> str | None:
    out = plan.results_dir / run.export_key
    try:
        summary = json.loads((out / "summary.json").read_text())
        changed = _settings_changed(load_yaml(out / "config.yaml")["config"], run)
    except (OSError, ValueError, KeyError, TypeError):
        return "not exported"
    # Settings first: an export of other settings is another experiment, whatever its length (stale_exports).
    if changed:
        return f"exported with other settings ({changed})"
    steps = summary.get("env_steps", 0)
    # total_steps is a run-time setting to changed_settings (a run may be extended), so the budget is checked
    # here: exactly the plan's, as the report wants it (load_task), or less where the stop rule ended it
    if steps != run.total_steps and not (summary.get("stopped") and steps < run.total_steps):
        return f"exported at {steps:,} of {run.total_steps:,} env steps"
    if run.config.get("transfer", {}).get("zero_shot_episodes") and "zero_shot" not in summary.get("transfer", {}):
        return "exported without its zero-shot evaluation"
    if run.source is not None:  # transfer.source is per seed above: the source agent is checked here
        problem = _source_problem(plan, run, summary.get("transfer", {}))
        if problem:
            return problem
    try:
        evaluation = json.loads((out / "eval" / "results.json").read_text())
    except (OSError, ValueError):
        return "exported without its final evaluation"
    meta, ev = evaluation.get("meta", {}), plan.study.evaluation
    if (meta.get("episodes"), meta.get("seed")) != (ev["episodes"], ev["seed"]) or \
            not set(run.splits) <= set(evaluation.get("splits", {})):
        return "exported with another final evaluation"
    return None


def _source_problem(plan: Plan, run: RunSpec, transfer: dict) -> str | None:
    """Why a fine-tuning run's export was not fine-tuned from a source agent of the kind the plan names (its
    folder and settings, a length its budget and stop rule allow), or None.

    Any agent the source's settings train counts, not only the one in runs/ or results/ today: a fresh
    clone has the exported sources but not the replay buffers fine-tuning needs, so it trains them again,
    and that is not bit-identical on another machine. Each fine-tuned seed is then one draw of (source,
    fine-tuning); which source agent it loaded (summary.json's source_fingerprint) decides only whether two
    conditions' seeds are paired (claims.compare)."""
    source = run.source
    if not run_done(source):
        problem = export_problem(plan, source)
        if problem is not None:
            other = problem.startswith("exported with other settings")
            return ("exported with other settings (from its source, " if other else
                    f"exported, but its source is not done ({source.key}: ") + problem + ")"
    checkpoint = Path(str(transfer.get("checkpoint", "")))  # <runs>/<source folder>/seed=K/checkpoints/final.pt
    folder = (checkpoint.parents[2].name, checkpoint.parents[1].name) if len(checkpoint.parts) >= 4 else None
    if folder is not None and folder != (source.run_dir.parent.name, source.run_dir.name):
        return f"exported with other settings (fine-tuned from {folder[0]}/{folder[1]}, not {source.key})"
    steps = transfer.get("source_env_steps")
    by_rule = bool(source.config.get("stop_at"))  # a stop rule ends a source anywhere up to its budget
    if not isinstance(steps, int) or steps > source.total_steps or (not by_rule and steps != source.total_steps):
        allowed = f"at most {source.total_steps:,} (its stop rule)" if by_rule else f"{source.total_steps:,}"
        return (f"exported with other settings (fine-tuned from a source of {steps} env steps; {source.key} "
                f"trains {allowed})")
    return None


def run_settings_problem(run: RunSpec) -> str | None:
    """The settings a run folder's run differs in from the plan's (a run an older version of the study left in
    a folder of the same name), or None: such a run is no result of this plan, finished or not."""
    try:
        changed = _settings_changed(load_yaml(run.run_dir / "config.yaml"), run)
    except (OSError, ValueError, KeyError, TypeError):
        return None  # not started, or not readable: the run's own start says what is wrong
    if not changed:
        return None
    return f"{run.run_dir} holds a run with other settings ({changed}): not this plan's; move it away to train it"


def stale_exports(plan: Plan) -> dict[str, str]:
    """The exported runs made with other settings than the plan's, by export key, with why: the report
    leaves them out (they answer another experiment). Asked afresh: runs trained again since export_problem
    was first asked have replaced their exports."""
    plan.exports.clear()
    problems = {r.export_key: export_problem(plan, r) for r in plan.runs}
    return {key: why for key, why in problems.items() if why and why.startswith("exported with other settings")}


def finished(plan: Plan, run: RunSpec) -> bool:
    """Trained in runs/, or exported to results/ as the study plans it (a fresh clone, or seeds added to a
    study, trains only what is missing). An exported source whose files are not here counts only while no
    run still to train fine-tunes from it: that run needs the source's checkpoint and replay buffer."""
    if run_done(run):
        return True
    if export_problem(plan, run) is not None:
        return False
    return all(finished(plan, r) for r in plan.runs if r.source is run)


def stopped_early(run: RunSpec) -> bool:
    """Ended by its stop_at rule before its budget (summary.json's ``stopped``)."""
    if trained_steps(run) == 0:
        return False
    return bool(json.loads((run.run_dir / "summary.json").read_text()).get("stopped"))


def last_step(run: RunSpec) -> int:
    """The env step of the last logged episode (0 if none): how far an unfinished run got."""
    path = run.run_dir / "episodes.csv"
    if not path.is_file():
        return 0
    with open(path, "rb") as f:
        f.seek(0, os.SEEK_END)
        f.seek(max(0, f.tell() - 400))
        lines = f.read().decode(errors="replace").strip().splitlines()
    try:
        return int(lines[-1].split(",")[0])
    except (ValueError, IndexError):
        return 0


def resume_step(run: RunSpec) -> int | None:
    """The env step an unfinished run resumes from: its latest checkpoint's (0: none, it starts over), or
    None if that checkpoint cannot be read."""
    latest = run.run_dir / "checkpoints" / "latest.pt"
    if not latest.is_file():
        return 0
    from trifinger_mj.agent.checkpoint import read_extra

    try:
        return int(read_extra(latest)["loop"]["env_steps"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def run_state(plan: Plan, run: RunSpec, running: set[str]) -> str:
    """done (trained, or exported as planned), other settings (its folder holds a finished run of other
    settings: run_settings_problem), running (a process holds its lock, or this study's job trains it),
    interrupted (resumes from its checkpoint), or left (not started)."""
    if run_done(run) and run_settings_problem(run):
        return "other settings"
    if finished(plan, run):
        return "done"
    if run.key in running or holder(run.run_dir) is not None:
        return "running"
    if (run.run_dir / "checkpoints" / "latest.pt").exists() or (run.run_dir / "episodes.csv").exists():
        return "interrupted"
    return "left"


def eval_state(plan: Plan, run: RunSpec) -> str:
    """done (results.json newer than final.pt, with this study's episodes and seed), stale, left, or waiting
    (the run has not finished)."""
    if not run_done(run):
        return "done" if finished(plan, run) else "waiting"  # exported, its evaluation with it
    path = run.run_dir / "eval" / "results.json"
    if not path.is_file():
        return "left"
    try:
        meta = json.loads(path.read_text()).get("meta", {})
    except (ValueError, OSError):
        return "stale"
    ev = plan.study.evaluation
    if meta.get("episodes") != ev["episodes"] or meta.get("seed") != ev["seed"]:
        return "stale"
    if path.stat().st_mtime < (run.run_dir / "checkpoints" / "final.pt").stat().st_mtime:
        return "stale"
    return "done"


def read_state(runs_dir: Path) -> dict:
    """What a live study process on `runs_dir` says it is running (empty if none)."""
    path = runs_dir / ".study_state.json"
    try:
        state = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return state if alive(state.get("pid")) else {}


def read_timings(runs_dir: Path) -> dict:
    try:
        return json.loads((runs_dir / "study_timings.json").read_text())
    except (OSError, ValueError):
        return {}
