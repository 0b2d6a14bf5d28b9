"""python -m trifinger_mj.train [task=size] [curriculum=two_stage] [transfer=whole transfer.source=DIR] ...

The Hydra entry point: composes conf/, turns it into plain typed configs once, and hands them to
trifinger_mj.training.train. Nothing below this file (and trifinger_mj/preflight.py, which checks the config
and the run folders before Hydra makes a run folder, so that a refused launch changes nothing) sees Hydra or
OmegaConf. A sweep's jobs stop when the sweep's process dies (trifinger_mj/lifetime.py). `--help` shows
conf/hydra/help/train.yaml.
"""

from __future__ import annotations

import hashlib
import re
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from trifinger_mj.config import TrainConfig
from trifinger_mj.lifetime import job, mark_launcher, stop_with_launcher
from trifinger_mj.paths import data_dir
from trifinger_mj.preflight import check_run_folders, member_configs, member_dirs, refuse, remove_new_job_dir
from trifinger_mj.run_lock import RunFolderBusy
from trifinger_mj.population_training import train_population
from trifinger_mj.run_files import UnreadableCheckpoint, last_good_checkpoint
from trifinger_mj.training import RunSettingsError, TrainingError, train


MAX_DIRNAME = 200


def run_dirname(overrides: str, transfer_source: str | None = None) -> str:
    """A run's folder name: its overrides ("defaults" if none), plus a tag of the transfer source, so that
    fine-tuning from different sources lands in different folders (the path itself, with its '/' and
    '=', stays out of folder names)."""
    name = overrides.replace("/", "_") or "defaults"
    if transfer_source:
        # One spelling per source (relative or absolute, trailing '/'), and a source's seed folders share
        # one tag, so that `transfer.source=.../seed=${seed}` keeps a sweep's seeds in one condition.
        path = Path(str(transfer_source)).expanduser().resolve()
        unseeded = [p for p in path.parts if not p.startswith("seed=")]
        run = next((p for p in reversed(unseeded) if p != "checkpoints" and not p.endswith(".pt")), "source")
        readable = re.sub(r"[^A-Za-z0-9_.-]+", "_", run).strip("_")[:32]
        name += f",from={readable}-{_digest('/'.join(unseeded), 6)}"
    if len(name) > MAX_DIRNAME:  # a file system allows 255 bytes per folder name
        name = f"{name[: MAX_DIRNAME - 9]}-{_digest(name, 8)}"
    return name


def _digest(text: str, length: int) -> str:
    return hashlib.sha1(text.encode()).hexdigest()[:length]


OmegaConf.register_new_resolver("dirname", run_dirname, replace=True)


@hydra.main(version_base="1.3", config_path=str(data_dir("conf")), config_name="config")
def main(cfg: DictConfig) -> None:
    stop_with_launcher()  # in a sweep's worker process: stop when the sweep (or the study above it) dies
    with job():
        train_job(cfg, Path(HydraConfig.get().runtime.output_dir))


def train_job(cfg: DictConfig, run_dir: Path) -> None:
    """Train the run (or with population=K its K members) whose folder Hydra has made at `run_dir`."""
    try:
        # Checked before Hydra made run_dir already (preflight.CheckBeforeRun); again here, where the job runs.
        # Population members are the runs seed=S..S+K-1 beside this one, each in the folder a single run would use.
        configs, records = member_configs(cfg)
        dirs = member_dirs(run_dir, configs)
        check_run_folders(configs, dirs)
    except (TypeError, ValueError, RunFolderBusy) as err:
        remove_new_job_dir(run_dir, cfg.get("out_dir"))
        refuse(err)
    config = configs[0]
    try:
        if len(configs) == 1:
            train(config, run_dir, records[0])
            print_next_steps(config, dirs)
            return
        summaries = train_population(configs, dirs, records)
    except TrainingError as err:
        print(f"training stopped: {err}; {last_good_checkpoint(run_dir)}", file=sys.stderr)
        raise SystemExit(1) from None
    except (RunFolderBusy, RunSettingsError, UnreadableCheckpoint) as err:  # changed since the check
        refuse(err)
    failed = [str(d) for d, summary in zip(dirs, summaries) if summary is None]
    if failed:
        print(f"training stopped for {len(failed)} of {len(dirs)} population members (their train.log says why; "
              f"their last good checkpoints, where they have one, are kept): {', '.join(failed)}", file=sys.stderr)
        raise SystemExit(1)
    print_next_steps(config, dirs)


def print_next_steps(config: TrainConfig, run_dirs: list[Path]) -> None:
    """What a newcomer can run next, after the summary line the run printed."""
    if config.quiet:
        return
    out = run_dirs[0].parents[1]
    print(f"next: tensorboard --logdir {out}   # the curves\n"
          f"      python -m trifinger_mj.evaluate {run_dirs[0]} --episodes 100   # held-out episodes, in and out of "
          f"distribution\n"
          f"      python -m trifinger_mj.train +experiment=quickstart   # the full hour; docs/training.md for the "
          f"paper's tasks", file=sys.stderr)


if __name__ == "__main__":
    stop_with_launcher()  # under a study: stop when it dies
    mark_launcher()  # a sweep's jobs stop when this process dies
    main()
