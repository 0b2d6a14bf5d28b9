"""A training run's settings as plain typed objects: the task, the whole run, and their (de)serialisation.

train.py builds a `TrainConfig` from the composed Hydra config once (`config_from_dict`); checkpoints store
it back as plain containers (`config_to_dict`). Every field is checked where it is built, so a bad value
fails before a run folder exists.
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass, field
from typing import Any, Mapping

from trifinger_mj import interventions as iv
from trifinger_mj.agent import SACConfig
from trifinger_mj.checks import InvalidValue, check, is_bool, is_int, non_negative_int, positive_int
from trifinger_mj.curriculum import STAGE_NAMES, CurriculumConfig
from trifinger_mj.demonstrations import SCRIPTED_DISTRIBUTIONS, DemoConfig
from trifinger_mj.env import TriFingerEnv
from trifinger_mj.evaluation import EvalConfig
from trifinger_mj.transfer import TransferConfig

# What task.env may set: TriFingerEnv's arguments, less the distribution (task.stages names those).
ENV_ARGUMENTS = tuple(p for p in inspect.signature(TriFingerEnv.__init__).parameters if p not in ("self", "distribution"))


@dataclass(frozen=True)
class TaskConfig:
    name: str
    env: Mapping[str, Any] = field(default_factory=dict)  # TriFingerEnv arguments except the distribution
    stages: Mapping[str, str] = field(default_factory=dict)  # stage name -> distribution in spaces.yaml
    ood: str | None = None  # the out-of-distribution test distribution

    def __post_init__(self) -> None:
        check("task.", [
            ("name", lambda v: isinstance(v, str) and v != "", "a non-empty string"),
            ("env", lambda v: isinstance(v, Mapping), "a mapping of TriFingerEnv arguments"),
            ("stages", lambda v: isinstance(v, Mapping) and all(isinstance(d, str) for d in v.values()),
             "a mapping of stage name -> distribution name"),
            ("ood", lambda v: v is None or isinstance(v, str), "null or a distribution name"),
        ], lambda name: getattr(self, name))
        unknown = [s for s in self.stages if s not in STAGE_NAMES]
        if unknown:
            raise ValueError(f"task {self.name}: unknown stages {unknown}; allowed: {list(STAGE_NAMES)}")
        if "distribution" in self.env:
            raise ValueError(f"task {self.name}: set stage distributions in task.stages, not task.env.distribution")
        unknown = [key for key in self.env if key not in ENV_ARGUMENTS]
        if unknown:
            raise ValueError(f"task.env: unknown {unknown}; allowed: {list(ENV_ARGUMENTS)}")
        for name in [*self.stages.values(), *([self.ood] if self.ood else [])]:
            iv.distribution(name)  # raises with the allowed names
        try:
            TriFingerEnv(**self.env)  # the env's own argument checks, named as settings here (a few ms)
        except InvalidValue as err:
            raise InvalidValue(f"task.env.{err.name}", err.value, err.allowed) from None
        except ValueError as err:
            raise ValueError(f"task {self.name}: {err}") from None

    def make_env(self, stage: str) -> TriFingerEnv:
        return TriFingerEnv(**self.env, distribution=self.stages[stage])

    def check_distributions(self, stages: tuple[str, ...]) -> None:
        """Each of these stages' distributions, and the ood one, inside task.env's intervention space."""
        env = TriFingerEnv(**self.env)
        for name in dict.fromkeys([*(self.stages[s] for s in stages), *([self.ood] if self.ood else [])]):
            try:
                env.set_distribution(name)
            except ValueError as err:
                raise ValueError(f"task {self.name}: {name}: {err}") from None


# What stop_at may watch: evaluation means (trifinger_mj.evaluation.summarize); grasp_success_mean only on
# the grasp task, whose evaluations measure grasps.
STOP_METRICS = ("fractional_success_mean", "success_mean", "grasp_success_mean")


@dataclass(frozen=True)
class TrainConfig:
    task: TaskConfig
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    transfer: TransferConfig = field(default_factory=TransferConfig)
    agent: SACConfig = field(default_factory=SACConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    demos: DemoConfig = field(default_factory=DemoConfig)
    seed: int = 0
    total_steps: int = 20_000
    checkpoint_every: int = 10_000
    log_every: int = 1_000
    save_replay: bool = True
    torch_threads: int = 1
    quiet: bool = False
    stop_at: float | None = None  # end early once an evaluation and its confirmation reach this fractional success
    stop_episodes: int = 100  # the confirmation's held-out episodes
    stop_metric: str = "fractional_success_mean"  # the evaluation's measure stop_at applies to

    def __post_init__(self) -> None:
        if self.transfer.fresh_critic_layer_norm and not self.agent.critic_layer_norm:
            if self.agent.crossq:
                raise ValueError("transfer.fresh_critic_layer_norm=true layer-normalises the fresh critic, and "
                                 "agent.crossq=true batch-renormalises it instead; set one of them false")
            # Policy-only transfer builds its critic fresh: the run's agent is the one with the layer norm.
            object.__setattr__(self, "agent", dataclasses.replace(self.agent, critic_layer_norm=True))
        check("", [
            ("seed", non_negative_int, "a non-negative integer"),
            ("total_steps", is_int, "an integer number of env steps"),
            ("total_steps", lambda v: v > 0, "positive"),
            ("checkpoint_every", positive_int, "a positive integer"),
            ("log_every", positive_int, "a positive integer"),
            ("torch_threads", positive_int, "a positive integer"),
            ("save_replay", is_bool, "true or false"),
            ("quiet", is_bool, "true or false"),
            ("stop_at", lambda v: v is None or (isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v <= 1),
             "null or a fractional success in (0, 1]"),
            ("stop_episodes", positive_int, "a positive integer"),
            ("stop_metric", lambda v: v in STOP_METRICS, f"one of {list(STOP_METRICS)}"),
        ], lambda name: getattr(self, name))
        if self.stop_at is not None and not self.eval.every:
            raise ValueError(f"stop_at={self.stop_at} is checked at the evaluations during training, but eval.every=0; "
                             "set eval.every (e.g. 20000) or stop_at=null")
        missing = [s for s in self.curriculum.stages if s not in self.task.stages]
        if missing:
            raise ValueError(
                f"curriculum {self.curriculum.name} needs stages {missing}, which task {self.task.name} "
                f"does not define (it has {list(self.task.stages)})"
            )
        self.curriculum.switch_points(self.total_steps)  # raises on bad switch points
        if self.demos.episodes:
            self._check_demos()
        if self.stop_metric == "grasp_success_mean" and self.task.env.get("task") != "grasp":
            raise ValueError(f"stop_metric={self.stop_metric!r} is measured on the grasp task only; task "
                             f"{self.task.name} is a {self.task.env.get('task', 'push')} task")

    def _check_demos(self) -> None:
        """Demonstrations only where a script is written for every stage, and not beside a source's buffer."""
        unscripted = sorted({d for s, d in self.task.stages.items() if s in self.curriculum.stages
                             and d not in SCRIPTED_DISTRIBUTIONS})
        if unscripted:
            raise ValueError(f"demos.episodes={self.demos.episodes}: the scripts are written for the fixed task's "
                             f"block and goal ({list(SCRIPTED_DISTRIBUTIONS)}), but task {self.task.name} trains on "
                             f"{unscripted}; set demos.episodes=0")
        if self.transfer.replay and self.transfer.mode != "none":
            raise ValueError(f"demos.episodes={self.demos.episodes} and transfer.replay=true: a run samples one "
                             "buffer beside its own; set one of them off")


def config_from_dict(cfg: Mapping[str, Any]) -> TrainConfig:
    """Typed configs from a composed run config as plain containers (what train.py and checkpoints hold)."""

    def without_name(section: Mapping[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in section.items() if k != "name"}

    task = cfg["task"]
    return TrainConfig(
        task=TaskConfig(name=task["name"], env=task["env"], stages=task["stages"], ood=task["ood"]),
        curriculum=CurriculumConfig(**cfg["curriculum"]),
        transfer=TransferConfig(**without_name(cfg["transfer"])),
        agent=SACConfig(**without_name(cfg["agent"])),
        eval=EvalConfig(**cfg["eval"]),
        demos=DemoConfig(**cfg.get("demos", {})),  # absent from the configs of runs made before it existed
        **{key: cfg[key] for key in ("seed", "total_steps", "checkpoint_every", "log_every", "save_replay",
                                     "torch_threads", "quiet")},
        # Absent from the configs of runs made before they existed.
        stop_at=cfg.get("stop_at"), stop_episodes=cfg.get("stop_episodes", 100),
        stop_metric=cfg.get("stop_metric", "fractional_success_mean"),
    )


# Settings a resumed run may change. All but total_steps leave what is learned alone; total_steps extends the
# run, and where the learning rate falls to lr_final or switch_at is left to split the run evenly, those
# schedules are spread over the new length from then on.
RUNTIME_SETTINGS = ("total_steps", "stop_at", "stop_episodes", "stop_metric", "checkpoint_every", "log_every", "save_replay",
                    "torch_threads", "quiet", "agent.device", "transfer.zero_shot_episodes")


# The anchor's schedule and temperature rule act only through the anchor: with transfer.actor_anchor=0 there
# is none (Training never sets it), so two configs that differ only in them train the same agent.
ANCHOR_SETTINGS = ("transfer.anchor_steps", "transfer.anchor_final", "transfer.anchor_fade_steps",
                   "transfer.anchor_holds_temperature")


def changed_settings(saved: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    """The settings that differ between a saved run config and the current one, run-time ones and those
    without effect in both aside (ANCHOR_SETTINGS without an anchor). A setting absent from the saved config
    (it was saved by code that predates it) counts as its default."""
    defaults = _setting_defaults()
    changed = _changed(saved, current, "", defaults)

    def anchored(config: Mapping[str, Any]) -> bool:
        return bool(config.get("transfer", {}).get("actor_anchor", defaults["transfer"]["actor_anchor"]))

    if anchored(saved) or anchored(current):
        return changed
    return [c for c in changed if c.split(":")[0] not in ANCHOR_SETTINGS]


def _changed(saved: Mapping[str, Any], current: Mapping[str, Any], prefix: str,
             defaults: Mapping[str, Any]) -> list[str]:
    changed = []
    for key in sorted(saved.keys() | current.keys()):
        name = f"{prefix}{key}"
        a, b = saved.get(key, defaults.get(key)), current.get(key)
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            nested = defaults.get(key)
            changed += _changed(a, b, f"{name}.", nested if isinstance(nested, Mapping) else {})
        elif a != b and name not in RUNTIME_SETTINGS:
            changed.append(f"{name}: {a!r} -> {b!r}")
    return changed


def _setting_defaults() -> dict[str, Any]:
    """Every field's default, as config_to_dict writes them (the task has none: it is always saved whole)."""
    sections = {"curriculum": CurriculumConfig(), "transfer": TransferConfig(), "agent": SACConfig(), "eval": EvalConfig(),
                "demos": DemoConfig()}
    top = {f.name: f.default for f in dataclasses.fields(TrainConfig) if f.default is not dataclasses.MISSING}
    return {**top, **{name: dataclasses.asdict(value) for name, value in sections.items()}}


def config_to_dict(config: TrainConfig) -> dict[str, Any]:
    """The inverse of config_from_dict, as plain containers (stored in every checkpoint)."""

    def plain(value: Any) -> Any:
        if isinstance(value, Mapping):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        return value

    return plain(dataclasses.asdict(config))
