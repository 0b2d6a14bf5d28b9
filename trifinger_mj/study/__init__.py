"""python -m trifinger_mj.study NAME | --config PATH [--dry-run | --status | --report-only] [--select PATTERN]
    [--runs DIR] [--results DIR] [--docs DIR]

The paper's whole study from one command, defined as data in conf/study/NAME.yaml (the comments of
conf/study/small.yaml say what the file holds; TOP_KEYS below lists its keys): pre-training runs, then the
target-task runs (a fine-tuning run after the pre-training run it starts from), then `python -m
trifinger_mj.evaluate` on every run, then the export of each run's small summaries into results/NAME/ and
the findings report (docs/study.md for the small study, with its figures). Every run
is `python -m trifinger_mj.train -m <overrides>` through the configured Hydra launcher, so it lands in the
folder a single run of the same overrides uses, resumes by itself when it was interrupted, and is skipped
when it has finished (summary.json); an evaluation is skipped when its result file is newer than the run's
final checkpoint. Rerunning the command therefore continues where the last one stopped.

--dry-run lists every run with its command, status and dependency, and the estimated wall time, and writes
nothing; --status prints the progress summary only; --report-only rebuilds the report and figures from
results/ alone (a fresh clone without runs/ can do that).
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import json
import math
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import yaml

from trifinger_mj.lifetime import alive, child_env
from trifinger_mj.paths import data_dir
from trifinger_mj.run_lock import holder

PHASES = ("pretrain", "target", "evaluate", "report")
TARGET_TASKS = ("size", "goal", "mass")  # the paper's tasks 1, 2, 3
PHYSICS_DT = 0.004  # s per physics step (trifinger_mj.env)
CONTROLLED_KEYS = ("seed", "out_dir", "transfer.source", "population")  # set by the study, not by its YAML

TOP_KEYS = {
    "name": "the study's name (results/<name>/)",
    "description": "one line on what the study is",
    "seeds": "list of seeds every condition runs",
    "population": "true: one process per condition trains all seeds (population=K); false: one run per seed",
    "source_seed": "'same' (seed K fine-tunes from pre-training seed K) or a seed (all fine-tune from it)",
    "launcher": "the hydra/launcher option (local, slurm, ...) or null for Hydra's sequential one",
    "launcher_overrides": "extra hydra.launcher.* overrides",
    "launch": "'runs' (one launcher call per run, `jobs` at a time) or 'sweeps' (one -m sweep per group)",
    "jobs": "how many runs (and evaluations) go side by side",
    "overrides": "overrides applied to every run, pre-training included",
    "pretrain": "pre-training runs by name: overrides, total_steps, splits",
    "tasks": "target tasks (size, goal, mass): overrides, total_steps, splits",
    "conditions": "target-task conditions by name: overrides, source, switch_at, tasks",
    "evaluation": "the final evaluation: episodes, seed",
    "results": "the exported curves: bin_episodes, max_rows",
    "report": "the findings report: name, baseline, window, threshold, margins",
    "rate": "what the time estimate assumes before anything was measured",
}
PRETRAIN_KEYS = ("overrides", "total_steps", "splits")
TASK_KEYS = ("overrides", "total_steps", "splits")
CONDITION_KEYS = ("overrides", "source", "switch_at", "tasks")
EVALUATION_KEYS = {"episodes": 100, "seed": 20000}
RESULTS_KEYS = {"bin_episodes": 4, "max_rows": 250}
REPORT_KEYS = {"name": None, "baseline": "scratch", "window": 20, "threshold": None, "threshold_of_baseline": 0.8,
               "threshold_floor": 0.1, "margin": 0.1, "steps_margin": 0.1, "early_fraction": 0.3,
               "metric": "fractional_success"}
RATE_KEYS = {"steps_per_s": 230.0, "eval_steps_per_s": 1500.0, "population_speedup": 1.4, "startup_s": 10.0}


class StudyError(ValueError):
    """A study definition that cannot run; the message names what is wrong and where."""


# ----------------------------------------------------------------------------------------------------------
# The study definition


@dataclass
class PartSpec:
    """A pre-training run, a target task or a condition as the YAML gives it."""

    name: str
    overrides: list[str] = field(default_factory=list)
    total_steps: int | None = None
    splits: list[str] = field(default_factory=list)
    source: str | None = None
    switch_at: list[float] | None = None
    tasks: list[str] | None = None


@dataclass
class Study:
    name: str
    path: Path
    description: str
    seeds: list[int]
    population: bool
    source_seed: str | int
    launcher: str | None
    launcher_overrides: list[str]
    launch: str
    jobs: int
    overrides: list[str]
    pretrain: dict[str, PartSpec]
    tasks: dict[str, PartSpec]
    conditions: dict[str, PartSpec]
    evaluation: dict[str, Any]
    results: dict[str, Any]
    report: dict[str, Any]
    rate: dict[str, float]

    @property
    def report_name(self) -> str:
        return self.report["name"] or ("study" if self.name == "small" else f"study_{self.name}")


def study_path(name: str) -> Path:
    return data_dir("conf") / "study" / f"{name}.yaml"


def _fail(where: str, text: str) -> StudyError:
    return StudyError(f"{where}: {text}")


def _check_keys(value: Any, allowed: Iterable[str], where: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise _fail(where, f"must be a mapping, got {type(value).__name__} {value!r}")
    allowed = list(allowed)
    unknown = [k for k in value if k not in allowed]
    if unknown:
        raise _fail(where, f"unknown key {unknown[0]!r}; allowed: {', '.join(allowed)}")
    return dict(value)


def _string_list(value: Any, where: str) -> list[str]:
    if value is None:
        return []
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise _fail(where, f"must be a list of override strings, got {value!r}")
    return list(value)


def _positive_int(value: Any, where: str, allow_none: bool = True) -> int | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise _fail(where, f"must be a positive integer, got {value!r}")
    return value


def _splits(value: Any, default: list[str], where: str) -> list[str]:
    if value is None:
        return list(default)
    splits = value if isinstance(value, list) else [value]
    bad = [s for s in splits if s not in ("in", "ood")]
    if bad or not splits:
        raise _fail(where, f"must be a list of splits from [in, ood], got {value!r}")
    return list(splits)


def load_study(path: Path) -> Study:
    """The study in `path`, checked: unknown keys, tasks, dependencies and values fail here, naming them."""
    path = Path(path)
    if not path.is_file():
        known = sorted(p.stem for p in (data_dir("conf") / "study").glob("*.yaml"))
        raise StudyError(f"{path}: no such study file (studies in conf/study/: {', '.join(known)})")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise StudyError(f"{path}: not valid YAML: {err}") from None
    where = str(path)
    raw = _check_keys(raw, TOP_KEYS, where)

    seeds = raw.get("seeds", [0, 1, 2])
    if (not isinstance(seeds, list) or not seeds or len(set(seeds)) != len(seeds)
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise _fail(f"{where}: seeds", f"must be a list of distinct integers >= 0, got {seeds!r}")
    population = raw.get("population", False)
    if not isinstance(population, bool):
        raise _fail(f"{where}: population", f"must be true or false, got {population!r}")
    if population and sorted(seeds) != list(range(min(seeds), min(seeds) + len(seeds))):
        raise _fail(f"{where}: seeds", f"a population trains seeds seed..seed+K-1: {seeds} are not consecutive")
    source_seed = raw.get("source_seed", "same")
    if source_seed != "same" and (isinstance(source_seed, bool) or not isinstance(source_seed, int) or source_seed < 0):
        raise _fail(f"{where}: source_seed", f"must be 'same' or a seed >= 0, got {source_seed!r}")
    launch = raw.get("launch", "runs")
    if launch not in ("runs", "sweeps"):
        raise _fail(f"{where}: launch", f"must be 'runs' or 'sweeps', got {launch!r}")
    launcher = raw.get("launcher", "local")
    if launcher is not None and not isinstance(launcher, str):
        raise _fail(f"{where}: launcher", f"must be a hydra/launcher option name or null, got {launcher!r}")

    def part(name: str, spec: Any, keys: tuple[str, ...], kind: str, default_splits: list[str]) -> PartSpec:
        w = f"{where}: {kind} {name!r}"
        spec = _check_keys(spec, keys, w)
        result = PartSpec(name, _string_list(spec.get("overrides"), f"{w}: overrides"),
                          _positive_int(spec.get("total_steps"), f"{w}: total_steps"),
                          _splits(spec.get("splits"), default_splits, f"{w}: splits") if "splits" in keys else [])
        return result

    pretrain = {}
    for name, spec in _check_keys(raw.get("pretrain"), _names(raw.get("pretrain")), f"{where}: pretrain").items():
        pretrain[name] = part(name, spec, PRETRAIN_KEYS, "pre-training run", ["in"])
    tasks = {}
    raw_tasks = raw.get("tasks")
    if not raw_tasks:
        raise _fail(where, "tasks: name at least one target task (size, goal or mass)")
    for name, spec in _check_keys(raw_tasks, _names(raw_tasks), f"{where}: tasks").items():
        if name not in TARGET_TASKS:
            raise _fail(f"{where}: tasks", f"unknown task {name!r}; allowed: {', '.join(TARGET_TASKS)}")
        tasks[name] = part(name, spec, TASK_KEYS, "task", ["in", "ood"])
    conditions = {}
    raw_conditions = raw.get("conditions")
    if not raw_conditions:
        raise _fail(where, "conditions: name at least one target-task condition (e.g. scratch)")
    for name, spec in _check_keys(raw_conditions, _names(raw_conditions), f"{where}: conditions").items():
        w = f"{where}: condition {name!r}"
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", str(name)):
            raise _fail(w, "a condition name may hold letters, digits, '_', '.' and '-' only (it names a folder)")
        spec = _check_keys(spec, CONDITION_KEYS, w)
        cond = PartSpec(name, _string_list(spec.get("overrides"), f"{w}: overrides"))
        cond.source = spec.get("source")
        if cond.source is not None and cond.source not in pretrain:
            raise _fail(w, f"source {cond.source!r} is not a pre-training run of this study "
                           f"(pretrain: {', '.join(pretrain) or 'none'})")
        switch_at = spec.get("switch_at")
        if switch_at is not None:
            if (not isinstance(switch_at, list) or not switch_at
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in switch_at)):
                raise _fail(w, f"switch_at must be a list of positive numbers (fractions of the task's budget "
                               f"below 1, or env steps), got {switch_at!r}")
            cond.switch_at = list(switch_at)
        only = spec.get("tasks")
        if only is not None:
            if not isinstance(only, list) or not only:
                raise _fail(w, f"tasks must be a list of task names, got {only!r}")
            missing = [t for t in only if t not in tasks]
            if missing:
                raise _fail(w, f"tasks: {missing[0]!r} is not a task of this study ({', '.join(tasks)})")
            cond.tasks = list(only)
        conditions[name] = cond
    if source_seed != "same" and any(c.source for c in conditions.values()) and not isinstance(source_seed, int):
        raise _fail(f"{where}: source_seed", "must be 'same' or a seed")

    def settings(key: str, defaults: Mapping[str, Any]) -> dict[str, Any]:
        given = _check_keys(raw.get(key), defaults, f"{where}: {key}")
        return {**defaults, **given}

    evaluation = settings("evaluation", EVALUATION_KEYS)
    _positive_int(evaluation["episodes"], f"{where}: evaluation: episodes", allow_none=False)
    results = settings("results", RESULTS_KEYS)
    for key in RESULTS_KEYS:
        _positive_int(results[key], f"{where}: results: {key}", allow_none=False)
    report = settings("report", REPORT_KEYS)
    if report["baseline"] not in conditions:
        raise _fail(f"{where}: report: baseline", f"{report['baseline']!r} is not a condition of this study")
    rate = settings("rate", RATE_KEYS)
    for key, value in rate.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
            raise _fail(f"{where}: rate: {key}", f"must be a positive number, got {value!r}")
    jobs = _positive_int(raw.get("jobs", 2), f"{where}: jobs", allow_none=False)
    study = Study(
        name=str(raw.get("name") or path.stem), path=path, description=str(raw.get("description") or ""),
        seeds=list(seeds), population=population, source_seed=source_seed, launcher=launcher,
        launcher_overrides=_string_list(raw.get("launcher_overrides"), f"{where}: launcher_overrides"),
        launch=launch, jobs=jobs, overrides=_string_list(raw.get("overrides"), f"{where}: overrides"),
        pretrain=pretrain, tasks=tasks, conditions=conditions, evaluation=evaluation, results=results,
        report=report, rate={k: float(v) for k, v in rate.items()})
    if isinstance(source_seed, int) and pretrain and source_seed not in seeds:
        raise _fail(f"{where}: source_seed", f"seed {source_seed} is not one of the study's seeds {seeds}")
    return study


def _names(mapping: Any) -> list[str]:
    return list(mapping) if isinstance(mapping, Mapping) else []


# ----------------------------------------------------------------------------------------------------------
# Overrides


def _parser():
    from hydra.core.override_parser.overrides_parser import OverridesParser

    return OverridesParser.create()


def normalize(overrides: Iterable[str], where: str) -> dict[str, str]:
    """Overrides as {key: 'key=value'} in the form a Hydra sweep hands its jobs (so that a run launched alone
    and the same run in a sweep get one folder name); a later override of a key replaces an earlier one."""
    from hydra.errors import HydraException

    parser, result = _parser(), {}
    for text in overrides:
        try:
            override = parser.parse_override(text)
        except HydraException as err:
            raise _fail(where, f"cannot parse override {text!r}: {str(err).splitlines()[0]}") from None
        key = override.key_or_group + (f"@{override.package}" if override.package else "")
        if override.is_sweep_override():
            raise _fail(where, f"{text!r} is a sweep; list each value as its own condition instead")
        if key in CONTROLLED_KEYS or key.startswith("hydra"):
            raise _fail(where, f"{text!r}: the study sets {key} itself" if key in CONTROLLED_KEYS else
                        f"{text!r}: put launcher settings in launcher_overrides")
        if override.is_delete():
            result[key] = override.input_line
        else:
            result[key] = f"{override.get_key_element()}={override.get_value_element_as_str()}"
    return result


def _quote(value: str) -> str:
    """A value as a Hydra quoted string where it needs one (run folders hold '=' and ',', which the override
    grammar reads as syntax)."""
    if re.fullmatch(r"[A-Za-z0-9_./-]+", value):
        return value
    if '"' in value or "\\" in value:
        raise StudyError(f"{value!r}: a path with a double quote or backslash cannot be passed to Hydra")
    return f'"{value}"'


# ----------------------------------------------------------------------------------------------------------
# The plan: every run, its folder, its command


@dataclass
class RunSpec:
    key: str  # pretrain/fixed/seed=0, goal/whole/seed=1
    phase: str  # pretrain | target
    group: str  # pretrain, or the task
    condition: str
    seed: int
    overrides: dict[str, str]  # normalized, without seed and out_dir
    run_dir: Path = Path()
    source: "RunSpec | None" = None
    total_steps: int = 0
    steps_per_episode: int = 1
    train_eval_steps: int = 0  # env steps of the evaluations during training
    splits: list[str] = field(default_factory=list)
    switches: list[int] = field(default_factory=list)
    strategy: str = "scratch"

    @property
    def export_key(self) -> str:
        return f"{self.group}/{self.condition}/seed={self.seed}"


@dataclass
class Plan:
    study: Study
    runs_dir: Path
    results_dir: Path
    docs_dir: Path
    runs: list[RunSpec]
    hydra: dict[str, Any]  # what the study needs from the composed hydra config
    cache: dict[str, Any] | None = None  # the composed plan, for --status's cache (written by a study run)

    def phase(self, name: str) -> list[RunSpec]:
        return [r for r in self.runs if r.phase == name]

    @property
    def concurrent_sweeps(self) -> bool:
        """Sweeps go side by side where a cluster queues their jobs (not joblib's or Hydra's local launchers,
        which would put more jobs on the cores than `jobs`)."""
        return bool(self.study.launcher) and not self.hydra["joblib"] and "local" not in str(self.study.launcher)

    @property
    def report_path(self) -> Path:
        return self.docs_dir / f"{self.study.report_name}.md"

    def eval_steps(self, run: RunSpec) -> int:
        return self.study.evaluation["episodes"] * len(run.splits) * run.steps_per_episode

    # Commands ---------------------------------------------------------------------------------------------
    def launcher_args(self, n_jobs: int) -> list[str]:
        args = []
        if self.study.launcher:
            args.append(f"hydra/launcher={self.study.launcher}")
            if self.hydra["joblib"]:
                args.append(f"hydra.launcher.n_jobs={n_jobs}")
        args += self.study.launcher_overrides
        # Jobs of a sweep land where a single run of the same overrides does: <out_dir>/<condition>/seed=K.
        args += [f"hydra.sweep.dir={_quote(str(self.runs_dir))}", f"hydra.sweep.subdir={_quote(self.hydra['subdir'])}"]
        return args

    def pooled(self, run: RunSpec) -> bool:
        """Whether the run trains in its condition's population (population: true); each member resolves its
        own config, so a fine-tuning member with source_seed: same starts from its own seed's source."""
        return self.study.population

    def run_overrides(self, run: RunSpec) -> list[str]:
        """A run's overrides; in a population its condition's (the members' seeds follow the first)."""
        if self.pooled(run):
            members = [f"population={len(self.study.seeds)}", f"seed={min(self.study.seeds)}"]
        else:
            members = [f"seed={run.seed}"]
        return [*run.overrides.values(), *members, f"out_dir={_quote(str(self.runs_dir))}"]

    def train_command(self, run: RunSpec) -> list[str]:
        """The single-run command for `run` (what --dry-run shows; the launcher runs the same overrides)."""
        return [sys.executable, "-m", "trifinger_mj.train", *self.run_overrides(run)]

    def launch_command(self, runs: list[RunSpec], n_jobs: int) -> list[str]:
        """One `-m` call for `runs`: their overrides, with a key swept where they differ (a product of values
        that is exactly these runs: see sweeps())."""
        keys: dict[str, list[str]] = {}
        for unit in launch_units(self, runs):  # with population: true, a condition's seeds are one job
            for key, text in _unit_overrides(self, unit).items():
                values = keys.setdefault(key, [])
                value = text.split("=", 1)[1] if "=" in text else None
                if value not in values:
                    values.append(value)
        overrides = [k if v == [None] else f"{k}={','.join(v)}" for k, v in keys.items()]
        return [sys.executable, "-m", "trifinger_mj.train", "-m", *self.launcher_args(n_jobs), *overrides]

    def evaluate_command(self, run: RunSpec) -> list[str]:
        ev = self.study.evaluation
        return [sys.executable, "-m", "trifinger_mj.evaluate", str(run.run_dir), "--splits", ",".join(run.splits),
                "--episodes", str(ev["episodes"]), "--seed", str(ev["seed"])]


def strategy_of(condition: PartSpec, study: Study) -> str:
    if condition.source:
        return "fine-tuning"
    if condition.switch_at:
        return f"{len(condition.switch_at) + 1}-stage curriculum"
    return "baseline" if condition.name == study.report["baseline"] else "other"


def build_plan(study: Study, runs_dir: Path, results_dir: Path, docs_dir: Path, compose: bool = True,
               use_cache: bool = False) -> Plan:
    """Every run of the study with its overrides, folder, budget and dependency. Composes each condition's
    config (Hydra's compose API: nothing is written) to check it and to learn its folder name, budget and
    episode length; a config that does not compose or does not pass the run's checks fails here, naming it."""
    runs_dir, results_dir, docs_dir = (Path(p).expanduser().absolute() for p in (runs_dir, results_dir, docs_dir))
    runs: list[RunSpec] = []
    base = normalize(study.overrides, f"{study.path}: overrides")
    pretrain_seeds = study.seeds if study.source_seed == "same" else [study.source_seed]
    for name, spec in study.pretrain.items():
        where = f"{study.path}: pre-training run {name!r}"
        overrides = {**base, **normalize(spec.overrides, where)}
        if spec.total_steps:
            overrides["total_steps"] = f"total_steps={spec.total_steps}"
        for seed in pretrain_seeds:
            runs.append(RunSpec(f"pretrain/{name}/seed={seed}", "pretrain", "pretrain", name, seed, dict(overrides),
                                splits=list(spec.splits), strategy="pre-training"))
    for task, tspec in study.tasks.items():
        task_overrides = normalize([f"task={task}", *tspec.overrides], f"{study.path}: task {task!r}")
        for name, cond in study.conditions.items():
            if cond.tasks is not None and task not in cond.tasks:
                continue
            where = f"{study.path}: condition {name!r} on task {task!r}"
            overrides = {**base, **task_overrides, **normalize(cond.overrides, where)}
            if tspec.total_steps:
                overrides["total_steps"] = f"total_steps={tspec.total_steps}"
            for seed in study.seeds:
                runs.append(RunSpec(f"{task}/{name}/seed={seed}", "target", task, name, seed, dict(overrides),
                                    splits=list(tspec.splits), strategy=strategy_of(cond, study)))
    plan = Plan(study, runs_dir, results_dir, docs_dir, runs, {"joblib": False, "subdir": ""})
    if compose:
        _compose_plan(plan, use_cache)
    return plan


PLAN_CACHE = ".study_plan.json"  # in the runs folder: what composing the study's configs found


def plan_fingerprint(plan: Plan) -> str:
    """What the composed plan depends on: the study file, every config under conf/, the folders, Hydra's version."""
    import hashlib

    import hydra

    digest = hashlib.sha1()
    for part in (plan.study.path.read_text(), str(plan.runs_dir), hydra.__version__):
        digest.update(part.encode() + b"\0")
    conf = data_dir("conf")
    for path in sorted(conf.rglob("*.yaml")):
        digest.update(str(path.relative_to(conf)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def _compose_plan(plan: Plan, use_cache: bool = False) -> None:
    """Fill in each run's folder, budget, episode length and dependency from its composed config. With
    use_cache (--status, --dry-run) a cache the last study run wrote is used if nothing it depends on changed;
    a study run always composes (and so checks every config) and writes the cache."""
    study = plan.study
    by_key = {r.key: r for r in plan.runs}
    for run in plan.runs:  # dependencies: seed K's source is its pre-training run's seed K, or the fixed seed
        if run.phase == "target" and study.conditions[run.condition].source:
            seed = run.seed if study.source_seed == "same" else study.source_seed
            run.source = by_key[f"pretrain/{study.conditions[run.condition].source}/seed={seed}"]
    cache_path = plan.runs_dir / PLAN_CACHE
    fingerprint = plan_fingerprint(plan)
    cached = None
    if use_cache:
        try:
            cached = json.loads(cache_path.read_text())
        except (OSError, ValueError):
            cached = None
        if not cached or cached.get("fingerprint") != fingerprint:
            cached = None
    if cached is None:
        hydra_info, infos = _compose_infos(plan)
    else:
        hydra_info, infos = cached["hydra"], cached["conditions"]
    plan.hydra.update(hydra_info)
    from trifinger_mj.train import run_dirname

    for run in plan.runs:
        info = infos[f"{run.group}/{run.condition}"]
        run.overrides = dict(info["overrides"])
        source_value = None
        if run.source is not None:
            source_value = str(run.source.run_dir.parent / f"seed={run.source.seed}")
        run.run_dir = plan.runs_dir / run_dirname(info["dirname"], source_value) / f"seed={run.seed}"
        run.total_steps = info["total_steps"]
        run.steps_per_episode = info["steps_per_episode"]
        evals = run.total_steps // info["eval_every"] if info["eval_every"] else 0
        run.train_eval_steps = (evals + 1) * info["eval_episodes"] * run.steps_per_episode
        run.switches = list(info["switches"])
    seen: dict[Path, str] = {}
    for run in plan.runs:
        if run.run_dir in seen:
            raise StudyError(f"{study.path}: {run.key} and {seen[run.run_dir]} have the same overrides and would "
                             f"share the folder {run.run_dir}; make the conditions differ")
        seen[run.run_dir] = run.key
    if cached is None:
        plan.cache = {"fingerprint": fingerprint, "hydra": hydra_info, "conditions": infos}


def _compose_infos(plan: Plan) -> tuple[dict, dict[str, dict]]:
    """Compose each condition's config once (Hydra's compose API: nothing is written): its normalized
    overrides (switch points in env steps, the transfer source's folder), folder name and budget."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf import OmegaConf

    from trifinger_mj.config import config_from_dict
    from trifinger_mj.train import run_dirname

    study = plan.study

    def composed(overrides: list[str], where: str) -> dict:
        try:
            cfg = compose("config", overrides=overrides, return_hydra_config=True)
        except (HydraException, ValueError) as err:
            raise _fail(where, f"{str(err).splitlines()[0]} (overrides: {' '.join(overrides)})") from None
        record = OmegaConf.to_container(cfg, resolve=False)
        hydra_cfg = record.pop("hydra")
        try:
            record = OmegaConf.to_container(OmegaConf.create(record), resolve=True)
        except Exception as err:  # noqa: BLE001 - an interpolation that does not resolve
            raise _fail(where, f"does not resolve: {err}") from None
        return {"hydra": hydra_cfg, "record": record}

    infos: dict[str, dict] = {}
    hydra_info: dict[str, Any] = {}
    folders: dict[str, Path] = {}  # pre-training condition -> its folder (the parent of its seed folders)
    with initialize_config_dir(config_dir=str(data_dir("conf")), version_base="1.3", job_name="train"):
        first = plan.runs[0]
        launcher = [f"hydra/launcher={study.launcher}"] if study.launcher else []
        parts = composed([*launcher, *first.overrides.values(), f"seed={first.seed}"],
                         f"{study.path}: launcher {study.launcher!r} (local needs pip install -e \".[sweep]\", "
                         f"slurm \".[slurm]\")")
        hydra_cfg = parts["hydra"]
        hydra_info["joblib"] = "joblib" in str(hydra_cfg.get("launcher", {}).get("_target_", ""))
        run_dir = str(hydra_cfg["run"]["dir"])
        if not run_dir.startswith("${out_dir}/"):
            raise StudyError(f"hydra.run.dir is {run_dir!r}; the study needs it to start with ${{out_dir}}/ "
                             "(conf/config.yaml)")
        hydra_info["subdir"] = run_dir[len("${out_dir}/"):]
        if study.population and "population" not in parts["record"]:
            raise StudyError(f"{study.path}: population: true needs the population setting of trifinger_mj.train, "
                             "which conf/config.yaml does not have; set population: false (a run per seed)")
        for run in plan.runs:
            signature = f"{run.group}/{run.condition}"
            if signature in infos:
                continue
            where = f"{study.path}: {run.key}"
            overrides = dict(run.overrides)
            if run.phase == "target":
                cond = study.conditions[run.condition]
                if cond.switch_at:
                    # Fractions of the budget become env steps: compose once to learn the budget.
                    total = composed(list(overrides.values()) + [f"seed={run.seed}"], where)["record"]["total_steps"]
                    steps = [int(round(v * total)) if v < 1 else int(v) for v in cond.switch_at]
                    overrides["curriculum.switch_at"] = f"curriculum.switch_at=[{','.join(map(str, steps))}]"
                if run.source is not None:
                    seed = "${seed}" if study.source_seed == "same" else str(study.source_seed)
                    source = f"{folders[run.source.condition]}/seed={seed}"
                    overrides["transfer.source"] = f"transfer.source={_quote(source)}"
            parts = composed(list(overrides.values()) + [f"seed={run.seed}"], where)
            try:
                config = config_from_dict(parts["record"])
            except (TypeError, ValueError) as err:
                raise _fail(where, f"{err} (overrides: {' '.join(overrides.values())})") from None
            if run.source is not None and config.transfer.mode == "none":
                raise _fail(where, f"has source {run.source.condition!r} but transfer is 'none': add "
                                   "transfer=whole or transfer=policy (or a fine-tuning preset)")
            if run.source is None and config.transfer.mode != "none":
                raise _fail(where, f"transfer={config.transfer.mode} needs a source: name a pre-training run "
                                   "with `source:`")
            dirname = str(parts["hydra"]["job"]["override_dirname"])
            if run.phase == "pretrain":
                folders[run.condition] = plan.runs_dir / run_dirname(dirname, None)
            env = config.task.env
            infos[signature] = {
                "overrides": overrides, "dirname": dirname, "total_steps": config.total_steps,
                "steps_per_episode": max(1, int(round(env.get("episode_seconds", 10.0) / (
                    env.get("skip_frame", 10) * PHYSICS_DT)))),
                "eval_every": config.eval.every, "eval_episodes": config.eval.episodes,
                "switches": list(config.curriculum.switch_points(config.total_steps))
                if len(config.curriculum.stages) > 1 and not config.curriculum.adaptive else [],
            }
    return hydra_info, infos


def select(plan: Plan, pattern: str | None) -> list[RunSpec]:
    """The runs whose key (pretrain/fixed/seed=0, goal/whole/seed=1) matches `pattern` (fnmatch; comma-separated
    patterns allowed), with the pre-training runs they depend on."""
    if not pattern:
        return list(plan.runs)
    patterns = [p.strip() for p in pattern.split(",") if p.strip()]
    chosen = {r.key for r in plan.runs if any(fnmatch.fnmatchcase(r.key, p) for p in patterns)}
    if not chosen:
        raise StudyError(f"--select {pattern!r} matches no run; run keys look like "
                         f"{plan.runs[0].key} or {plan.runs[-1].key}")
    chosen |= {r.source.key for r in plan.runs if r.key in chosen and r.source is not None}
    return [r for r in plan.runs if r.key in chosen]


# ----------------------------------------------------------------------------------------------------------
# What is on disk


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


def _latest_mtime(paths: Iterable[Path]) -> float:
    return max((p.stat().st_mtime for p in paths if p.exists()), default=0.0)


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


def run_state(run: RunSpec, running: set[str]) -> str:
    """done, running (a process holds its lock, or this study's job trains it), interrupted (resumes from its
    checkpoint), or left (not started)."""
    if run_done(run):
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
        return "waiting"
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


# ----------------------------------------------------------------------------------------------------------
# Time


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
                        member_rate *= len(plan.study.seeds) / rate["population_speedup"]
                    train_rates.append(member_rate)
            except (OSError, ValueError):
                pass
    timings = _read_timings(plan.runs_dir)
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
        todo = [r for r in runs if r.phase == phase and not (remaining and run_done(r))]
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
    todo = [r for r in runs if r.phase in ("pretrain", "target") and not (remaining and run_done(r))]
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


# ----------------------------------------------------------------------------------------------------------
# Launch units and sweeps


def launch_units(plan: Plan, runs: list[RunSpec]) -> list[list[RunSpec]]:
    """What one job trains: a run, or with population: true all seeds of a condition (one process)."""
    units: dict[tuple, list[RunSpec]] = {}
    for run in runs:
        key = (run.group, run.condition) if plan.pooled(run) else (run.key,)
        units.setdefault(key, []).append(run)
    return list(units.values())


def _unit_overrides(plan: Plan, unit: list[RunSpec]) -> dict[str, str]:
    return {text.split("=", 1)[0]: text for text in plan.run_overrides(unit[0])}


def sweeps(plan: Plan, runs: list[RunSpec]) -> list[list[RunSpec]]:
    """The runs grouped into `-m` sweeps, each the product of its swept keys' values and exactly its runs:
    groups that differ in one key's values only are merged, until none do."""
    groups = []  # (keys -> tuple of values, runs)
    for unit in launch_units(plan, runs):
        overrides = _unit_overrides(plan, unit)
        groups.append(({k: (v,) for k, v in overrides.items()}, list(unit)))
    merged = True
    while merged:
        merged = False
        for i in range(len(groups)):
            for j in range(i + 1, len(groups)):
                a, b = groups[i][0], groups[j][0]
                if a.keys() != b.keys():
                    continue
                differ = [k for k in a if set(a[k]) != set(b[k])]
                if len(differ) == 1:
                    k = differ[0]
                    a = {**a, k: a[k] + tuple(v for v in b[k] if v not in a[k])}
                    groups[i] = (a, groups[i][1] + groups[j][1])
                    del groups[j]
                    merged = True
                    break
            if merged:
                break
    order = {r.key: n for n, r in enumerate(plan.runs)}
    return [sorted(g[1], key=lambda r: order[r.key]) for g in groups]


# ----------------------------------------------------------------------------------------------------------
# Progress summary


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
        states = [run_state(r, running) for r in group]
        left_steps = sum(max(0, r.total_steps - last_step(r)) for r, s in zip(group, states) if s != "done")
        seconds = phase_seconds(plan, phase, group, rates, remaining=True)
        interrupted = states.count("interrupted")
        note = f" ({interrupted} interrupted: they resume)" if interrupted else ""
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
            state = run_state(run, running)
            if state != "done" and run.source is not None and not run_done(run.source):
                state = f"blocked until {run.source.key} finishes"
            elif state == "interrupted":
                step = resume_step(run)
                state = ("interrupted before its first checkpoint: starts over" if step == 0 else
                         f"interrupted at step {step:,}: resumes" if step else
                         "interrupted; its checkpoints/latest.pt cannot be read (its rerun says what to do)")
            lines.append(f"  {run.key:<32} {run.total_steps:>9,} steps  {state}")
            lines.append(f"      {run.run_dir}")
            if plan.pooled(run) and run.seed != min(plan.study.seeds):
                lines.append(f"      (trains in the population of seed {min(plan.study.seeds)}'s command)")
            else:
                lines.append(f"      {shlex.join(plan.train_command(run))}")
        if study.launch == "sweeps":
            todo = [r for r in group if not run_done(r)]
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


# ----------------------------------------------------------------------------------------------------------
# Running


class Runner:
    """Starts commands, `lanes` at a time, each in its own process group with its output in a log file; on
    SIGINT/SIGTERM sends SIGTERM to each of them (a training run checkpoints and exits) and stops. The
    commands stop when the study dies, kill -9 included (trifinger_mj/lifetime.py), and so do their workers."""

    def __init__(self, plan: Plan, lock_path: Path) -> None:
        self.plan = plan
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
                                                          start_new_session=True, env=child_env())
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
        if run.phase not in phases or run_done(run):
            continue
        if run.source is not None and not run_done(run.source) and run.source not in todo:
            problems.append(f"{run.key}: not started, its source {run.source.key} has not finished")
            continue
        todo.append(run)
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


def _read_timings(runs_dir: Path) -> dict:
    try:
        return json.loads((runs_dir / "study_timings.json").read_text())
    except (OSError, ValueError):
        return {}


def _evaluation_job(plan: Plan, name: str, run: RunSpec) -> tuple[str, list[str], Path]:
    return name, plan.evaluate_command(run), plan.runs_dir / "logs" / "evaluate" / f"{_safe(run.key)}.log"


def _after_evaluation(plan: Plan, run: RunSpec, seconds: float) -> None:
    """Record an evaluation's time (for the estimates) and export the run, now that it is complete."""
    if eval_state(plan, run) != "done" or trained_steps(run) > run.total_steps:
        return
    timings = _read_timings(plan.runs_dir)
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


# ----------------------------------------------------------------------------------------------------------
# Export: what outlives the run folders


CURVE_FIELDS = ("env_step", "episodes", "stage", "fractional_success", "mean_fractional_success", "success",
                "return", "length", "wall_time")


def binned_curve(rows: list[dict[str, str]], bin_episodes: int, max_rows: int) -> list[dict[str, Any]]:
    """The per-episode log in bins of `bin_episodes` consecutive episodes of one curriculum stage (more per bin
    if the run would have over `max_rows` bins): per bin, its last episode's env step and wall time, its number
    of episodes and stage, and the mean of each measure."""
    size = max(bin_episodes, math.ceil(len(rows) / max_rows)) if rows else bin_episodes
    bins, current = [], []

    def close() -> None:
        if current:
            n = len(current)
            out = {"env_step": int(current[-1]["env_step"]), "episodes": n, "stage": int(current[-1]["stage"]),
                   "wall_time": round(float(current[-1]["wall_time"]), 1)}
            for key in ("fractional_success", "mean_fractional_success", "success", "return", "length"):
                out[key] = float(f"{sum(float(r[key]) for r in current) / n:.5g}")
            bins.append(out)
            current.clear()

    for row in rows:
        if current and (len(current) >= size or row["stage"] != current[-1]["stage"]):
            close()
        current.append(row)
    close()
    return bins


def _write_if_changed(path: Path, data: bytes) -> bool:
    if path.exists() and path.read_bytes() == data:
        return False
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)
    return True


TRANSFER_CHECKPOINT = "transfer.pt"  # a pre-training run's networks, exported: transfer.source for anyone


def export_run(plan: Plan, run: RunSpec) -> bool:
    """Copy a finished run's small summaries to results/<study>/<group>/<condition>/seed=K/; True if anything
    changed. The binned curve is what `analyze` and the report read in place of episodes.csv. A pre-training
    run also exports its final networks (transfer.pt, without optimizer state), so that a fine-tuning
    condition can be rerun from the study's own source agents on a fresh clone."""
    from trifinger_mj.agent.checkpoint import read_extra, save_parts

    out = plan.results_dir / run.export_key
    src = run.run_dir
    final = src / "checkpoints" / "final.pt"
    transfer = out / TRANSFER_CHECKPOINT
    summary = _portable((src / "summary.json").read_bytes())
    evaluated = eval_state(plan, run) == "done"  # results of an earlier final agent are not this run's
    eval_json = src / "eval" / "results.json"
    exported_eval = out / "eval" / "results.json"
    same_summary = (out / "summary.json").exists() and (out / "summary.json").read_bytes() == summary
    changed = False
    if run.phase == "pretrain" and not (transfer.exists() and same_summary):
        save_parts(final, transfer)
        changed = True
    if not evaluated and (out / "eval").exists():
        shutil.rmtree(out / "eval")
        changed = True
    unchanged = (same_summary and (out / "config.yaml").exists() and (out / "curve.csv").exists()
                 and (not evaluated or (exported_eval.exists()
                                        and exported_eval.read_bytes() == _portable(eval_json.read_bytes()))))
    if unchanged:
        return changed
    with open(src / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    bins = binned_curve(rows, plan.study.results["bin_episodes"], plan.study.results["max_rows"])
    text = [",".join(CURVE_FIELDS)] + [",".join(str(b[k]) for k in CURVE_FIELDS) for b in bins]
    changed |= _write_if_changed(out / "curve.csv", ("\n".join(text) + "\n").encode())
    changed |= _write_if_changed(out / "summary.json", summary)
    for name in ("evaluations.csv",):
        if (src / name).exists():
            changed |= _write_if_changed(out / name, _portable((src / name).read_bytes()))
    for name in ("results.json", "results.csv"):
        if evaluated and (src / "eval" / name).exists():
            changed |= _write_if_changed(out / "eval" / name, _portable((src / "eval" / name).read_bytes()))
    extra = read_extra(final)
    record = extra.get("record") or extra.get("config") if isinstance(extra, dict) else None
    overrides = (src / ".hydra" / "overrides.yaml")
    config = {"run": {"key": run.key, "command": "python " + shlex.join(plan.train_command(run)[1:]),
                      "overrides": yaml.safe_load(overrides.read_text()) if overrides.exists() else None},
              "config": record}
    changed |= _write_if_changed(out / "config.yaml", _portable(yaml.safe_dump(config, sort_keys=False).encode()))
    return changed


def _portable(data: bytes) -> bytes:
    """Exported text with this machine's working directory cut from its paths: results/ is read on other
    machines, where `runs/...` means the same run and `/home/someone/...` nothing."""
    return data.replace(f"{Path.cwd().resolve()}{os.sep}".encode(), b"")


def run_export(plan: Plan, runs: list[RunSpec]) -> list[str]:
    """Export every finished run; returns problems (runs trained past the study's budget, which the report
    would leave out: their folders hold another experiment)."""
    done = [r for r in runs if run_done(r)]
    longer = [r for r in done if trained_steps(r) > r.total_steps]
    changed = sum(export_run(plan, r) for r in done if r not in longer)
    print(f"export: {len(done) - len(longer)} finished runs in {plan.results_dir} ({changed} updated)")
    return [f"{r.key}: trained to {trained_steps(r):,} env steps, past the study's {r.total_steps:,}; not exported "
            f"(move {r.run_dir} away to train it again at the study's budget)" for r in longer]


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


# ----------------------------------------------------------------------------------------------------------
# The command


def _acquire(lock: Path) -> None:
    lock.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        try:
            pid = int(lock.read_text().strip() or 0)
        except (OSError, ValueError):
            pid = 0
        if alive(pid) and pid != os.getpid():
            raise StudyError(f"another study process (pid {pid}) is working on {lock.parent}; wait for it, or "
                             "use --status") from None
        lock.unlink(missing_ok=True)
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)


def run_study(plan: Plan, runs: list[RunSpec]) -> int:
    from trifinger_mj.study import report

    lock = plan.runs_dir / ".study.lock"
    _acquire(lock)
    if plan.cache is not None:
        (plan.runs_dir / PLAN_CACHE).write_text(json.dumps(plan.cache))
    runner = Runner(plan, lock)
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
            path = report.build_report(plan.study, plan.results_dir, plan.docs_dir)
            print(f"report: {path}")
        print(summary_text(plan, runs), flush=True)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        (plan.runs_dir / ".study_state.json").unlink(missing_ok=True)
        lock.unlink(missing_ok=True)
    if runner.stopping:
        print("stopped: the runs in progress wrote checkpoints; rerun the same command to continue", file=sys.stderr)
        return 130
    if problems:
        print(f"{len(problems)} problem(s):\n" + "\n".join(f"- {p}" for p in problems), file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.study", description=__doc__.split("\n\n")[1])
    parser.add_argument("name", nargs="?", help="a study in conf/study/ (small, paper, ...)")
    parser.add_argument("--config", type=Path, help="a study YAML file instead of a name")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--dry-run", action="store_true", help="list every run, its command and status; run nothing")
    mode.add_argument("--status", action="store_true", help="print the progress summary only")
    mode.add_argument("--report-only", action="store_true", help="rebuild the report and figures from the results")
    parser.add_argument("--select", help="only runs whose key matches (fnmatch, comma-separated), e.g. 'goal/*' or "
                        "'*/whole/*'; their pre-training runs come along")
    parser.add_argument("--runs", type=Path, help="where the runs go (default runs/study/<name>)")
    parser.add_argument("--results", type=Path, help="where the exported results go (default results/<name>)")
    parser.add_argument("--docs", type=Path, default=Path("docs"), help="where the report goes (default docs)")
    args = parser.parse_args(argv)
    if (args.name is None) == (args.config is None):
        parser.error("name a study (e.g. small) or give --config PATH, not both")
    try:
        study = load_study(args.config or study_path(args.name))
        runs_dir = args.runs or Path("runs") / "study" / study.name
        results_dir = args.results or Path("results") / study.name
        if args.report_only:
            from trifinger_mj.study import report

            path = report.build_report(study, results_dir, args.docs)
            print(f"report: {path} (from {results_dir})")
            return 0
        plan = build_plan(study, runs_dir, results_dir, args.docs, use_cache=args.dry_run or args.status)
        runs = select(plan, args.select)
        if args.dry_run:
            print(dry_run_text(plan, runs))
            return 0
        if args.status:
            print(summary_text(plan, runs))
            return 0
        return run_study(plan, runs)
    except StudyError as err:
        print(f"study: {err}", file=sys.stderr)
        return 2

