"""The plan: every run of a study with its overrides, folder, budget, dependency and commands, learnt by composing
each condition's config (and cached for --status and --dry-run); which runs go in one job and one launcher call."""

from __future__ import annotations

import fnmatch
import json
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, TypeVar

from trifinger_mj.paths import data_dir
from trifinger_mj.study.definition import Study, StudyError, fail, strategy_of

T = TypeVar("T")


PHYSICS_DT = 0.004  # s per physics step (trifinger_mj.env)
CONTROLLED_KEYS = ("seed", "out_dir", "transfer.source", "population")  # set by the study, not by its YAML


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
            raise fail(where, f"cannot parse override {text!r}: {str(err).splitlines()[0]}") from None
        key = override.key_or_group + (f"@{override.package}" if override.package else "")
        if override.is_sweep_override():
            raise fail(where, f"{text!r} is a sweep; list each value as its own condition instead")
        if key in CONTROLLED_KEYS or key.startswith("hydra"):
            raise fail(where, f"{text!r}: the study sets {key} itself" if key in CONTROLLED_KEYS else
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
    config: dict[str, Any] = field(default_factory=dict)  # the composed config (config_to_dict), seed aside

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
    exports: dict[str, str | None] = field(default_factory=dict)  # state.export_problem's answers, by run key

    def phase(self, name: str) -> list[RunSpec]:
        return [r for r in self.runs if r.phase == name]

    @property
    def concurrent_sweeps(self) -> bool:
        """Sweeps go side by side where a cluster queues their jobs (not joblib's or Hydra's local launchers,
        which would put more jobs on the cores than `jobs`)."""
        return bool(self.study.launcher) and not self.hydra["joblib"] and "local" not in str(self.study.launcher)

    @property
    def base_runs_dir(self) -> Path | None:
        """Where the runs of the study this one continues are (beside this study's runs folder), or None."""
        return self.runs_dir.parent / self.study.continues if self.study.continues else None

    def folder_of(self, group: str, condition: str) -> Path:
        """Where the runs of `group` / `condition` are: a continuing study fine-tunes from the sources of the
        study it continues, so its pre-training runs are that study's (unless `new_runs` names them)."""
        inherited = group == "pretrain" and self.study.inherits(group, condition)
        return self.base_runs_dir if inherited and self.base_runs_dir else self.runs_dir

    def base_run_dir(self, run: RunSpec) -> Path | None:
        """The folder of `run` in the continued study: the same settings give the same folder name there."""
        base = self.base_runs_dir
        return None if base is None else base / run.run_dir.parent.name / run.run_dir.name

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

    def population_seeds(self, run: RunSpec) -> list[int]:
        """The seeds that train in one population with `run`: the consecutive block of its condition's seeds
        (the study's, more_seeds' after them) that holds run.seed."""
        seeds = (self.study.pretrain_seeds(run.condition) if run.phase == "pretrain"
                 else self.study.seeds_of(run.group, run.condition))
        return next(block for block in consecutive_blocks(seeds, lambda s: s) if run.seed in block)

    def run_overrides(self, run: RunSpec, seeds: list[int] | None = None) -> list[str]:
        """A run's overrides; in a population its condition's, for `seeds` (consecutive; default: the block
        population_seeds gives): the members' seeds follow the first."""
        if self.pooled(run):
            seeds = self.population_seeds(run) if seeds is None else seeds
            members = [f"population={len(seeds)}", f"seed={min(seeds)}"]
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


def build_plan(study: Study, runs_dir: Path, results_dir: Path, docs_dir: Path, compose: bool = True,
               use_cache: bool = False) -> Plan:
    """Every run of the study with its overrides, folder, budget and dependency. Composes each condition's
    config (Hydra's compose API: nothing is written) to check it and to learn its folder name, budget and
    episode length; a config that does not compose or does not pass the run's checks fails here, naming it."""
    runs_dir, results_dir, docs_dir = (Path(p).expanduser().absolute() for p in (runs_dir, results_dir, docs_dir))
    runs: list[RunSpec] = []
    base = normalize(study.overrides, f"{study.path}: overrides")
    for name, spec in study.pretrain.items():
        where = f"{study.path}: pre-training run {name!r}"
        overrides = {**base, **normalize(spec.overrides, where)}
        if spec.total_steps:
            overrides["total_steps"] = f"total_steps={spec.total_steps}"
        for seed in study.pretrain_seeds(name):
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
            for seed in study.seeds_of(task, name):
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
        run.run_dir = plan.folder_of(run.group, run.condition) / run_dirname(info["dirname"], source_value) \
            / f"seed={run.seed}"
        run.total_steps = info["total_steps"]
        run.steps_per_episode = info["steps_per_episode"]
        evals = run.total_steps // info["eval_every"] if info["eval_every"] else 0
        run.train_eval_steps = (evals + 1) * info["eval_episodes"] * run.steps_per_episode
        run.switches = list(info["switches"])
        run.config = info["config"]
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

    from trifinger_mj.config import config_from_dict, config_to_dict
    from trifinger_mj.train import run_dirname

    study = plan.study

    def composed(overrides: list[str], where: str) -> dict:
        try:
            cfg = compose("config", overrides=overrides, return_hydra_config=True)
        except (HydraException, ValueError) as err:
            raise fail(where, f"{str(err).splitlines()[0]} (overrides: {' '.join(overrides)})") from None
        record = OmegaConf.to_container(cfg, resolve=False)
        hydra_cfg = record.pop("hydra")
        try:
            record = OmegaConf.to_container(OmegaConf.create(record), resolve=True)
        except Exception as err:  # noqa: BLE001 - an interpolation that does not resolve
            raise fail(where, f"does not resolve: {err}") from None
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
                raise fail(where, f"{err} (overrides: {' '.join(overrides.values())})") from None
            if run.source is not None and config.transfer.mode == "none":
                raise fail(where, f"has source {run.source.condition!r} but transfer is 'none': add "
                                   "transfer=whole or transfer=policy (or a fine-tuning preset)")
            if run.source is None and config.transfer.mode != "none":
                raise fail(where, f"transfer={config.transfer.mode} needs a source: name a pre-training run "
                                   "with `source:`")
            dirname = str(parts["hydra"]["job"]["override_dirname"])
            if run.phase == "pretrain":
                folders[run.condition] = plan.folder_of("pretrain", run.condition) / run_dirname(dirname, None)
            env = config.task.env
            infos[signature] = {
                "overrides": overrides, "dirname": dirname, "total_steps": config.total_steps,
                "steps_per_episode": max(1, int(round(env.get("episode_seconds", 10.0) / (
                    env.get("skip_frame", 10) * PHYSICS_DT)))),
                "eval_every": config.eval.every, "eval_episodes": config.eval.episodes,
                "switches": list(config.curriculum.switch_points(config.total_steps))
                if len(config.curriculum.stages) > 1 and not config.curriculum.adaptive else [],
                "config": config_to_dict(config),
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
# Launch units and sweeps


def launch_units(plan: Plan, runs: list[RunSpec]) -> list[list[RunSpec]]:
    """What one job trains: a run, or with population: true a condition's seeds among `runs` (one process;
    a population's seeds are consecutive, so seeds 0, 1 and 3 to train are two jobs: 0-1 and 3)."""
    units: dict[tuple, list[RunSpec]] = {}
    for run in runs:
        key = (run.group, run.condition) if plan.pooled(run) else (run.key,)
        units.setdefault(key, []).append(run)
    return [block for unit in units.values() for block in consecutive_blocks(unit, lambda r: r.seed)]


def consecutive_blocks(items: list[T], seed_of: Callable[[T], int]) -> list[list[T]]:
    """`items` sorted by seed and split where the seeds stop being consecutive: seeds 0, 1, 3 -> [0, 1], [3]."""
    blocks: list[list[T]] = []
    for item in sorted(items, key=seed_of):
        if blocks and seed_of(item) == seed_of(blocks[-1][-1]) + 1:
            blocks[-1].append(item)
        else:
            blocks.append([item])
    return blocks


def _unit_overrides(plan: Plan, unit: list[RunSpec]) -> dict[str, str]:
    return {text.split("=", 1)[0]: text for text in plan.run_overrides(unit[0], [r.seed for r in unit])}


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
