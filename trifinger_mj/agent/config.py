"""SAC hyperparameters as one typed, validated dataclass, and the named presets."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SACConfig:
    """Everything the agent and its replay buffer need; the train loop reads the schedule fields.

    Validation runs at construction, so a bad value fails where it is written, naming the field.
    """

    gamma: float = 0.99
    tau: float = 0.005  # Polyak step: target <- (1 - tau) target + tau online
    lr: float = 3e-4  # one learning rate for actor, critic and temperature, as in CausalWorld and SB3
    lr_final: float | None = None  # None: lr throughout; else lr falls linearly to lr_final over the run
    batch_size: int = 256
    buffer_size: int = 1_000_000
    hidden_sizes: tuple[int, ...] = (256, 256)
    learning_starts: int = 1000  # env steps of uniform random actions before the first update
    updates_per_step: float = 1.0  # gradient updates per env step; 0.5 means one update every two steps
    alpha: float = 1.0  # the temperature: its initial value if learned, its value if fixed
    learn_alpha: bool = True
    target_entropy: float | None = None  # None: -dim(A), the usual SAC choice
    timeout_as_terminal: bool = False  # True reproduces CausalWorld: time-outs do not bootstrap
    device: str = "auto"  # "cpu", "cuda", "cuda:N" or "auto" (CUDA when available)
    cuda_graph: bool = False  # capture the whole update in a CUDA graph (CUDA devices only)
    # Options for more learning per second (docs/agent.md#options-for-more-learning-per-second), all off here.
    n_step: int = 1  # rewards summed over n env steps before bootstrapping (the replay buffer sums them)
    critic_layer_norm: bool = False  # LayerNorm between each critic layer's matmul and its ReLU (RLPD)
    crossq: bool = False  # CrossQ: batch-renormalised critic, s and s' in one forward pass, no target network
    policy_delay: int = 1  # critic updates per actor and temperature update (CrossQ: 3)
    adam_beta1: float = 0.9  # Adam's first-moment decay for all three optimizers (CrossQ: 0.5)

    def __post_init__(self) -> None:
        # Hydra and YAML hand lists where a tuple is meant; normalise once here.
        if isinstance(self.hidden_sizes, (list, tuple)):
            object.__setattr__(self, "hidden_sizes", tuple(self.hidden_sizes))
        rules = [
            ("gamma", lambda v: _number(v) and 0.0 <= v < 1.0, "a number with 0 <= gamma < 1"),
            ("tau", lambda v: _number(v) and 0.0 < v <= 1.0, "a number with 0 < tau <= 1"),
            ("lr", lambda v: _number(v) and 0.0 < v < math.inf, "a positive finite number"),
            ("lr_final", lambda v: v is None or (_number(v) and 0.0 < v < math.inf),
             "None or a positive finite number"),
            ("batch_size", _positive_int, "a positive integer"),
            ("buffer_size", _positive_int, "a positive integer"),
            ("batch_size", lambda v: v <= self.buffer_size, f"at most buffer_size ({self.buffer_size})"),
            (
                "hidden_sizes",
                lambda v: isinstance(v, tuple) and len(v) > 0 and all(_positive_int(h) for h in v),
                "a non-empty sequence of positive integers",
            ),
            ("learning_starts", lambda v: _int(v) and v >= 0, "a non-negative integer"),
            ("updates_per_step", lambda v: _number(v) and 0.0 < v < math.inf, "a positive finite number"),
            ("alpha", lambda v: _number(v) and 0.0 < v < math.inf, "a positive finite number"),
            ("learn_alpha", lambda v: isinstance(v, bool), "True or False"),
            ("target_entropy", lambda v: v is None or (_number(v) and math.isfinite(v)), "None or a finite number"),
            ("timeout_as_terminal", lambda v: isinstance(v, bool), "True or False"),
            (
                "device",
                lambda v: isinstance(v, str) and (v in ("auto", "cpu", "cuda") or _is_cuda_index(v)),
                "'auto', 'cpu', 'cuda' or 'cuda:N'",
            ),
            ("cuda_graph", lambda v: isinstance(v, bool), "True or False"),
            # A captured graph replays the learning rate it was captured with.
            ("lr_final", lambda v: v is None or not self.cuda_graph, "None when cuda_graph=True"),
            ("n_step", _positive_int, "a positive integer (1: one-step returns)"),
            ("critic_layer_norm", lambda v: isinstance(v, bool), "True or False"),
            ("crossq", lambda v: isinstance(v, bool), "True or False"),
            ("policy_delay", _positive_int, "a positive integer (1: the actor steps with every update)"),
            ("adam_beta1", lambda v: _number(v) and 0.0 <= v < 1.0, "a number with 0 <= adam_beta1 < 1"),
            # CrossQ has no target network; its code sets tau = 1, so the Polyak step copies the critic.
            ("tau", lambda v: not self.crossq or v == 1.0, "1.0 when crossq=True (CrossQ has no target network)"),
            ("critic_layer_norm", lambda v: not (v and self.crossq),
             "False when crossq=True (CrossQ normalises its critic by batch renormalisation)"),
            # Whether the actor steps is decided on the host; a captured graph would replay one choice.
            ("policy_delay", lambda v: v == 1 or not self.cuda_graph, "1 when cuda_graph=True"),
        ]
        for name, ok, allowed in rules:
            value = getattr(self, name)
            if not ok(value):
                raise ValueError(f"SACConfig.{name}={value!r} is invalid: it must be {allowed}")

    def learning_rate(self, progress: float) -> float:
        """The learning rate at ``progress`` (0 at the run's first env step, 1 at its last)."""
        if self.lr_final is None:
            return self.lr
        progress = min(max(progress, 0.0), 1.0)
        return (1.0 - progress) * self.lr + progress * self.lr_final  # exact at both ends

    def to_dict(self) -> dict:
        """Plain types only (lists, not tuples), for checkpoints and logs."""
        values = dataclasses.asdict(self)
        values["hidden_sizes"] = list(self.hidden_sizes)
        return values


def _int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _positive_int(value: object) -> bool:
    return _int(value) and value > 0


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_cuda_index(device: str) -> bool:
    prefix, _, index = device.partition(":")
    return prefix == "cuda" and index.isdigit()


PRESETS: dict[str, SACConfig] = {
    # CausalWorld's SAC baseline for pushing, as the paper followed it (shared/spec/causalworld_pushing.md).
    "causalworld": SACConfig(
        gamma=0.95,
        tau=0.001,
        lr=1e-4,
        batch_size=256,
        buffer_size=1_000_000,
        hidden_sizes=(256, 256),
        learning_starts=1000,
        updates_per_step=1.0,
        alpha=0.001,
        learn_alpha=False,
        timeout_as_terminal=True,
    ),
    # What this 2-core CPU can train in hours, not days; measured in docs/benchmarks.md ("cpu_fast").
    "cpu_fast": SACConfig(
        gamma=0.99,
        tau=0.005,
        lr=1e-3,  # falling linearly to 1e-4: a faster climb and a steadier end (docs/learning.md)
        lr_final=1e-4,
        batch_size=128,
        buffer_size=1_000_000,
        hidden_sizes=(128, 128),
        learning_starts=1000,
        updates_per_step=0.5,
        alpha=1.0,
        learn_alpha=True,
        timeout_as_terminal=False,
        n_step=3,  # 3-step returns: 2-3x the random-goal and random-mass tasks' learning in a wall time
        critic_layer_norm=True,  # since 2026-12-24: random goal +0.17 in 10 minutes (docs/learning.md)
    ),
}

_FIELDS = tuple(f.name for f in dataclasses.fields(SACConfig))


def from_preset(name: str, **overrides: object) -> SACConfig:
    """A preset with some fields replaced, e.g. ``from_preset("causalworld", device="cpu")``."""
    if name not in PRESETS:
        raise ValueError(f"unknown SAC preset {name!r}; the presets are {sorted(PRESETS)}")
    unknown = sorted(set(overrides) - set(_FIELDS))
    if unknown:
        raise ValueError(f"unknown SACConfig field(s) {unknown}; the fields are {list(_FIELDS)}")
    return dataclasses.replace(PRESETS[name], **overrides)
