"""What a run folder holds that a rerun reads, and the checks that it can be read before a rerun changes
anything: a finished run's summary, the replay buffer and the CSV logs a resume keeps, whether a summary is
finished for a config, and where a stopped run's last good checkpoint is. preflight runs these checks before
Hydra makes a folder; training runs them again inside the job before it removes or writes anything.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from trifinger_mj.agent.replay import read_replay_state
from trifinger_mj.config import TrainConfig
from trifinger_mj.run_log import kept_rows


class UnreadableCheckpoint(ValueError):
    """A file the run would read (a checkpoint, its replay buffer, its summary) is damaged; nothing was changed.
    The message names the file and what to do about it."""


REPLAY_ADVICE = ("delete it to resume with an empty buffer (the run then collects agent.learning_starts env steps "
                 "with its current policy before updating again, so it is no longer exact), or train into another "
                 "out_dir")


def read_summary(path: Path) -> dict[str, Any]:
    """A finished run's summary.json; UnreadableCheckpoint if it is damaged."""
    try:
        summary = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        summary, reason = None, str(err)
    else:
        reason = "it is not a run's summary"
    if isinstance(summary, dict) and isinstance(summary.get("env_steps"), int):
        return summary
    raise UnreadableCheckpoint(f"{path} is not a readable run summary ({reason}); delete it and "
                               f"{path.parent / 'checkpoints' / 'final.pt'}: the run then finishes again from "
                               "checkpoints/latest.pt")


def read_replay(path: Path, mmap: bool = False) -> dict[str, Any]:
    """A run's saved replay buffer (checkpoints/replay.pt); UnreadableCheckpoint if it is damaged. With `mmap`
    its arrays are mapped, not read: the cheap check preflight makes before a resume."""
    try:
        return read_replay_state(path, mmap=mmap)
    except ValueError as err:
        raise UnreadableCheckpoint(f"{err}; {REPLAY_ADVICE}") from None


def check_logs(run_dir: Path) -> None:
    """UnreadableCheckpoint if a CSV log that a resumed run keeps its rows from (episodes.csv, evaluations.csv)
    cannot be read as one."""
    for name in ("episodes.csv", "evaluations.csv"):
        path = Path(run_dir) / name
        if path.exists():
            try:
                kept_rows(path, 0)
            except ValueError as err:
                raise UnreadableCheckpoint(f"{err}; repair it, or move it away to resume with a log that starts at "
                                           "the resume point") from None


def is_finished(summary: Mapping[str, Any], config: TrainConfig) -> bool:
    """Whether a run with this summary is done for `config`: at total_steps or beyond, or stopped by its stop_at."""
    return stopped_by_rule(summary, config) or summary["env_steps"] >= config.total_steps


def stopped_by_rule(summary: Mapping[str, Any], config: TrainConfig) -> bool:
    """Whether the run ended early on a confirmed evaluation at or above this config's stop_at."""
    stopped, stop_at = summary.get("stopped"), config.stop_at
    return bool(stopped) and stop_at is not None and \
        stopped["confirm"][stopped.get("metric", "fractional_success_mean")] >= stop_at


def last_good_checkpoint(run_dir: Path) -> str:
    """Where a stopped run's last good checkpoint is, or that it has none yet, for the message that stops it."""
    latest = Path(run_dir) / "checkpoints" / "latest.pt"
    if latest.exists():
        return f"the last good checkpoint is {latest}; rerun to resume from it after changing what diverged"
    return (f"no checkpoint was written yet ({Path(run_dir)} starts over when rerun); change what diverged, "
            "e.g. a lower agent.lr, and rerun")
