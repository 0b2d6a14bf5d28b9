"""python -m trifinger_mj.train [task=size] [curriculum=two_stage] [transfer=whole transfer.source=DIR] ...

The Hydra entry point: composes conf/, turns it into plain typed configs once, and hands them to
trifinger_mj.training.train. Nothing below this file sees Hydra or OmegaConf.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from trifinger_mj.paths import data_dir
from trifinger_mj.training import TrainingError, config_from_dict, train

# Run and sweep folders are named after the overrides; an empty override list names "defaults".
OmegaConf.register_new_resolver("dirname", lambda overrides: overrides.replace("/", "_") or "defaults", replace=True)


@hydra.main(version_base="1.3", config_path=str(data_dir("conf")), config_name="config")
def main(cfg: DictConfig) -> None:
    record = OmegaConf.to_container(cfg, resolve=True)
    try:
        config = config_from_dict(record)
    except (TypeError, ValueError) as err:  # a bad config fails here, before anything is written
        print(f"config error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        train(config, run_dir, record)
    except TrainingError as err:
        print(f"training stopped: {err}\nthe last good checkpoint is in {run_dir / 'checkpoints'}", file=sys.stderr)
        raise SystemExit(1) from None


if __name__ == "__main__":
    main()
