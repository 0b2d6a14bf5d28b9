"""What `python -m trifinger_mj.train` checks before it trains: a bad config exits with status 2 and one line
naming the value and what is allowed, and leaves no run folder behind.

Hydra makes a job's folder (and writes .hydra/ into it, and an empty train.log where its own job logging is
switched back on) before the task function runs, so the checks run before that, in a Hydra callback
(conf/config.yaml, hydra.callbacks): at the start of a run, and at the start of a sweep for every one of its
jobs. train.main checks again inside the job (a launcher may run
it elsewhere) and removes the job's folder if Hydra has only just made it.
"""

from __future__ import annotations

import copy
import dataclasses
import shutil
import sys
from pathlib import Path
from typing import Any, Mapping, NoReturn

from omegaconf import DictConfig, OmegaConf, open_dict, read_write

from hydra.experimental.callback import Callback

from trifinger_mj.agent import SAC
from trifinger_mj.config import TrainConfig, config_from_dict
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
    if config.transfer.mode != "none":
        env = config.task.make_env(config.curriculum.stages[-1])
        agent_config = dataclasses.replace(config.agent, device="cpu", cuda_graph=False)
        apply_transfer(SAC.for_spaces(env.observation_space, env.action_space, agent_config), config.transfer)
    return config


def config_error(err: Exception, job: str = "") -> NoReturn:
    where = f" (job {job})" if job else ""
    print(f"config error{where}: {err}", file=sys.stderr)
    raise SystemExit(2)


def task_record(config: DictConfig) -> dict[str, Any] | None:
    """A composed config less its `hydra` node, resolved, as plain containers; None if it only resolves inside
    a job (an interpolation of the job's runtime)."""
    task = copy.deepcopy(config)
    with read_write(task), open_dict(task):
        task.pop("hydra", None)
    try:
        return OmegaConf.to_container(task, resolve=True)
    except Exception:  # noqa: BLE001 - whatever fails to resolve here is resolved, and reported, in the job
        return None


class CheckBeforeRun(Callback):
    """Exits with status 2 on a bad config before Hydra makes any folder: on_run_start and on_multirun_start
    come before it (on_job_start comes after)."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        record = task_record(config)
        if record is not None:
            try:
                checked_config(record)
            except (TypeError, ValueError) as err:
                config_error(err)

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        jobs = sweep_jobs(config)
        for overrides, job_config in jobs:
            record = task_record(job_config)
            if record is not None:
                try:
                    checked_config(record)
                except (TypeError, ValueError) as err:  # the job named by what sets it apart from the others
                    config_error(err, " ".join(o for o in overrides if any(o not in other for other, _ in jobs)))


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
        params = OmegaConf.select(config, "hydra.sweeper.params") or {}
        arguments = [f"{k}={v}" for k, v in params.items()] + list(config.hydra.overrides.task)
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
