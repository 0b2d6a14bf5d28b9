"""The study command (trifinger_mj.study): its plan (order, dependencies, folders, budgets), --dry-run, a full
tiny study (runs, evaluations, exported results, report), a rerun that skips what is finished, a killed run
that resumes, bad study files that fail before anything runs, and the report's verdicts on synthetic
curves whose answer is known."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from trifinger_mj import analyze
from trifinger_mj.agent import SAC, WHOLE_MODEL, SACConfig, load, save
from trifinger_mj.paths import data_dir
from trifinger_mj.study import report as study_report
from trifinger_mj.study.cli import main
from trifinger_mj.study.definition import load_study
from trifinger_mj.study.export import TRANSFER_CHECKPOINT, _portable, binned_curve, export_run
from trifinger_mj.study.plan import PLAN_CACHE, RunSpec, build_plan, launch_units, sweeps
from trifinger_mj.study.progress import dry_run_text, summary_text
from trifinger_mj.study.run import Runner
from trifinger_mj.study.schedule import makespan_with_needs
from trifinger_mj.study.state import export_problem, finished, run_settings_problem, stale_exports, eval_state, last_step, run_done, run_state

from helpers import descendants, hold_lock, wait_until_gone

pytestmark = pytest.mark.system


TINY = data_dir("conf") / "study" / "tiny.yaml"
SMALL = data_dir("conf") / "study" / "small.yaml"


def dirs(root: Path) -> list[str]:
    return ["--runs", str(root / "runs"), "--results", str(root / "results"), "--docs", str(root / "docs")]


def variant(tmp_path: Path, stem: str, base: Path = TINY, **changes) -> Path:
    """A copy of a study file with top-level keys replaced."""
    data = yaml.safe_load(base.read_text())
    data.update(changes)
    path = tmp_path / f"{stem}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def files_under(root: Path) -> dict[str, float]:
    return {str(p.relative_to(root)): p.stat().st_mtime for p in root.rglob("*") if p.is_file()}


# ----------------------------------------------------------------------------------------------------------
# The plan


@pytest.fixture(scope="module")
def small_plan(tmp_path_factory):
    root = tmp_path_factory.mktemp("small")
    return build_plan(load_study(SMALL), root / "runs", root / "results", root / "docs")


def test_small_study_plan_order_dependencies_and_budgets(small_plan):
    plan, s = small_plan, small_plan.study
    assert len(s.seeds) >= 3
    phases = [r.phase for r in plan.runs]
    assert phases == sorted(phases, key=["pretrain", "target"].index)  # pre-training first
    pre = {r.key: r for r in plan.phase("pretrain")}
    assert sorted(pre) == [f"pretrain/{n}/seed={k}" for n in ("fixed", "grasp") for k in s.seeds]
    target = plan.phase("target")
    per_task = {t: {r.condition for r in target if r.group == t} for t in s.tasks}
    base = {"scratch", "whole", "policy", "three_stage"}  # and on each task the curricula its claims name
    assert per_task == {"size": base | {"two_stage_early", "two_stage_middle", "two_stage_late"},
                        "goal": base | {"across_whole", "across_policy", "two_stage_middle"},
                        "mass": base | {"two_stage_400", "two_stage_early"}}
    for run in target:
        cond = s.conditions[run.condition]
        if cond.source:  # seed K fine-tunes from the pre-training run's seed K, by its folder
            assert run.source is pre[f"pretrain/{cond.source}/seed={run.seed}"]
            assert str(run.source.run_dir.parent) + "/seed=${seed}" in run.overrides["transfer.source"]
        else:
            assert run.source is None and "transfer.source" not in run.overrides
        # the study-wide overrides reach every run, with the quickstart's interface and schedule
        quickstart = {"task.env.max_target_step=0.03", "agent.lr=0.001", "agent.lr_final=0.0001"}
        assert quickstart <= set(run.overrides.values())
        assert run.total_steps == 150_000 and run.splits == ["in", "ood"]
    assert all(r.splits == ["in"] for r in pre.values())
    assert {r.total_steps for r in pre.values() if r.condition == "grasp"} == {100_000}
    assert {r.total_steps for r in pre.values() if r.condition == "fixed"} == {600_000}  # a cap: stop_at=0.9
    switches = {r.condition: r.switches for r in target if r.group == "size"}
    assert switches["two_stage_early"] == [40_500] and switches["two_stage_middle"] == [60_000]
    assert switches["two_stage_late"] == [90_000] and switches["three_stage"] == [19_500, 60_000]
    assert all("size_advanced_text" in " ".join(r.overrides.values()) for r in target if r.group == "size")
    assert len({r.run_dir for r in plan.runs}) == len(plan.runs)  # one folder per run
    seeds_of = {}
    for run in plan.runs:
        seeds_of.setdefault(run.run_dir.parent, set()).add(run.seed)
    assert set(map(frozenset, seeds_of.values())) == {frozenset(s.seeds)}  # a condition's seeds share a folder


@pytest.mark.parametrize("path", sorted((data_dir("conf") / "study").glob("*.yaml")), ids=lambda p: p.stem)
def test_every_study_file_reads_and_plans(path, tmp_path):
    # Each run's config is composed and checked as train.py would (build_plan): a bad setting in any
    # study file fails here, not hours into a study.
    plan = build_plan(load_study(path), tmp_path / "runs", tmp_path / "results", tmp_path / "docs")
    assert plan.runs and plan.study.name == path.stem


def test_sweeps_are_exact_products(small_plan):
    """Each -m sweep expands (as Hydra's basic sweeper does) into exactly its runs' overrides."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    for phase in ("pretrain", "target"):
        runs = small_plan.phase(phase)
        groups = sweeps(small_plan, runs)
        assert sorted(r.key for g in groups for r in g) == sorted(r.key for r in runs)
        assert len(groups) < len(runs) / 2  # seeds and conditions that differ in one key share a sweep
        for group in groups:
            command = small_plan.launch_command(group, 2)
            task_overrides = [a for a in command[4:] if not a.startswith("hydra")]
            jobs = BasicSweeper.split_arguments(parser.parse_overrides(task_overrides), None)[0]
            # A population's seeds share one job (seed=0 population=3): the expected jobs are the distinct ones.
            expected = {tuple(sorted(small_plan.run_overrides(r))) for r in group}
            assert sorted(map(sorted, jobs)) == sorted(map(list, expected)) and len(jobs) == len(expected)


def test_source_seed_zero_fine_tunes_every_seed_from_seed_zero(tmp_path):
    path = variant(tmp_path, "zero", source_seed=0)
    plan = build_plan(load_study(path), tmp_path / "runs", tmp_path / "results", tmp_path / "docs")
    assert [r.key for r in plan.phase("pretrain")] == ["pretrain/fixed/seed=0"]
    fine = [r for r in plan.runs if r.source is not None]
    assert len(fine) == 2 and all(r.source.key == "pretrain/fixed/seed=0" for r in fine)
    assert all(r.overrides["transfer.source"].endswith('/seed=0"') for r in fine)


def test_population_pools_every_conditions_seeds(tmp_path):
    conditions = {**yaml.safe_load(TINY.read_text())["conditions"],
                  "middle": {"overrides": ["+experiment=small/curriculum"], "switch_at": [0.5]}}
    path = variant(tmp_path, "pop", population=True, launch="runs", conditions=conditions)
    plan = build_plan(load_study(path), tmp_path / "runs", tmp_path / "results", tmp_path / "docs")
    units = launch_units(plan, plan.runs)
    assert sorted(sorted(r.key for r in u) for u in units) == sorted([
        ["pretrain/fixed/seed=0", "pretrain/fixed/seed=1"], ["goal/scratch/seed=0", "goal/scratch/seed=1"],
        ["goal/middle/seed=0", "goal/middle/seed=1"], ["goal/whole/seed=0", "goal/whole/seed=1"]])
    for unit in units:  # one process for both seeds: seed=0 population=2; each member resolves its own source
        command = plan.launch_command(unit, 1)
        assert "population=2" in command and "seed=0" in command
    whole = next(u for u in units if u[0].condition == "whole")
    assert "seed=${seed}" in " ".join(plan.launch_command(whole, 1))


MORE_SEEDS = {"seeds": [2, 3], "runs": ["goal/whole"], "alpha": 0.0294, "registered": "seeds 2-3 after a first look"}


def test_more_seeds_train_the_named_runs_and_their_sources_only(tmp_path):
    path = variant(tmp_path, "more", population=True, launch="runs", more_seeds=MORE_SEEDS)
    plan = build_plan(load_study(path), tmp_path / "runs", tmp_path / "results", tmp_path / "docs")
    assert [r.key for r in plan.runs] == [
        *(f"pretrain/fixed/seed={s}" for s in range(4)), "goal/scratch/seed=0", "goal/scratch/seed=1",
        *(f"goal/whole/seed={s}" for s in range(4))]
    assert plan.runs[-1].source.key == "pretrain/fixed/seed=3"
    whole = [r for r in plan.runs if r.condition == "whole"]
    assert plan.population_seeds(whole[3]) == [0, 1, 2, 3]
    # with seeds 0-1 done, one process trains the added seeds: population=2 from seed 2
    command = plan.launch_command([r for r in whole if r.seed >= 2], 1)
    assert "population=2" in command and "seed=2" in command and "seed=0" not in command


@pytest.mark.parametrize("change, message", [
    ({"seeds": [1, 2]}, "seeds [1] are already the study's seeds"),
    ({"runs": ["goal/middle"]}, "'goal/middle' is not a task/condition this study runs"),
    ({"runs": ["size/whole"]}, "'size/whole' is not a task/condition this study runs"),
    ({"alpha": 0.1}, "alpha: must be a significance level in (0, 0.05], got 0.1"),
    ({"registered": None}, "registered: say when the seeds were added"),
    ({"seed": [2]}, "unknown key 'seed'"),
])
def test_bad_more_seeds_fail_when_the_study_is_read(tmp_path, change, message):
    path = variant(tmp_path, "bad_more", more_seeds={**MORE_SEEDS, **change})
    with pytest.raises(ValueError, match="more_seeds") as err:
        load_study(path)
    assert message in str(err.value), err.value


def test_fine_tuning_against_its_own_start_shows_the_first_look_the_added_seeds_and_all(tmp_path):
    from trifinger_mj.study import claims

    study = load_study(variant(tmp_path, "more", more_seeds=MORE_SEEDS))
    gains = {0: 0.10, 1: 0.12, 2: 0.11, 3: 0.13}  # known answers: each pair p > 0.05, all four p < 0.001
    endpoints = claims.Endpoints("goal", 200.0, None)
    endpoints.values["whole"] = {s: {"jump": 0.5, "in": 0.5 + g} for s, g in gains.items()}
    endpoints.sources["whole"] = {s: f"agent {s}" for s in gains}
    endpoints.values["scratch"] = {s: {"jump": 0.0, "in": 0.5} for s in (0, 1)}
    endpoints.sources["scratch"] = {0: None, 1: None}
    lines = study_report.kept_lines(study, {"goal": study_report.TaskData("goal", {}, endpoints)})
    rows = [line for line in lines if line.startswith("| 2 |")]
    assert [row.split(" | ")[1:4] + row.split(" | ")[-2:] for row in rows] == [
        ["whole", "first look", "2", "0.05", "keeps |"], ["whole", "added seeds", "2", "0.05", "keeps |"],
        ["whole", "all", "4", "0.0294", "builds |"]], rows  # scratch loaded nothing: no row
    assert "+0.115 [" in rows[2] and "Seeds [2, 3] were added to goal/whole" in " ".join(lines)


def test_dry_run_lists_everything_and_changes_nothing(tmp_path, capsys, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError(f"--dry-run started a process: {args}")

    monkeypatch.setattr(subprocess, "Popen", refuse)
    monkeypatch.setattr(subprocess, "run", refuse)
    before = files_under(tmp_path)
    assert main(["--config", str(TINY), *dirs(tmp_path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert files_under(tmp_path) == before and not (tmp_path / "runs").exists()
    for key in ("pretrain/fixed/seed=0", "pretrain/fixed/seed=1", "goal/scratch/seed=1", "goal/whole/seed=0"):
        assert key in out
    assert "blocked until pretrain/fixed/seed=0 finishes" in out
    assert "-m trifinger_mj.train" in out and "-m trifinger_mj.evaluate" in out and "sweep of 2" in out
    assert "estimated total wall time" in out


def _export(plan, run, env_steps=None, source_steps=None, source_folder=None, gamma=None) -> None:
    """A run's export in results/ as export_run writes it (the files export_problem reads)."""
    out = plan.results_dir / run.export_key
    (out / "eval").mkdir(parents=True, exist_ok=True)
    transfer = {"mode": run.config["transfer"]["mode"]}
    if run.config["transfer"]["zero_shot_episodes"]:
        transfer["zero_shot"] = {"fractional_success_mean": 0.1, "success_mean": 0.0, "episodes": 100.0}
    if run.source is not None:
        folder = source_folder or run.source.run_dir.parent.name
        transfer["checkpoint"] = f"runs/{folder}/seed={run.source.seed}/checkpoints/final.pt"
        transfer["source_env_steps"] = run.source.total_steps if source_steps is None else source_steps
    summary = {"env_steps": run.total_steps if env_steps is None else env_steps, "stopped": None,
               "transfer": transfer}
    (out / "summary.json").write_text(json.dumps(summary))
    config = json.loads(json.dumps(run.config))
    if gamma is not None:
        config["agent"]["gamma"] = gamma
    (out / "config.yaml").write_text(yaml.safe_dump({"run": {"key": run.key}, "config": config}))
    ev = plan.study.evaluation
    (out / "eval" / "results.json").write_text(json.dumps(
        {"meta": {"episodes": ev["episodes"], "seed": ev["seed"]}, "splits": {s: {} for s in run.splits}}))


def test_exports_count_as_done_only_as_planned(tmp_path):
    """An export counts as done only at the plan's budget, and a fine-tuning run's only if it fine-tuned
    from the source agent the plan names: total_steps and transfer.source are not compared as settings."""
    plan = build_plan(load_study(TINY), tmp_path / "runs", tmp_path / "results", tmp_path / "docs")
    runs = {r.key: r for r in plan.runs}

    def asked(key):  # export_problem as a new study process asks it (its answers are kept per process)
        plan.exports.clear()
        return export_problem(plan, runs[key])

    for run in plan.runs:
        _export(plan, run)
    assert all(asked(r.key) is None and finished(plan, r) for r in plan.runs) and stale_exports(plan) == {}
    # trained past the budget (an export from before the budget was lowered): the report leaves it out
    # (load_task), so it must not count as done either
    _export(plan, runs["goal/scratch/seed=0"], env_steps=225)
    assert asked("goal/scratch/seed=0") == "exported at 225 of 200 env steps"
    assert not finished(plan, runs["goal/scratch/seed=0"])
    _export(plan, runs["goal/scratch/seed=0"])
    # fine-tuned from a source of another length, or from another source folder (other pre-training settings)
    _export(plan, runs["goal/whole/seed=0"], source_steps=100)
    _export(plan, runs["goal/whole/seed=1"], source_folder="+experiment=small_pretrain_fixed,agent.gamma=0.9")
    assert "a source of 100 env steps" in asked("goal/whole/seed=0") and not finished(plan, runs["goal/whole/seed=0"])
    assert "agent.gamma=0.9/seed=1, not pretrain/fixed/seed=1" in asked("goal/whole/seed=1")
    assert set(stale_exports(plan)) == {"goal/whole/seed=0", "goal/whole/seed=1"}  # the report leaves them out
    # a source exported with other settings: what was fine-tuned from it was too
    _export(plan, runs["goal/whole/seed=0"])
    _export(plan, runs["goal/whole/seed=1"])
    _export(plan, runs["pretrain/fixed/seed=0"], gamma=0.9)
    assert "from its source" in asked("goal/whole/seed=0") and "agent.gamma" in asked("goal/whole/seed=0")
    assert asked("goal/whole/seed=1") is None
    # exports replaced since they were first asked about (trained again in this study process): the report's
    # list of stale exports is asked afresh
    assert export_problem(plan, runs["pretrain/fixed/seed=0"]) is not None  # the answer kept
    _export(plan, runs["pretrain/fixed/seed=0"])
    assert stale_exports(plan) == {}


def test_a_source_trained_again_by_its_stop_rule_keeps_what_was_fine_tuned_from_it(tmp_path):
    """A fresh clone trains its sources again (their replay buffers are not exported); under a stop rule
    the new agent may stop at another length. What was fine-tuned from the earlier one stays a result."""
    plan = build_plan(load_study(TINY), tmp_path / "runs", tmp_path / "results", tmp_path / "docs")
    runs = {r.key: r for r in plan.runs}
    source = runs["pretrain/fixed/seed=0"]
    source.config["stop_at"] = 0.9  # as the small study's fixed-push pre-training
    for run in plan.runs:
        _export(plan, run)
    _export(plan, runs["goal/whole/seed=0"], source_steps=source.total_steps // 2)  # an earlier draw's length
    assert export_problem(plan, runs["goal/whole/seed=0"]) is None
    plan.exports.clear()
    _export(plan, runs["goal/whole/seed=0"], source_steps=source.total_steps + 100)  # past the source's budget
    assert f"at most {source.total_steps:,}" in export_problem(plan, runs["goal/whole/seed=0"])


@pytest.mark.parametrize("change, message", [
    ({"tasks": {"sizes": {}}}, "unknown task 'sizes'"),
    ({"conditions": {"scratch": {"overrides": ["+experiment=small/baseline"]},
                     "whole": {"overrides": ["transfer=whole"], "source": "grasp"}}},
     "source 'grasp' is not a pre-training run"),
    ({"seeds_": [0]}, "unknown key 'seeds_'"),
    ({"conditions": {"scratch": {"overides": []}}}, "unknown key 'overides'"),
    ({"overrides": ["agent.lrr=0.1"]}, "agent.lrr"),
    ({"overrides": ["seed=3"]}, "the study sets seed itself"),
    ({"overrides": ["agent.lr=1e-3,1e-4"]}, "is a sweep"),
    ({"overrides": ["agent.lr=-1"]}, "agent.lr"),
    ({"report": {"baseline": "nothing"}}, "'nothing' is not a condition"),
    ({"report": {"own_start_alpha": 0.1}}, "own_start_alpha: must be a significance level in (0, 0.05], got 0.1"),
])
def test_bad_study_file_fails_before_anything_runs(tmp_path, capsys, change, message):
    path = variant(tmp_path, "bad", **change)
    assert main(["--config", str(path), *dirs(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert message in err and str(path) in err, err
    assert not (tmp_path / "runs").exists()


# ----------------------------------------------------------------------------------------------------------
# A whole tiny study



def test_full_run_trains_evaluates_exports_and_reports(tiny_study):
    root, plan, out = tiny_study
    assert len(plan.runs) == 6
    for run in plan.runs:
        assert run_done(run) and eval_state(plan, run) == "done", run.key
        splits = json.loads((run.run_dir / "eval" / "results.json").read_text())["splits"]
        assert set(splits) == set(run.splits)
        exported = root / "results" / run.export_key
        for name in ("curve.csv", "summary.json", "evaluations.csv", "config.yaml", "eval/results.json"):
            assert (exported / name).is_file(), exported / name
        config = yaml.safe_load((exported / "config.yaml").read_text())
        assert config["config"]["seed"] == run.seed and "trifinger_mj.train" in config["run"]["command"]
        # a pre-training run's networks are exported as a transfer source that works without runs/
        assert (exported / TRANSFER_CHECKPOINT).is_file() == (run.phase == "pretrain")
        if run.phase == "pretrain":
            agent = SAC(56, 9, SACConfig(device="cpu", hidden_sizes=(32, 32)))
            loaded = load(exported / TRANSFER_CHECKPOINT, agent, WHOLE_MODEL)
            assert loaded.counters["env_steps"] == run.total_steps
    sizes = sum(p.stat().st_size for p in (root / "results").rglob("*") if p.is_file() and p.suffix != ".pt")
    assert sizes < 200_000
    report = (root / "docs" / "study_tiny.md").read_text()
    # every run records the registration it was trained under, and the report counts them
    for run in plan.runs:
        summary = json.loads((root / "results" / run.export_key / "summary.json").read_text())
        assert summary["launched_under"] == {"study": "tiny", "registration": plan.study.registration}, run.key
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", summary["started_at"])
    assert f"registration is `{plan.study.registration}`" in report and "Of the 6 runs, 6 were trained under it." in report
    assert "| 3 | 2 | 5.1.1 | Whole-model transfer gives a jump start on task 2." in report
    assert "not run yet" in report  # e.g. policy-only transfer, which the tiny study does not run
    assert list((root / "docs" / "images").glob("study_tiny_goal_*.png"))
    # the sources' lengths and evaluations, and the zero-shot level of each transferred seed
    assert "| fixed | 0 | 200 | at its budget | " in report and "| fixed | 1 | 200 | at its budget | " in report
    assert "| 2 | whole | 2 | " in report
    # what fine-tuning brought besides the loaded parts, so that a gain over scratch can be read
    assert "- Fine-tuning, as run: whole (task 2): loads the source's actor, critic, critic_target, log_alpha" in report
    assert "scratch (task 2)" not in report.split("- Learning from scratch")[0].split("## Set-up")[1]
    assert "start with none of this (a fresh critic without layer norm, an empty buffer)" in report  # tiny's scratch
    # each fine-tuned seed against its own start: final in-distribution evaluation minus zero-shot
    gains = []
    for seed in (0, 1):
        exported = root / "results" / "goal" / "whole" / f"seed={seed}"
        zero_shot = json.loads((exported / "summary.json").read_text())["transfer"]["zero_shot"]
        final = json.loads((exported / "eval" / "results.json").read_text())["splits"]["in"]
        gains.append(final["fractional_success_mean"] - zero_shot["fractional_success_mean"])
    kept = report.split("Fine-tuning against its own start")[1].split("## ")[0]
    assert f"| 2 | whole | all | 2 | {sum(gains) / 2:+.3f} [" in kept
    # the order: pre-training sweep, then the target sweeps, then evaluations
    starts = [line for line in out.splitlines() if " start " in line and "analyze" not in line]
    assert "pretrain/fixed" in starts[0] and all("evaluate" in s for s in starts[-6:])
    # the composed plan is cached for --status, and the cache gives the same plan
    cached = build_plan(load_study(TINY), root / "runs", root / "results", root / "docs", use_cache=True)
    assert (root / "runs" / PLAN_CACHE).is_file()
    assert [(r.run_dir, r.overrides, r.total_steps) for r in cached.runs] == \
        [(r.run_dir, r.overrides, r.total_steps) for r in plan.runs]
    # analyze reads the exported layout
    assert analyze.main([str(root / "results" / "goal"), "--baseline", "scratch", "--window", "2",
                         "--out", str(root / "analysis_check")]) == 0


def test_rerun_skips_everything_finished(tiny_study, capsys):
    root, plan, _ = tiny_study
    watched = [p for p in [*(root / "runs").rglob("summary.json"), *(root / "runs").rglob("results.json"),
                           *(root / "runs").rglob("final.pt"), *(root / "results").rglob("*"),
                           *(root / "docs").rglob("*")] if p.is_file()]
    before = {p: p.stat().st_mtime_ns for p in watched}
    assert main(["tiny", *dirs(root)]) == 0
    out = capsys.readouterr().out
    assert "phase pretrain: nothing to train" in out and "phase target: nothing to train" in out
    assert "phase evaluate: nothing to evaluate" in out and " start " not in out
    assert {p: p.stat().st_mtime_ns for p in watched} == before


def test_export_leaves_out_evaluations_of_an_earlier_final_agent(tiny_study, tmp_path):
    root, plan, _ = tiny_study
    source = next(r for r in plan.runs if r.key == "goal/scratch/seed=0")
    run = dataclasses.replace(source, run_dir=tmp_path / "run")
    shutil.copytree(source.run_dir, run.run_dir)
    copy = dataclasses.replace(plan, results_dir=tmp_path / "results")
    out = copy.results_dir / run.export_key
    assert export_run(copy, run) and (out / "eval" / "results.json").is_file()
    final = run.run_dir / "checkpoints" / "final.pt"  # the run trained on (extended): its evaluation is stale
    later = (run.run_dir / "eval" / "results.json").stat().st_mtime + 10
    os.utime(final, (later, later))
    assert eval_state(copy, run) == "stale"
    assert export_run(copy, run) and not (out / "eval").exists()
    assert (out / "curve.csv").is_file() and (out / "summary.json").is_file()


def test_report_only_rebuilds_the_report_from_results_alone(tiny_study, tmp_path):
    root, _, _ = tiny_study
    hidden = root / "runs_hidden"
    (root / "runs").rename(hidden)  # no run folders: the report comes from results/ alone
    try:
        assert main(["tiny", "--report-only", "--results", str(root / "results"), "--docs", str(tmp_path)]) == 0
    finally:
        hidden.rename(root / "runs")
    rebuilt = (tmp_path / "study_tiny.md").read_text()
    assert rebuilt == (root / "docs" / "study_tiny.md").read_text()
    assert sorted(p.name for p in (tmp_path / "images").iterdir()) == \
        sorted(p.name for p in (root / "docs" / "images").iterdir())


def test_a_seed_added_on_a_fresh_clone_trains_only_that_seed(tiny_study, tmp_path):
    root, plan, _ = tiny_study
    shutil.copytree(root / "results", tmp_path / "results")  # a fresh clone: the exported results, no runs/
    path = variant(tmp_path, "three_seeds", seeds=[0, 1, 2])
    result = subprocess.run([sys.executable, "-m", "trifinger_mj.study", "--config", str(path), *dirs(tmp_path)],
                            capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    trained = sorted(p.parent.name + "/" + p.name for p in (tmp_path / "runs").glob("*/seed=*"))
    assert len(trained) == 3 and all(t.endswith("/seed=2") for t in trained), trained  # its source, scratch, whole
    grown = build_plan(load_study(path), tmp_path / "runs", tmp_path / "results", tmp_path / "docs")
    assert all(finished(grown, r) for r in grown.runs)
    report = (tmp_path / "docs" / "study_tiny.md").read_text()
    assert "| 2 | whole | 3 | " in report  # the zero-shot table has the three seeds
    # an export made with other settings is no result of the plan: it trains again
    data = yaml.safe_load(TINY.read_text())
    changed = variant(tmp_path, "changed", overrides=[*data["overrides"], "agent.gamma=0.9"])
    other = build_plan(load_study(changed), tmp_path / "runs2", tmp_path / "results", tmp_path / "docs")
    run = next(r for r in other.runs if r.key == "goal/scratch/seed=0")
    assert "agent.gamma: 0.99 -> 0.9" in export_problem(other, run) and not finished(other, run)
    stale = stale_exports(other)  # and the report leaves them out, naming them
    assert len(stale) == len(other.runs)
    text = study_report.build_report(other.study, tmp_path / "results", tmp_path / "docs2", stale).read_text()
    assert "Left out, exported with other settings than this study file's" in text and "scratch/seed=0" in text
    assert export_problem(plan, next(r for r in plan.runs if r.key == "goal/scratch/seed=0")) is None
    # a finished run in runs/ with other settings (an older study's, in a folder of the same name) is named
    older = dataclasses.replace(run, run_dir=next(r for r in plan.runs if r.key == run.key).run_dir)
    assert "agent.gamma: 0.99 -> 0.9" in run_settings_problem(older) and run_done(older)
    assert run_settings_problem(next(r for r in plan.runs if r.key == run.key)) is None
    # and the status and --dry-run say so, instead of counting it done (a changed preset keeps its folder name)
    assert run_state(other, older, set()) == "other settings"
    older_plan = dataclasses.replace(other, runs=[older if r.key == older.key else r for r in other.runs])
    assert "1 hold finished runs of other settings" in summary_text(older_plan)
    assert "holds a run with other settings (agent.gamma: 0.99 -> 0.9" in dry_run_text(older_plan, older_plan.runs)


def test_a_killed_run_resumes_where_it_stopped(tmp_path):
    # One longer run, launched one run per call (launch: runs, the default); SIGTERM to the study mid-run.
    data = yaml.safe_load(TINY.read_text())
    data.update(launch="runs", pretrain={}, tasks={"goal": {"total_steps": 3000}},
                conditions={"scratch": {"overrides": ["+experiment=small/baseline"]}})
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    command = [sys.executable, "-m", "trifinger_mj.study", "--config", str(path), *dirs(tmp_path),
               "--select", "goal/scratch/seed=0"]
    plan = build_plan(load_study(path), tmp_path / "runs", tmp_path / "results", tmp_path / "docs")
    run = next(r for r in plan.runs if r.key == "goal/scratch/seed=0")
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 300
    while not (run.run_dir / "checkpoints" / "latest.pt").exists() and time.monotonic() < deadline:
        assert proc.poll() is None, proc.stdout.read()
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, out
    assert not run_done(run) and run_state(plan, run, set()) in ("interrupted", "running")
    stopped_at = last_step(run)
    assert 0 < stopped_at < 3000
    time.sleep(0.1)
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert run_done(run)
    assert "resuming" in (run.run_dir / "train.log").read_text()
    with open(run.run_dir / "episodes.csv", newline="") as f:
        steps = [int(r["env_step"]) for r in csv.DictReader(f)]
    assert steps == sorted(set(steps)) and steps[-1] == 3000  # no gap, no duplicated steps
    other = next(r for r in plan.runs if r.key == "goal/scratch/seed=1")
    assert not other.run_dir.exists()  # --select left it alone


@pytest.mark.parametrize("stop", [signal.SIGKILL, signal.SIGTERM])
def test_a_stopped_study_leaves_no_process_behind(tmp_path, stop):
    # The pre-training sweep (2 joblib workers under `train -m`) is training when the study is killed (kill -9)
    # or stopped (SIGTERM): every process under the study ends, each run with a checkpoint, at once (kill -9)
    # or before the study itself exits (SIGTERM).
    data = yaml.safe_load(TINY.read_text())
    data["pretrain"]["fixed"]["total_steps"] = 1_000_000
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    output = tmp_path / "study.log"
    proc = subprocess.Popen([sys.executable, "-m", "trifinger_mj.study", "--config", str(path), *dirs(tmp_path)],
                            stdout=open(output, "w"), stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 300
    while len(list((tmp_path / "runs").rglob("episodes.csv"))) < 2:  # both jobs are training
        assert proc.poll() is None and time.monotonic() < deadline, output.read_text()
        time.sleep(0.2)
    processes = descendants(proc.pid)
    proc.send_signal(stop)
    assert proc.wait(timeout=120) == (-signal.SIGKILL if stop == signal.SIGKILL else 130), output.read_text()
    assert wait_until_gone(processes, 20 if stop == signal.SIGKILL else 2) == [], output.read_text()
    logs = sorted((tmp_path / "runs").rglob("train.log"))
    assert len(logs) == 2 and all("stopped by signal 15" in log.read_text() for log in logs)
    assert "FAILED" not in output.read_text()


def test_a_rerun_that_finds_a_run_in_use_says_it_is_still_running(tmp_path):
    plan = build_plan(load_study(TINY), tmp_path / "runs", tmp_path / "results", tmp_path / "docs")
    run = next(r for r in plan.runs if r.key == "goal/scratch/seed=0")
    holder = hold_lock(run.run_dir)  # e.g. an earlier sitting's job, still training
    try:
        result = subprocess.run([sys.executable, "-m", "trifinger_mj.study", "tiny", *dirs(tmp_path),
                                 "--select", run.key], capture_output=True, text=True, timeout=300)
        assert run_state(plan, run, set()) == "running"
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    out = result.stdout + result.stderr
    assert f"{run.key}: still running in another process (pid {holder.pid} on " in out
    assert "FAILED" not in out and " start " not in out
    assert sorted(p.name for p in run.run_dir.iterdir()) == ["run.lock"]  # not launched into it


def test_status_counts_a_run_as_running_while_its_lock_is_held_and_resumes_from_its_checkpoint(tmp_path):
    plan = build_plan(load_study(TINY), tmp_path / "runs", tmp_path / "results", tmp_path / "docs")
    run = plan.runs[0]
    (run.run_dir / "checkpoints").mkdir(parents=True)
    # killed at env step 1,050 just now, its last checkpoint at 1,000: fresh files, no process
    (run.run_dir / "episodes.csv").write_text("env_step,episode\n1000,40\n1050,42\n")
    agent = SAC(56, 9, SACConfig(device="cpu", hidden_sizes=(32, 32)))
    save(run.run_dir / "checkpoints" / "latest.pt", agent, extra={"loop": {"env_steps": 1000}})
    assert run_state(plan, run, set()) == "interrupted"
    assert f"{run.key:<32} {run.total_steps:>9,} steps  interrupted at step 1,000: resumes" in \
        dry_run_text(plan, plan.runs)
    holder = hold_lock(run.run_dir)
    try:
        assert run_state(plan, run, set()) == "running"
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert run_state(plan, run, set()) == "interrupted"


def test_runner_starts_each_job_once_its_dependency_is_done_and_skips_what_waits_on_a_failure(tmp_path, capsys):
    # Two lanes: "tune" waits on "pre" while "other", which needs nothing, takes the free lane at once;
    # "after_bad" waits on "bad", which fails, so it never starts and the runner still returns. A job is
    # done when it has written its marker file, as a run is when it has written its final checkpoint.
    runner = Runner(SimpleNamespace(runs_dir=tmp_path), tmp_path / "lock")

    def job(name: str, code: int = 0) -> tuple[str, list[str], Path]:
        script = f"import pathlib, time; time.sleep(0.5); pathlib.Path({str(tmp_path / name)!r}).touch()"
        if code:
            script = f"raise SystemExit({code})"
        return name, [sys.executable, "-c", script], tmp_path / f"{name}.log"

    needs = {"tune": "pre", "after_bad": "bad"}
    results = runner.run([job("pre"), job("tune"), job("other"), job("bad", 3), job("after_bad")], 2,
                         describe=lambda name: name,
                         ready=lambda name: name not in needs or (tmp_path / needs[name]).exists())
    events = [line.split()[1:3] for line in capsys.readouterr().out.splitlines()]
    starts = [name for word, name in events if word == "start"]
    assert starts[:2] == ["pre", "other"]  # "other" does not queue behind the waiting "tune"
    assert events.index(["start", "tune"]) > events.index(["done", "pre"])
    assert {name: code for name, (code, _) in results.items()} == {"pre": 0, "tune": 0, "other": 0, "bad": 3}
    assert "after_bad" not in starts


def test_a_failing_after_job_step_does_not_stop_the_other_jobs(tmp_path, capsys):
    runner = Runner(SimpleNamespace(runs_dir=tmp_path), tmp_path / "lock")
    quick = [sys.executable, "-c", "pass"]
    jobs = [(name, quick, tmp_path / f"{name}.log") for name in ("a", "b", "c")]

    def on_done(name: str, code: int, seconds: float) -> None:
        if name == "a":
            raise RuntimeError("disk full")

    results = runner.run(jobs, 1, describe=lambda name: name, on_done=on_done)
    assert sorted(results) == ["a", "b", "c"] and not runner.running
    assert "after a: RuntimeError: disk full" in capsys.readouterr().out


def test_the_estimate_starts_each_job_when_what_it_needs_has_ended():
    # lane 1: job 0 (0-10), then job 2, which needs job 0 (10-15); lane 2: job 1 (0-1), job 3 (1-6), then idle
    assert makespan_with_needs([10, 1, 5, 5], [set(), set(), {0}, set()], 2) == 15
    assert makespan_with_needs([10, 1, 5, 5], [set()] * 4, 2) == 11  # without the dependency
    assert makespan_with_needs([3, 4], [set(), set()], 1) == 7


def test_a_run_finished_at_a_smaller_budget_is_not_done(tmp_path):
    run = RunSpec("goal/scratch/seed=0", "target", "goal", "scratch", 0, {}, run_dir=tmp_path,
                        total_steps=150_000)
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "final.pt").write_bytes(b"")
    (tmp_path / "summary.json").write_text(json.dumps({"env_steps": 100_000}))
    assert not run_done(run)  # the study extends it to its budget
    (tmp_path / "summary.json").write_text(json.dumps({"env_steps": 150_000}))
    assert run_done(run)
    # A run its stop_at rule ended before the budget is done: a source trained until it succeeds.
    (tmp_path / "summary.json").write_text(json.dumps({"env_steps": 90_000, "stopped": {"env_step": 90_000}}))
    assert run_done(run)


# ----------------------------------------------------------------------------------------------------------
# Export and the report on known curves


def test_exported_curve_gives_analyze_the_same_metrics(tmp_path):
    rng = np.random.default_rng(0)
    rows = [{"env_step": str(125 * (k + 1)), "episode": str(k + 1), "stage": str(int(k >= 40)),
             "return": str(rng.normal()), "length": "125", "fractional_success": str(rng.uniform()),
             "mean_fractional_success": str(rng.uniform()), "success": str(int(rng.uniform() > 0.5)),
             "wall_time": str(0.5 * k)} for k in range(160)]
    bins = binned_curve(rows, 4, 250)
    assert len(bins) == 40 and sum(b["episodes"] for b in bins) == 160
    assert all(b["env_step"] % 500 == 0 for b in bins)
    for folder, name in ((tmp_path / "full" / "c" / "seed=0", "episodes.csv"),
                         (tmp_path / "binned" / "c" / "seed=0", "curve.csv")):
        folder.mkdir(parents=True)
        table = rows if name == "episodes.csv" else bins
        with open(folder / name, "w", newline="") as f:
            writer = csv.DictWriter(f, list(table[0]))
            writer.writeheader()
            writer.writerows(table)
        (folder / "summary.json").write_text(json.dumps({"curriculum_stages": ["preliminary", "advanced"]}))
    full, = analyze.find_runs([tmp_path / "full"], "fractional_success")
    binned, = analyze.find_runs([tmp_path / "binned"], "fractional_success")
    assert list(binned.steps) == list(full.steps)
    a, b = (analyze.per_seed_metrics(r, 20, 0.5, False) for r in (full, binned))
    for key in ("start", "final"):  # windows of whole bins: exact
        assert a[key] == pytest.approx(b[key], abs=1e-4), key
    assert a["area"] == pytest.approx(b["area"], abs=0.005)  # the rolling mean inside a bin: close


def test_fine_tuning_figures_split_within_from_across_task_deterministically():
    s = load_study(SMALL)  # 2 conditions start from each pre-training: the tie goes to `fixed`, declared first
    assert study_report.finetune_groups(s, "size") == (["whole", "policy"], [])
    assert study_report.finetune_groups(s, "goal") == (["whole", "policy"], ["across_whole", "across_policy"])


def test_exported_text_holds_no_path_of_this_machine(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = f'{{"checkpoint": "{tmp_path}/runs/study/x/seed=0/checkpoints/final.pt", "other": "/elsewhere/a"}}'
    assert _portable(text.encode()) == b'{"checkpoint": "runs/study/x/seed=0/checkpoints/final.pt", "other": "/elsewhere/a"}'


def test_an_exported_transfer_source_holds_no_path_of_this_machine(tiny_study, monkeypatch):
    """transfer.pt is a pickle, not text: the paths in its record (out_dir, transfer.source) are cut as well."""
    from trifinger_mj.agent.checkpoint import read_extra
    root, plan, _ = tiny_study
    monkeypatch.chdir(root)  # the machine's working directory, as for a study run from its repository
    run = next(r for r in plan.runs if r.phase == "pretrain")
    exported = root / "results" / run.export_key / TRANSFER_CHECKPOINT
    assert str(root) in repr(read_extra(run.run_dir / "checkpoints" / "final.pt"))
    exported.unlink()
    export_run(plan, run)
    assert str(root) not in repr(read_extra(exported)) and read_extra(exported)["record"]["out_dir"] == "runs"
    agent = SAC(56, 9, SACConfig(device="cpu", hidden_sizes=(32, 32)))
    assert load(exported, agent, WHOLE_MODEL).counters["env_steps"] == run.total_steps


def test_report_sets_each_condition_beside_the_study_it_compares_with(tiny_study, tmp_path):
    root, _, _ = tiny_study
    shutil.copytree(root / "results", tmp_path / "mine")
    shutil.copytree(root / "results", tmp_path / "tiny")  # study tiny's exports, beside this study's
    # there, scratch seed 0 ends 0.1 lower: here, scratch is 0.05 better on average
    path = tmp_path / "tiny" / "goal" / "scratch" / "seed=0" / "eval" / "results.json"
    data = json.loads(path.read_text())
    here = [json.loads((root / "results" / "goal" / "scratch" / f"seed={s}" / "eval" / "results.json").read_text())
            ["splits"]["in"]["fractional_success_mean"] for s in (0, 1)]
    data["splits"]["in"]["fractional_success_mean"] -= 0.1
    path.write_text(json.dumps(data))
    tiny = load_study(TINY)
    study = dataclasses.replace(tiny, report={**tiny.report, "compare_with": "tiny"})
    text = study_report.build_report(study, tmp_path / "mine", tmp_path / "docs").read_text()
    table = text.split("## Against study `tiny`")[1].split("\n## ")[0]
    mean = sum(here) / 2
    assert f"| 2 | scratch | in | 2 vs 2 | {mean:.3f} vs {mean - 0.05:.3f} | +0.050 [" in table, table
    assert "| 2 | scratch | ood | 2 vs 2 | " in table and "| 2 | whole | in | 2 vs 2 | " in table
    # the training curves are the same files there: the late curve differs by nothing
    assert re.search(r"\| 2 \| scratch \| late curve \| 2 vs 2 \| (\S+) vs \1 \| \+0\.000 \[", table), table
    # a name that is no study fails when the study file is read, before anything runs
    for name in ("no such/study", "no_such_study"):
        bad = variant(tmp_path, "bad_compare", report={"compare_with": name})
        with pytest.raises(ValueError, match="compare_with"):
            load_study(bad)


# ----------------------------------------------------------------------------------------------------------
# A study that continues another's runs to a longer budget


@pytest.fixture(scope="module")
def tiny_base(tmp_path_factory):
    """Study tiny run once more, launched one run per call (launch: runs, the small study's), with its runs
    where a study that continues it looks (runs/study/<name> beside its own); the continuing studies' tests
    check that they leave it as it is. Returns the runs' root, the plan and the study's console output."""
    root = tmp_path_factory.mktemp("continued") / "study"
    path = variant(root.parent, "tiny", launch="runs")  # the runs are study tiny's: launch is no run setting
    result = subprocess.run([sys.executable, "-m", "trifinger_mj.study", "--config", str(path), "--runs",
                             str(root / "tiny"), "--results", str(root.parent / "results" / "tiny"), "--docs",
                             str(root.parent / "docs")], capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    plan = build_plan(load_study(TINY), root / "tiny", root.parent / "results" / "tiny", root.parent / "docs")
    return root, plan, result.stdout


def test_single_jobs_are_evaluated_and_exported_as_they_finish(tiny_base):
    # launch: runs: fine-tuning waits for its source only, and each run is evaluated and exported right after
    # it trains, so the evaluation phase at the end finds nothing left
    root, plan, out = tiny_base
    lines = out.splitlines()

    def at(word: str, what: str) -> int:
        return next(n for n, line in enumerate(lines) if f" {word} " in line and f" {what} " in f"{line} ")

    for run in plan.runs:
        assert at("done", run.key) < at("start", f"evaluate {run.key}"), run.key
        if run.source is not None:
            assert at("done", run.source.key) < at("start", run.key), run.key
        assert (root.parent / "results" / "tiny" / run.export_key / "eval" / "results.json").is_file()
    assert "phase evaluate: nothing to evaluate" in out


def test_a_continuing_study_extends_copies_of_the_other_studys_runs_and_leaves_them_alone(tiny_base, tmp_path,
                                                                                          capsys):
    root, base, _ = tiny_base  # both studies' runs side by side, as runs/study/<name>
    before = files_under(root / "tiny")
    tiny = yaml.safe_load(TINY.read_text())
    longer = variant(tmp_path, "tiny_long", name="tiny_long", continues="tiny",
                     tasks={"goal": {"total_steps": 300}},
                     report={**tiny["report"], "name": "study_tiny_long", "own_start_alpha": 0.01})
    long_dirs = ["--runs", str(root / "tiny_long"), "--results", str(tmp_path / "results" / "tiny_long"),
                 "--docs", str(tmp_path / "docs")]
    assert main(["--config", str(longer), *long_dirs]) == 0
    assert files_under(root / "tiny") == before  # the continued study's runs are untouched
    plan = build_plan(load_study(longer), root / "tiny_long", tmp_path / "results" / "tiny_long", tmp_path / "docs")
    for run, was in zip(plan.runs, base.runs):
        assert run.key == was.key
        if run.phase == "pretrain":  # the sources are the other study's, not trained again here
            assert run.run_dir == was.run_dir
            continue
        assert run.run_dir == root / "tiny_long" / was.run_dir.relative_to(root / "tiny")
        summary = json.loads((run.run_dir / "summary.json").read_text())
        assert summary["env_steps"] == 300 and eval_state(plan, run) == "done"
        steps = [int(r["env_step"]) for r in csv.DictReader(open(run.run_dir / "episodes.csv"))]
        assert steps == sorted(steps) and steps[0] < 200 < steps[-1]  # one curve, on from the other's
        if run.source is not None:  # the jump start is the one measured before the first run's updates
            assert summary["transfer"]["zero_shot"] == \
                json.loads((was.run_dir / "summary.json").read_text())["transfer"]["zero_shot"]
    assert not list((root / "tiny_long").glob("+experiment=small_pretrain_fixed*"))
    # the sources' summaries and evaluations are reported here; their networks are exported with study tiny's
    assert not list((tmp_path / "results" / "tiny_long").rglob("transfer.pt"))
    assert (tmp_path / "results" / "tiny_long" / "pretrain" / "fixed" / "seed=0" / "eval" / "results.json").is_file()
    report = (tmp_path / "docs" / "study_tiny_long.md").read_text()
    assert "It continues study `tiny`" in report
    assert "| 2 | whole | all | 2 | " in report and " | 0.01 | " in report.split("Fine-tuning against its own start")[1]
    # a setting changed (the learning rate) finds no run of the other study's to extend: it says which
    # command to run first, and trains nothing
    changed = variant(tmp_path, "tiny_changed", base=longer, name="tiny_changed",
                      overrides=[*tiny["overrides"], "agent.lr=0.0005"])
    capsys.readouterr()
    assert main(["--config", str(changed), "--runs", str(root / "tiny_changed"), "--results",
                 str(tmp_path / "results" / "tiny_changed"), "--docs", str(tmp_path / "docs")]) == 1
    assert not list((root / "tiny_changed").glob("+experiment=small_baseline*"))
    err = capsys.readouterr().err
    assert "goal/scratch/seed=0: this study extends study tiny's finished run of the same settings" in err
    assert "run `python -m trifinger_mj.study tiny --select 'goal/scratch/seed=0'` first" in err


def test_a_continuing_study_trains_its_new_runs_and_copies_the_rest(tiny_base, tmp_path):
    root, base, _ = tiny_base
    before = files_under(root / "tiny")
    tiny = yaml.safe_load(TINY.read_text())
    # A source of other settings (a shorter pre-training), the condition that fine-tunes from it, and the
    # rest (scratch) as the other study's, at the same budget: copied, nothing trained.
    other = variant(tmp_path, "tiny_src", name="tiny_src", continues="tiny",
                    new_runs=["pretrain/fixed", "goal/whole"],
                    pretrain={"fixed": {**tiny["pretrain"]["fixed"], "total_steps": 100}},
                    report={**tiny["report"], "name": "study_tiny_src"})
    dirs_here = ["--runs", str(root / "tiny_src"), "--results", str(tmp_path / "results" / "tiny_src"),
                 "--docs", str(tmp_path / "docs")]
    assert main(["--config", str(other), *dirs_here]) == 0
    assert files_under(root / "tiny") == before
    plan = build_plan(load_study(other), root / "tiny_src", tmp_path / "results" / "tiny_src", tmp_path / "docs")
    for run, was in zip(plan.runs, base.runs):
        assert run.run_dir.is_relative_to(root / "tiny_src") and eval_state(plan, run) == "done"
        summary = json.loads((run.run_dir / "summary.json").read_text())
        if run.condition == "scratch":  # a copy of the other study's finished run
            assert (run.run_dir / "episodes.csv").read_bytes() == (was.run_dir / "episodes.csv").read_bytes()
        elif run.phase == "pretrain":  # this study's own source, trained here and exported
            assert summary["env_steps"] == 100
            assert (tmp_path / "results" / "tiny_src" / run.export_key / "transfer.pt").is_file()
        else:  # fine-tuned here from it
            assert summary["transfer"]["checkpoint"].startswith(str(run.source.run_dir))
            assert run.run_dir.parent.name != was.run_dir.parent.name  # its source is in its folder's name
    report = (tmp_path / "docs" / "study_tiny_src.md").read_text()
    assert "except `pretrain/fixed`, `goal/whole`, trained here." in report


@pytest.mark.parametrize("changes, message", [
    ({"new_runs": ["goal/whole"]}, "new_runs: needs continues"),
    ({"continues": "tiny", "new_runs": ["goal/policy"]}, "'goal/policy' is not a run of this study; allowed: "
                                                         "pretrain/fixed, goal/scratch, goal/whole"),
    ({"continues": "tiny", "new_runs": ["pretrain/fixed"]}, "goal/whole fine-tunes from the new source "
                                                            "pretrain/fixed, so it cannot be a copy"),
])
def test_bad_new_runs_fail_when_the_study_is_read(tmp_path, changes, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        load_study(variant(tmp_path, "tiny_new", name="tiny_new", **changes))


@pytest.mark.parametrize("value, message", [("no_such_study", "no study 'no_such_study'"),
                                            ("../tiny", "must be another study's name"),
                                            ("tiny", "cannot continue itself")])
def test_a_bad_continues_fails_when_the_study_is_read(tmp_path, value, message):
    with pytest.raises(ValueError, match=message):
        load_study(variant(tmp_path, "tiny", continues=value))
