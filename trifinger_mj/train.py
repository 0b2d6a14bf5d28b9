"""python -m trifinger_mj.train [task=size] [curriculum=two_stage] [transfer=whole transfer.source=DIR] ...

The Hydra entry point: composes conf/, turns it into plain typed configs once, and hands them to
trifinger_mj.training.train. Nothing below this file sees Hydra or OmegaConf.
"""

from __future__ import annotations

import hashlib
import re
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from trifinger_mj.paths import data_dir
from trifinger_mj.config import config_from_dict
from trifinger_mj.training import TrainingError, train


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
