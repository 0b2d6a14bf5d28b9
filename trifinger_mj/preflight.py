"""What `python -m trifinger_mj.train` checks before it trains, so that a launch it refuses leaves every folder
as it found it: a bad config exits with status 2 and one line naming the value and what is allowed; a run
folder another process trains in exits with status 1 (it is still running); a checkpoint the run would
resume from or be checked against that cannot be read, or that holds a run with other settings, exits with
status 2 naming the file and what to do. With population=K every member's config and folder is checked.

Hydra makes a job's folder (and writes .hydra/ into it, and an empty train.log where its own job logging is
switched back on) before the task function runs, so the checks run before that, in a Hydra callback
(conf/config.yaml, hydra.callbacks): at the start of a run, and at the start of a sweep for every one of its
jobs (one refused job refuses the sweep). train.main checks again inside the job (a launcher may run it
elsewhere, and a folder may have been taken since) and removes the job's folder if Hydra has only just made
it.
"""

from __future__ import annotations

import copy
import dataclasses
import shutil
import sys
from pathlib import Path
from typing import Any, Mapping, NoReturn

from omegaconf import DictConfig, OmegaConf, open_dict, read_write

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback

from trifinger_mj.agent import SAC, resolve_device
from trifinger_mj.agent.checkpoint import read_extra
from trifinger_mj.config import TrainConfig, changed_settings, config_from_dict, config_to_dict
from trifinger_mj.paths import FolderError, check_creatable
from trifinger_mj.run_lock import RunFolderBusy, check_free
from trifinger_mj.run_files import UnreadableCheckpoint, check_logs, is_finished, read_replay, read_summary
from trifinger_mj.training import RunSettingsError
from trifinger_mj.transfer import apply_transfer

# What Hydra writes into a job's folder before the task function runs.
HYDRA_FILES = {".hydra": {"config.yaml", "hydra.yaml", "overrides.yaml"}, "train.log": None}
BASIC_SWEEPER = "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"


def checked_config(record: Mapping[str, Any]) -> TrainConfig:
    """The typed config of a composed run config (plain containers), with its stages' distributions checked
    against the task's intervention space and its transfer source loaded once into an agent of this run's
    shape (on the CPU). Raises ValueError or TypeError naming what is wrong."""
    config = config_from_dict(record)
    population = record.get("population", 1)
    if type(population) is not int or population < 1:
        raise ValueError(f"population={population!r} is invalid: it must be a positive integer "
                         "(K seeds seed..seed+K-1 trained in one process)")
    config.task.check_distributions(config.curriculum.stages)
    try:
        resolve_device(config.agent.device)
    except (RuntimeError, ValueError) as err:
        raise ValueError(f"agent.{str(err).replace('use device=', 'use agent.device=')}") from None
    if config.transfer.mode != "none":
        env = config.task.make_env(config.curriculum.stages[-1])
        agent_config = dataclasses.replace(config.agent, device="cpu", cuda_graph=False)
        apply_transfer(SAC.for_spaces(env.observation_space, env.action_space, agent_config), config.transfer)
    return config


def member_record(cfg: DictConfig, seed: int | None = None) -> dict[str, Any]:
    """A composed config less its `hydra` node, resolved, as plain containers; with `seed`, a population
    member's (whose `${seed}` in a setting is then its own seed)."""
    task = copy.deepcopy(cfg)
    with read_write(task), open_dict(task):
        task.pop("hydra", None)
        if seed is not None:
            task.seed = seed
    return OmegaConf.to_container(task, resolve=True)


def member_configs(cfg: DictConfig) -> tuple[list[TrainConfig], list[dict[str, Any]]]:
    """The checked config and resolved record of each run a launch trains: the run itself, or with
    population=K the seeds seed..seed+K-1, each resolved with its own seed (e.g. transfer.source=.../seed=${seed}).
    Raises ValueError or TypeError naming the value and, in a population, the member."""
    record = member_record(cfg)
    config = checked_config(record)
    records, configs = [record], [config]
    for k in range(1, record.get("population", 1)):
        records.append(member_record(cfg, config.seed + k))
        try:
            configs.append(checked_config(records[-1]))
        except (TypeError, ValueError) as err:
            raise type(err)(f"population member seed={config.seed + k}: {err}") from None
    for record, config in zip(records, configs):  # the record names the critic the run builds
        record["agent"]["critic_layer_norm"] = config.agent.critic_layer_norm  # (transfer.fresh_critic_layer_norm)
    return configs, records


def member_dirs(run_dir: Path, configs: list[TrainConfig]) -> list[Path]:
    """Each member's folder: the run's own, or in a population seed=K beside it for each member's seed (the
    folder a single run of that seed uses)."""
    if len(configs) == 1:
        return [run_dir]
    return [run_dir.parent / f"seed={config.seed}" for config in configs]


def check_run_folders(configs: list[TrainConfig], run_dirs: list[Path]) -> None:
    """What training would refuse in these folders, checked before anything is written: raises RunFolderBusy
    if another process trains in one, UnreadableCheckpoint if a file the run may read (final.pt, summary.json,
    latest.pt, and replay.pt where it resumes) is damaged, RunSettingsError if a folder holds a run with other
    settings."""
    for run_dir in run_dirs:
        check_free(run_dir)
    for config, run_dir in zip(configs, run_dirs):
        checkpoints = run_dir / "checkpoints"
        final, latest, replay = checkpoints / "final.pt", checkpoints / "latest.pt", checkpoints / "replay.pt"
        summary = run_dir / "summary.json"
        own = config_to_dict(config)
        finished = False
        if final.exists():
            changed = changed_settings(_saved_config(final), own)
            if changed:
                raise RunSettingsError(f"{run_dir} holds a finished run with other settings ({', '.join(changed)}); "
                                       "train into another out_dir")
            finished = summary.exists() and is_finished(read_summary(summary), config)
        if latest.exists() and not finished:  # what the run resumes from (a finished one's too, when extended)
            changed = changed_settings(_saved_config(latest), own)
            if changed:
                raise RunSettingsError(f"{run_dir} holds a run with other settings ({', '.join(changed)}); resume it "
                                       "with its own settings or train into another out_dir")
            if config.save_replay and replay.exists():
                read_replay(replay, mmap=True)
            check_logs(run_dir)


def _saved_config(path: Path) -> dict[str, Any]:
    """The settings training stored with a checkpoint; UnreadableCheckpoint if it is damaged."""
    try:
        extra = read_extra(path)
    except ValueError as err:
        reason = str(err).splitlines()[0].split(". ")[0]  # torch's unpickling errors run to a page
        raise UnreadableCheckpoint(f"{reason}; {_instead(path)}") from None
    if not isinstance(extra, dict) or not isinstance(extra.get("config"), dict):
        raise UnreadableCheckpoint(f"{path} holds no run settings (it was not written by training); {_instead(path)}")
    return extra["config"]


def _instead(path: Path) -> str:
    """What a user can do about a damaged checkpoint."""
    if path.name == "final.pt":
        return (f"delete it and {path.parents[1] / 'summary.json'}: the run then finishes again from "
                "checkpoints/latest.pt")
    best = path.parent / "best.pt"
    try:
        step = read_extra(best)["loop"]["env_steps"]
    except (OSError, ValueError, KeyError, TypeError):  # no best.pt, or damaged too
        return "delete it to start the run over, or train into another out_dir"
    return f"copy {best} (env step {step:,}) over it to resume from there, or delete it to start the run over"


def config_error(err: Exception, job: str = "") -> NoReturn:
    where = f" (job {job})" if job else ""
    print(f"config error{where}: {err}", file=sys.stderr)
    raise SystemExit(2)


def refuse(err: Exception, job: str = "") -> NoReturn:
    """A refused launch in one line: exit 1 for a folder in use (it is still running: try again later), 2 for
    what the user must change (a config error, a damaged checkpoint, a folder that holds another run)."""
    if not isinstance(err, (RunFolderBusy, UnreadableCheckpoint, FolderError)):
        config_error(err, job)
    where = f" (job {job})" if job else ""
    print(f"cannot train{where}: {err}", file=sys.stderr)
    raise SystemExit(1 if isinstance(err, RunFolderBusy) else 2)


def task_record(config: DictConfig) -> dict[str, Any] | None:
    """A composed config less its `hydra` node, resolved, as plain containers; None if it only resolves inside
    a job (an interpolation of the job's runtime)."""
    try:
        return member_record(config)
    except Exception:  # noqa: BLE001 - whatever fails to resolve here is resolved, and reported, in the job
        return None


def job_dir(config: DictConfig, *keys: str) -> Path | None:
    """The folder Hydra will make for a job: the paths at `keys` joined (hydra.run.dir, or hydra.sweep.dir
    and hydra.sweep.subdir), resolved as Hydra resolves them; None where they do not resolve here."""
    hydra_config = HydraConfig.instance()
    saved = hydra_config.cfg
    try:
        hydra_config.set_config(copy.deepcopy(config))  # what ${hydra:...} reads
        return Path(*(str(OmegaConf.select(config, key)) for key in keys)).absolute()
    except Exception:  # noqa: BLE001 - the job resolves it, and checks its folders, itself
        return None
    finally:
        hydra_config.cfg = saved


class CheckBeforeRun(Callback):
    """Exits before Hydra makes any folder, on a bad config or a launch that training would refuse:
    on_run_start and on_multirun_start come before it (on_job_start comes after)."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        check_launch(config, job_dir(config, "hydra.run.dir"), folder_key="hydra.run.dir")

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        jobs = sweep_jobs(config)
        for overrides, job_config in jobs:
            # the job named by what sets it apart from the others
            job = " ".join(o for o in overrides if any(o not in other for other, _ in jobs))
            check_launch(job_config, job_dir(job_config, "hydra.sweep.dir", "hydra.sweep.subdir"), job,
                         folder_key="hydra.sweep.dir")


def check_launch(config: DictConfig, run_dir: Path | None, job: str = "", folder_key: str = "hydra.run.dir") -> None:
    """Exit (refuse) if the job's config is bad, its folder cannot be made, or its folders would refuse it;
    nothing if its config only resolves inside the job. `folder_key` names the run folder's setting."""
    if task_record(config) is None:
        return
    try:
        configs, _ = member_configs(config)
        if run_dir is not None:
            check_job_dir(run_dir, OmegaConf.select(config, "out_dir"), folder_key)
            check_run_folders(configs, member_dirs(run_dir, configs))
    except (TypeError, ValueError, RunFolderBusy, FolderError) as err:
        refuse(err, job)


def check_job_dir(run_dir: Path, out_dir: str | None, folder_key: str) -> None:
    """FolderError if the job's folder cannot be made, naming out_dir where the folder lies under it."""
    top = Path(str(out_dir)).absolute() if out_dir else None
    if top is not None and (run_dir == top or top in run_dir.parents):
        check_creatable(top, "out_dir")
    check_creatable(run_dir, folder_key)


def sweep_jobs(config: DictConfig) -> list[tuple[list[str], DictConfig]]:
    """Each job of a sweep as (its overrides, its composed config), as Hydra's basic sweeper will launch them;
    an empty list for another sweeper or whatever this cannot expand (the jobs then check themselves)."""
    try:
        from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
        from hydra.core.global_hydra import GlobalHydra
        from hydra.core.override_parser.overrides_parser import OverridesParser

        if OmegaConf.select(config, "hydra.sweeper._target_") != BASIC_SWEEPER:
            return []
        loader = GlobalHydra.instance().config_loader()
        # Unresolved: an override such as transfer.source=".../seed=${seed}" must reach each job as typed,
        # not with the launch's own seed already filled in.
        params = OmegaConf.select(config, "hydra.sweeper.params")
        params = {} if params is None else OmegaConf.to_container(params, resolve=False)
        arguments = [f"{k}={v}" for k, v in params.items()] + OmegaConf.to_container(config.hydra.overrides.task,
                                                                                     resolve=False)
        overrides = OverridesParser.create(config_loader=loader).parse_overrides(arguments)
        batches = BasicSweeper.split_arguments(overrides, None)[0]
        return [(list(batch), loader.load_sweep_config(config, list(batch))) for batch in batches]
    except Exception:  # noqa: BLE001 - a composition error is Hydra's to report, when it launches the job
        return []


def remove_new_job_dir(run_dir: Path, out_dir: Path | None) -> None:
    """Remove `run_dir` if it holds only what Hydra writes at a job's start (a folder that held a run has
    more and is left alone), then its parents up to `out_dir` while they are empty."""
    run_dir = Path(run_dir).resolve()
    if not run_dir.is_dir():
        return
    for entry in run_dir.iterdir():
        files = HYDRA_FILES.get(entry.name, False)
        if files is False or (files is not None and not (entry.is_dir() and {p.name for p in entry.iterdir()} <= files)):
            return
    shutil.rmtree(run_dir)
    top = Path(out_dir).resolve() if out_dir is not None else None
    for parent in run_dir.parents:
        if top is None or parent == top or top not in parent.parents:
            break
        try:
            parent.rmdir()  # only if empty: another seed's or condition's folder stays
        except OSError:
            break
