"""The study as its YAML file gives it (conf/study/NAME.yaml; TOP_KEYS lists the keys): the schema, its checks
(load_study fails on an unknown key, task, dependency or value, naming it), and each condition's strategy."""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from trifinger_mj.paths import data_dir
from trifinger_mj.yaml_files import YamlFileError, load_yaml


TARGET_TASKS = ("size", "goal", "mass")  # the paper's tasks 1, 2, 3

TOP_KEYS = {
    "name": "the study's name (results/<name>/)",
    "description": "one line on what the study is",
    "seeds": "list of seeds every condition runs",
    "more_seeds": "seeds added to some runs after a first look: seeds, runs (task/condition), alpha, registered",
    "continues": "another study whose finished runs this one copies and extends to its budgets (its sources too)",
    "new_runs": "with continues: the runs trained here, not copied (pretrain/NAME or TASK/CONDITION)",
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
# The claims' endpoints (trifinger_mj/study/claims.py), fixed in the study file before any run.
REPORT_KEYS = {"name": None, "baseline": "scratch", "window": 20, "late_from": 0.7, "ttt_of_baseline": 0.8,
               "early_fraction": 0.3, "drop_span": 5000, "relative_margin": 0.2, "metric": "fractional_success",
               "registered": None,  # when the endpoints were fixed, and what was seen before (the report says it)
               "compare_with": None,  # another study whose exports each condition is set beside (Welch's t)
               "own_start_alpha": 0.05}  # the level of "fine-tuning against its own start" (more_seeds' for all)
REPORT_FRACTIONS = ("late_from", "ttt_of_baseline", "early_fraction", "relative_margin")  # each in (0, 1]
MORE_SEEDS_KEYS = ("seeds", "runs", "alpha", "registered")
RATE_KEYS = {"steps_per_s": 230.0, "eval_steps_per_s": 1500.0, "population_speedup": 1.4, "startup_s": 10.0}


class StudyError(ValueError):
    """A study definition that cannot run; the message names what is wrong and where."""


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
class MoreSeeds:
    """Seeds added to some runs after the study's seeds were seen (a second look at a question they left open):
    which runs, and the significance level the pooled test uses (stricter than 5 %, e.g. Pocock's 0.0294 for
    two looks, so that looking twice keeps the error of one test at 5 %)."""

    seeds: list[int]
    runs: list[str]  # task/condition
    alpha: float
    registered: str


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
    more_seeds: MoreSeeds | None = None
    continues: str | None = None  # a study whose finished runs of the same folder this one extends
    new_runs: list[str] = field(default_factory=list)  # with continues: pretrain/NAME, TASK/CONDITION trained here
    registration: str = ""  # the hash of what the study file registers (registration_of); each run records it

    def target_runs(self) -> list[str]:
        """The target-task runs as TASK/CONDITION, each condition on the tasks it runs."""
        return [f"{task}/{name}" for name, cond in self.conditions.items() for task in (cond.tasks or self.tasks)]

    def inherits(self, group: str, condition: str) -> bool:
        """Whether the runs of `group` (pretrain or a task) / `condition` start from the continued study's."""
        return self.continues is not None and f"{group}/{condition}" not in self.new_runs

    def seeds_of(self, task: str, condition: str) -> list[int]:
        """The seeds a target-task condition runs: the study's, and more_seeds' where it names the run."""
        extra = self.more_seeds.seeds if self.more_seeds and f"{task}/{condition}" in self.more_seeds.runs else []
        return [*self.seeds, *extra]

    def pretrain_seeds(self, name: str) -> list[int]:
        """The seeds pre-training run `name` trains: those of the fine-tuning runs that start from it
        (source_seed: same), or the one fixed source seed."""
        if self.source_seed != "same":
            return [self.source_seed]
        extra = self.more_seeds.seeds if self.more_seeds and any(
            self.conditions[run.split("/")[1]].source == name for run in self.more_seeds.runs) else []
        return [*self.seeds, *extra]

    @property
    def report_name(self) -> str:
        return self.report["name"] or ("study" if self.name == "small" else f"study_{self.name}")


def study_path(name: str) -> Path:
    return data_dir("conf") / "study" / f"{name}.yaml"


def fail(where: str, text: str) -> StudyError:
    return StudyError(f"{where}: {text}")


def _check_keys(value: Any, allowed: Iterable[str], where: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise fail(where, f"must be a mapping, got {type(value).__name__} {value!r}")
    allowed = list(allowed)
    unknown = [k for k in value if k not in allowed]
    if unknown:
        raise fail(where, f"unknown key {unknown[0]!r}; allowed: {', '.join(allowed)}")
    return dict(value)


def _string_list(value: Any, where: str) -> list[str]:
    if value is None:
        return []
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise fail(where, f"must be a list of override strings, got {value!r}")
    return list(value)


def _seed_list(value: Any, where: str) -> list[int]:
    if (not isinstance(value, list) or not value or len(set(value)) != len(value)
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value)):
        raise fail(where, f"must be a list of distinct integers >= 0, got {value!r}")
    return list(value)


def _positive_int(value: Any, where: str, allow_none: bool = True) -> int | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise fail(where, f"must be a positive integer, got {value!r}")
    return value


def _splits(value: Any, default: list[str], where: str) -> list[str]:
    if value is None:
        return list(default)
    splits = value if isinstance(value, list) else [value]
    bad = [s for s in splits if s not in ("in", "ood")]
    if bad or not splits:
        raise fail(where, f"must be a list of splits from [in, ood], got {value!r}")
    return list(splits)


# What a study file says about how its runs are launched, not what they are or how they are judged: changing
# these leaves its registration as it was.
OPERATIONAL_KEYS = ("description", "launcher", "launcher_overrides", "launch", "jobs", "rate")


def registration_of(raw: Mapping[str, Any]) -> str:
    """A short hash of a study file's registered content: everything that decides its runs and its verdicts
    (seeds, conditions, budgets, the report's endpoints, margins and rules), not how its runs are launched
    (OPERATIONAL_KEYS) and not its comments or layout. Each run records the hash it was trained under."""
    registered = {key: value for key, value in raw.items() if key not in OPERATIONAL_KEYS}
    text = json.dumps(registered, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def load_study(path: Path) -> Study:
    """The study in `path`, checked: unknown keys, tasks, dependencies and values fail here, naming them."""
    path = Path(path)
    if not path.is_file():
        known = sorted(p.stem for p in (data_dir("conf") / "study").glob("*.yaml"))
        raise StudyError(f"{path}: no such study file (studies in conf/study/: {', '.join(known)})")
    try:
        raw = load_yaml(path)
    except YamlFileError as err:
        raise StudyError(str(err)) from None
    where = str(path)
    raw = _check_keys(raw, TOP_KEYS, where)

    seeds = _seed_list(raw.get("seeds", [0, 1, 2]), f"{where}: seeds")
    population = raw.get("population", False)
    if not isinstance(population, bool):
        raise fail(f"{where}: population", f"must be true or false, got {population!r}")
    if population and sorted(seeds) != list(range(min(seeds), min(seeds) + len(seeds))):
        raise fail(f"{where}: seeds", f"a population trains seeds seed..seed+K-1: {seeds} are not consecutive")
    source_seed = raw.get("source_seed", "same")
    if source_seed != "same" and (isinstance(source_seed, bool) or not isinstance(source_seed, int) or source_seed < 0):
        raise fail(f"{where}: source_seed", f"must be 'same' or a seed >= 0, got {source_seed!r}")
    launch = raw.get("launch", "runs")
    if launch not in ("runs", "sweeps"):
        raise fail(f"{where}: launch", f"must be 'runs' or 'sweeps', got {launch!r}")
    launcher = raw.get("launcher", "local")
    if launcher is not None and not isinstance(launcher, str):
        raise fail(f"{where}: launcher", f"must be a hydra/launcher option name or null, got {launcher!r}")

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
        raise fail(where, "tasks: name at least one target task (size, goal or mass)")
    for name, spec in _check_keys(raw_tasks, _names(raw_tasks), f"{where}: tasks").items():
        if name not in TARGET_TASKS:
            raise fail(f"{where}: tasks", f"unknown task {name!r}; allowed: {', '.join(TARGET_TASKS)}")
        tasks[name] = part(name, spec, TASK_KEYS, "task", ["in", "ood"])
    conditions = {}
    raw_conditions = raw.get("conditions")
    if not raw_conditions:
        raise fail(where, "conditions: name at least one target-task condition (e.g. scratch)")
    for name, spec in _check_keys(raw_conditions, _names(raw_conditions), f"{where}: conditions").items():
        w = f"{where}: condition {name!r}"
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", str(name)):
            raise fail(w, "a condition name may hold letters, digits, '_', '.' and '-' only (it names a folder)")
        spec = _check_keys(spec, CONDITION_KEYS, w)
        cond = PartSpec(name, _string_list(spec.get("overrides"), f"{w}: overrides"))
        cond.source = spec.get("source")
        if cond.source is not None and cond.source not in pretrain:
            raise fail(w, f"source {cond.source!r} is not a pre-training run of this study "
                           f"(pretrain: {', '.join(pretrain) or 'none'})")
        switch_at = spec.get("switch_at")
        if switch_at is not None:
            if (not isinstance(switch_at, list) or not switch_at
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in switch_at)):
                raise fail(w, f"switch_at must be a list of positive numbers (fractions of the task's budget "
                               f"below 1, or env steps), got {switch_at!r}")
            cond.switch_at = list(switch_at)
        only = spec.get("tasks")
        if only is not None:
            if not isinstance(only, list) or not only:
                raise fail(w, f"tasks must be a list of task names, got {only!r}")
            missing = [t for t in only if t not in tasks]
            if missing:
                raise fail(w, f"tasks: {missing[0]!r} is not a task of this study ({', '.join(tasks)})")
            cond.tasks = list(only)
        conditions[name] = cond
    if source_seed != "same" and any(c.source for c in conditions.values()) and not isinstance(source_seed, int):
        raise fail(f"{where}: source_seed", "must be 'same' or a seed")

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
        raise fail(f"{where}: report: baseline", f"{report['baseline']!r} is not a condition of this study")
    if report["registered"] is not None and not isinstance(report["registered"], str):
        raise fail(f"{where}: report: registered", f"must be a sentence or null, got {report['registered']!r}")
    if report["compare_with"] is not None:
        _other_study(report["compare_with"], f"{where}: report: compare_with")
    _level(report["own_start_alpha"], f"{where}: report: own_start_alpha")
    for key in REPORT_FRACTIONS:
        value = report[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= 1:
            raise fail(f"{where}: report: {key}", f"must be a number in (0, 1], got {value!r}")
    for key in ("window", "drop_span"):
        _positive_int(report[key], f"{where}: report: {key}", allow_none=False)
    for task, tspec in tasks.items():  # the late window must find every condition on its target task
        for cond in conditions.values():
            if cond.tasks is not None and task not in cond.tasks:
                continue
            last = max(cond.switch_at or [0])
            fraction = last if last < 1 or not tspec.total_steps else last / tspec.total_steps
            if fraction >= report["late_from"]:
                raise fail(f"{where}: report: late_from", f"{report['late_from']:g} of the budget is not after "
                                                          f"condition {cond.name!r}'s switch at {last:g} on task "
                                                          f"{task!r}: the late window must follow every switch")
    rate = settings("rate", RATE_KEYS)
    for key, value in rate.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
            raise fail(f"{where}: rate: {key}", f"must be a positive number, got {value!r}")
    jobs = _positive_int(raw.get("jobs", 2), f"{where}: jobs", allow_none=False)
    study = Study(
        name=str(raw.get("name") or path.stem), path=path, description=str(raw.get("description") or ""),
        seeds=list(seeds), population=population, source_seed=source_seed, launcher=launcher,
        launcher_overrides=_string_list(raw.get("launcher_overrides"), f"{where}: launcher_overrides"),
        launch=launch, jobs=jobs, overrides=_string_list(raw.get("overrides"), f"{where}: overrides"),
        pretrain=pretrain, tasks=tasks, conditions=conditions, evaluation=evaluation, results=results,
        report=report, rate={k: float(v) for k, v in rate.items()}, registration=registration_of(raw))
    if isinstance(source_seed, int) and pretrain and source_seed not in seeds:
        raise fail(f"{where}: source_seed", f"seed {source_seed} is not one of the study's seeds {seeds}")
    if raw.get("more_seeds") is not None:
        study.more_seeds = _more_seeds(raw["more_seeds"], study, f"{where}: more_seeds")
    if raw.get("continues") is not None:
        study.continues = _other_study(raw["continues"], f"{where}: continues")
        if study.continues == study.name:
            raise fail(f"{where}: continues", f"a study cannot continue itself ({study.name!r})")
    if raw.get("new_runs") is not None:
        study.new_runs = _new_runs(raw["new_runs"], study, f"{where}: new_runs")
    return study


def _new_runs(value: Any, study: Study, where: str) -> list[str]:
    """The runs a continuing study trains itself, checked: each names one of its pre-training runs or a
    condition on a task it runs, and a condition whose source is new is new on every task it runs."""
    if study.continues is None:
        raise fail(where, "needs continues: the runs of a study that continues none are all its own")
    runs = _string_list(value, where)
    known = [f"pretrain/{name}" for name in study.pretrain] + study.target_runs()
    for entry in runs:
        if entry not in known:
            raise fail(where, f"{entry!r} is not a run of this study; allowed: {', '.join(known)}")
    for run in study.target_runs():
        source = study.conditions[run.partition("/")[2]].source
        if source is not None and f"pretrain/{source}" in runs and run not in runs:
            raise fail(where, f"{run} fine-tunes from the new source pretrain/{source}, so it cannot be a copy "
                              f"of study {study.continues}'s: add it")
    return runs


def _other_study(value: Any, where: str) -> str:
    """The name of another study in conf/study/, checked."""
    if not isinstance(value, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", value):
        raise fail(where, f"must be another study's name, got {value!r}")
    if not study_path(value).is_file():
        raise fail(where, f"no study {value!r}: {study_path(value)} does not exist")
    return value


def _level(value: Any, where: str) -> float:
    """A significance level: a number in (0, 0.05]."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= 0.05:
        raise fail(where, f"must be a significance level in (0, 0.05], got {value!r}")
    return float(value)


def _more_seeds(raw: Any, study: Study, where: str) -> MoreSeeds:
    spec = _check_keys(raw, MORE_SEEDS_KEYS, where)
    seeds = _seed_list(spec.get("seeds"), f"{where}: seeds")
    shared = sorted(set(seeds) & set(study.seeds))
    if shared:
        raise fail(f"{where}: seeds", f"seeds {shared} are already the study's seeds {study.seeds}")
    runs = spec.get("runs")
    if not isinstance(runs, list) or not runs or not all(isinstance(r, str) for r in runs):
        raise fail(f"{where}: runs", f"must be a list of task/condition names (e.g. size/whole), got {runs!r}")
    for run in runs:
        if run not in study.target_runs():
            raise fail(f"{where}: runs", f"{run!r} is not a task/condition this study runs (tasks: "
                       f"{', '.join(study.tasks)}; conditions: {', '.join(study.conditions)})")
    alpha = _level(spec.get("alpha", 0.05), f"{where}: alpha")
    registered = spec.get("registered")
    if not isinstance(registered, str) or not registered.strip():
        raise fail(f"{where}: registered", "say when the seeds were added and what had been seen before "
                   f"(a sentence), got {registered!r}")
    return MoreSeeds(list(seeds), list(runs), float(alpha), registered.strip())


def _names(mapping: Any) -> list[str]:
    return list(mapping) if isinstance(mapping, Mapping) else []


def strategy_of(condition: PartSpec, study: Study) -> str:
    if condition.source:
        return "fine-tuning"
    if condition.switch_at:
        return f"{len(condition.switch_at) + 1}-stage curriculum"
    return "baseline" if condition.name == study.report["baseline"] else "other"
