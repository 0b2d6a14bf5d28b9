"""Transfer: what a new run takes from an earlier one before it starts.

- none:   a fresh agent;
- whole:  actor, critic (and its target) and temperature, with fresh optimizers (the paper's Figure 2); a
          run with a fixed temperature (``learn_alpha=False``) keeps its own;
- policy: the actor only; critic and temperature start fresh (Figure 3).
The source is a run directory (its final checkpoint, else its latest) or a checkpoint file. Within-task
transfer pre-trains on the fixed task; across-task transfer pre-trains on grasping.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from trifinger_mj.agent import POLICY_ONLY, SAC, WHOLE_MODEL, load
from trifinger_mj.agent.checkpoint import read_extra
from trifinger_mj.checks import check, is_bool

MODES = {"none": (), "whole": WHOLE_MODEL, "policy": POLICY_ONLY}
CHECKPOINT_NAMES = ("final.pt", "latest.pt")


@dataclass(frozen=True)
class TransferConfig:
    mode: str = "none"
    source: str | None = None  # a run directory or a checkpoint file
    warmup_with_policy: bool = True  # collect the first learning_starts steps with the loaded policy

    def __post_init__(self) -> None:
        # Types only: whether the source exists and holds a checkpoint is checked before a run trains
        # (resolve_source), not here, so that a finished run's config still loads once its source is gone.
        check("transfer.", [
            ("mode", lambda v: isinstance(v, str), f"one of {list(MODES)}"),
            ("source", lambda v: v is None or isinstance(v, str), "null or a path (a run directory or checkpoint file)"),
            ("warmup_with_policy", is_bool, "true or false"),
        ], lambda name: getattr(self, name))
        if self.mode not in MODES:
            raise ValueError(f"transfer.mode={self.mode!r} is unknown; allowed: {list(MODES)}")
        if self.mode != "none" and not self.source:
            raise ValueError(f"transfer.mode={self.mode!r} needs transfer.source: a run directory or checkpoint file")
        if self.mode == "none" and self.source:
            raise ValueError(f"transfer.source={self.source!r} is set but transfer.mode is 'none'; pick whole or policy")


def resolve_source(source: str | Path, name: str = "transfer.source") -> Path:
    """The checkpoint file a source names, read once to be sure it is one; raises ValueError saying what was
    looked for (``name`` is what the message calls the source)."""
    path = Path(source).expanduser()
    if path.is_dir():
        found = [path / "checkpoints" / n for n in CHECKPOINT_NAMES if (path / "checkpoints" / n).is_file()]
        if not found:
            raise ValueError(
                f"{name}={str(source)!r} is a directory without checkpoints/{' or checkpoints/'.join(CHECKPOINT_NAMES)}; "
                "point it at a finished run or a checkpoint file"
            )
        path = found[0]
    elif not path.is_file():
        raise ValueError(f"{name}={str(source)!r} does not exist")
    try:
        read_extra(path)
    except (OSError, ValueError) as err:
        reason = str(err).splitlines()[0].split(". ")[0]  # torch's unpickling errors run to a page
        raise ValueError(f"{name}={str(source)!r} is not a checkpoint ({reason})") from None
    return path


def apply_transfer(agent: SAC, config: TransferConfig) -> dict:
    """Load the configured parts into `agent`; returns what was loaded, for the run's records."""
    if config.mode == "none":
        return {"mode": "none"}
    path = resolve_source(config.source)
    parts = MODES[config.mode]
    if not agent.config.learn_alpha:  # a fixed temperature is this run's setting, not something to inherit
        parts = tuple(p for p in parts if p != "log_alpha")
    try:
        loaded = load(path, agent, parts)
    except ValueError as err:
        raise ValueError(f"transfer.source={config.source!r} does not fit this run ({config.mode} transfer): {err}") from err
    source_steps = int(loaded.counters.get("env_steps", 0))
    return {"mode": config.mode, "checkpoint": str(path.resolve()), "parts": list(loaded.parts),
            "source_env_steps": source_steps}
