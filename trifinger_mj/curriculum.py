"""Curriculum schedules: which stage of a task the agent trains on, and when it moves to the next.

A task names its stages' distributions (preliminary, intermediate, advanced: Table 1 of the paper). A
schedule lists the stages it walks through and decides when to advance:
- fixed: at given env steps (`switch_at`), as in the paper;
- adaptive: when the rolling success rate over the last `window` episodes reaches `threshold`, or after
  `max_stage_steps` in a stage as a fallback.
Stages change between episodes only: a switch point takes effect at the first reset at or after it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from trifinger_mj.checks import check, is_bool, is_int, is_number, list_of, optional

STAGE_NAMES = ("preliminary", "intermediate", "advanced")


@dataclass(frozen=True)
class CurriculumConfig:
    name: str = "none"
    stages: tuple[str, ...] = ("advanced",)
    switch_at: tuple[int, ...] | None = None  # fixed schedule; None spaces the switches evenly
    adaptive: bool = False
    threshold: float = 0.8  # adaptive: success rate that advances
    window: int = 20  # adaptive: episodes in the rolling success rate
    max_stage_steps: int | None = None  # adaptive: advance after this many env steps in a stage anyway

    def __post_init__(self) -> None:
        check("curriculum.", [
            ("name", lambda v: isinstance(v, str), "a string"),
            ("stages", list_of(lambda s: isinstance(s, str)), f"a list of stage names from {list(STAGE_NAMES)}"),
            ("switch_at", optional(list_of(is_int)), "null or a list of integer env steps"),
            ("adaptive", is_bool, "true or false"),
            ("threshold", is_number, "a number in (0, 1]"),
            ("window", is_int, "a positive integer number of episodes"),
            ("max_stage_steps", optional(is_int), "null or a positive integer number of env steps"),
        ], lambda name: getattr(self, name))
        object.__setattr__(self, "stages", tuple(self.stages))
        if self.switch_at is not None:
            object.__setattr__(self, "switch_at", tuple(self.switch_at))
        if not self.stages:
            raise ValueError("curriculum.stages is empty: name at least one stage")
        unknown = [s for s in self.stages if s not in STAGE_NAMES]
        if unknown:
            raise ValueError(f"curriculum.stages: unknown {unknown}; allowed: {list(STAGE_NAMES)}")
        if not 0.0 < self.threshold <= 1.0:
            raise ValueError(f"curriculum.threshold={self.threshold!r} must be in (0, 1]")
        if self.window < 1:
            raise ValueError(f"curriculum.window={self.window!r} must be a positive number of episodes")
        if self.adaptive and self.switch_at is not None:
            raise ValueError(f"curriculum.switch_at={list(self.switch_at)} is not used by an adaptive curriculum "
                             "(curriculum.adaptive=true advances on success); add curriculum.switch_at=null "
                             "(experiments such as small/curriculum set switch points) or drop adaptive")
        if self.max_stage_steps is not None and self.max_stage_steps < 1:
            raise ValueError(f"curriculum.max_stage_steps={self.max_stage_steps!r} must be positive or null")

    def switch_points(self, total_steps: int) -> tuple[int, ...]:
        """The env steps at which each next stage starts; checked against the budget."""
        if self.adaptive:
            return ()
        if self.switch_at is None:
            n = len(self.stages)
            return tuple(total_steps * k // n for k in range(1, n))
        points = self.switch_at
        if len(points) != len(self.stages) - 1:
            raise ValueError(
                f"curriculum.switch_at={list(points)} has {len(points)} value(s); "
                f"{len(self.stages)} stages {list(self.stages)} need {len(self.stages) - 1}"
            )
        if any(b <= a for a, b in zip(points, points[1:])) or (points and points[0] <= 0):
            raise ValueError(f"curriculum.switch_at={list(points)} must be positive and strictly increasing")
        if points and points[-1] >= total_steps:
            raise ValueError(
                f"curriculum.switch_at={list(points)} reaches past the budget: the last switch must come "
                f"before total_steps={total_steps}"
            )
        return points


class Curriculum:
    """The schedule's state during a run: the current stage and when each switch happened."""

    def __init__(self, config: CurriculumConfig, total_steps: int) -> None:
        self.config = config
        self._points = config.switch_points(total_steps)
        self.stage = 0
        self.stage_started = 0
        self.switches: list[int] = []  # env steps at which a new stage began
        self._recent: deque[bool] = deque(maxlen=config.window)

    @property
    def stage_name(self) -> str:
        return self.config.stages[self.stage]

    @property
    def final(self) -> bool:
        return self.stage == len(self.config.stages) - 1

    def on_episode_end(self, env_steps: int, success: bool) -> bool:
        """Record an episode; returns True when the next episode starts a new stage."""
        self._recent.append(success)
        if self.final:
            return False
        config = self.config
        if config.adaptive:
            rate_reached = len(self._recent) == config.window and sum(self._recent) / config.window >= config.threshold
            timed_out = config.max_stage_steps is not None and env_steps - self.stage_started >= config.max_stage_steps
            advance = rate_reached or timed_out
        else:
            advance = env_steps >= self._points[self.stage]
        if advance:
            self.stage += 1
            self.stage_started = env_steps
            self.switches.append(env_steps)
            self._recent.clear()
        return advance

    def state_dict(self) -> dict:
        return {"stage": self.stage, "stage_started": self.stage_started, "switches": list(self.switches),
                "recent": list(self._recent)}

    def load_state_dict(self, state: dict) -> None:
        self.stage = int(state["stage"])
        self.stage_started = int(state["stage_started"])
        self.switches = [int(s) for s in state["switches"]]
        self._recent = deque((bool(r) for r in state["recent"]), maxlen=self.config.window)
