"""Transfer: what a new run takes from an earlier one before it starts.

- none:   a fresh agent;
- whole:  actor, critic (and its target) and temperature (the paper's Figure 2); a run with a fixed
          temperature (``learn_alpha=False``) keeps its own;
- policy: the actor only; critic and temperature start fresh (Figure 3).
The source is a run directory (its final checkpoint, else its latest) or a checkpoint file. Within-task
transfer pre-trains on the fixed task; across-task transfer pre-trains on grasping.

On top of the mode, what else comes along (TransferConfig; docs/training.md#transfer says what each does
to the curves): the loaded networks' Adam state (``optimizer``), the temperature (``temperature``), a
critic warm-up with the actor frozen (``critic_warmup`` env steps, and ``critic_pretrain`` updates at once
before the first regular one: the critic learns the loaded policy's values before the policy follows it),
an anchor that holds the released actor near the loaded one (``actor_anchor``, a KL term whose weight falls
to ``anchor_final`` over ``anchor_steps``, then to 0 over ``anchor_fade_steps``), a layer-normalised fresh
critic for policy-only transfer (``fresh_critic_layer_norm``), and the source run's replay buffer, relabelled
with this run's reward, sampled beside the new data (``replay``, ``replay_fraction``). All off, the
settings are the paper's SB3 pipeline: load the parts and learn on fresh data.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from trifinger_mj.agent import POLICY_ONLY, SAC, WHOLE_MODEL, ReplayBuffer, load
from trifinger_mj.agent.checkpoint import read_extra
from trifinger_mj.agent.replay import read_replay_state
from trifinger_mj.checks import check, is_bool, non_negative_int

MODES = {"none": (), "whole": WHOLE_MODEL, "policy": POLICY_ONLY}
CHECKPOINT_NAMES = ("final.pt", "latest.pt")


@dataclass(frozen=True)
class TransferConfig:
    mode: str = "none"
    source: str | None = None  # a run directory or a checkpoint file
    warmup_with_policy: bool = True  # collect the first learning_starts steps with the loaded policy
    optimizer: bool = False  # also the loaded networks' Adam moments and step counts
    temperature: str | None = None  # "source" or "fresh"; None: whole takes the source's, policy starts fresh
    critic_warmup: int = 0  # env steps of critic-only updates (actor and temperature frozen) once updates start
    critic_pretrain: int = 0  # critic-only gradient updates at once before the first update (policy evaluation)
    replay: bool = False  # the source run's replay buffer (checkpoints/replay.pt), relabelled with this reward
    replay_fraction: float | None = 0.5  # share of every batch from the source's buffer; None: uniform over both
    zero_shot_episodes: int = 0  # evaluate the agent (loaded or fresh) on the target task before any update (0: no)
    actor_anchor: float = 0.0  # weight of the KL to the loaded actor in the actor loss once it moves (0: none)
    anchor_steps: int = 0  # env steps over which that weight falls linearly to anchor_final, from the actor's release
    anchor_final: float = 0.0  # the weight from then on (0: the anchor lets go)
    anchor_fade_steps: int = 0  # env steps after anchor_steps over which anchor_final falls linearly to 0 (0: held)
    anchor_holds_temperature: bool = False  # the temperature takes no step while the anchor holds the actor
    fresh_critic_layer_norm: bool = False  # policy-only: the fresh critic layer-normalised (sets agent.critic_layer_norm)

    def __post_init__(self) -> None:
        # Types only: whether the source exists and holds a checkpoint is checked before a run trains
        # (resolve_source), not here, so that a finished run's config still loads once its source is gone.
        check("transfer.", [
            ("mode", lambda v: isinstance(v, str), f"one of {list(MODES)}"),
            ("source", lambda v: v is None or isinstance(v, str), "null or a path (a run directory or checkpoint file)"),
            ("warmup_with_policy", is_bool, "true or false"),
            ("optimizer", is_bool, "true or false"),
            ("temperature", lambda v: v in (None, "source", "fresh"), "null, 'source' or 'fresh'"),
            ("critic_warmup", non_negative_int, "a non-negative integer number of env steps"),
            ("critic_pretrain", non_negative_int, "a non-negative integer number of gradient updates"),
            ("replay", is_bool, "true or false"),
            ("replay_fraction", lambda v: v is None or (isinstance(v, float) and 0.0 < v < 1.0),
             "null (uniform over both buffers) or a number with 0 < replay_fraction < 1"),
            ("zero_shot_episodes", non_negative_int, "a non-negative integer (0: no zero-shot evaluation)"),
            ("actor_anchor", lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < float("inf"),
             "a non-negative number (0: no anchor)"),
            ("anchor_steps", non_negative_int, "a non-negative integer number of env steps"),
            # Without an anchor (actor_anchor=0, e.g. set over a preset's) its schedule is left unused.
            ("anchor_final", lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)
             and 0 <= v and (not self.actor_anchor or v <= self.actor_anchor),
             f"a number from 0 to transfer.actor_anchor={self.actor_anchor}"),
            ("anchor_fade_steps", non_negative_int, "a non-negative integer number of env steps (0: held at anchor_final)"),
            ("anchor_holds_temperature", is_bool, "true or false"),
            ("fresh_critic_layer_norm", is_bool, "true or false"),
        ], lambda name: getattr(self, name))
        if self.actor_anchor and not self.anchor_steps:
            raise ValueError(f"transfer.actor_anchor={self.actor_anchor} needs transfer.anchor_steps > 0: the env "
                             "steps over which the anchor's weight falls to 0")
        if self.actor_anchor and self.anchor_fade_steps and not self.anchor_final:
            raise ValueError(f"transfer.anchor_fade_steps={self.anchor_fade_steps} fades transfer.anchor_final, which "
                             "is 0: the anchor lets go after anchor_steps already; set anchor_final > 0 or "
                             "anchor_fade_steps=0")
        if self.actor_anchor and self.mode == "none":
            raise ValueError(f"transfer.actor_anchor={self.actor_anchor} holds the actor near a loaded one; "
                             "transfer.mode is 'none': pick whole or policy, or set transfer.actor_anchor=0")
        if self.fresh_critic_layer_norm and self.mode != "policy":
            raise ValueError(f"transfer.fresh_critic_layer_norm=true layer-normalises the critic that policy-only "
                             f"transfer builds fresh; transfer.mode is {self.mode!r}, whose critic is "
                             + ("the source's: set agent.critic_layer_norm to match it" if self.mode == "whole"
                                else "this run's own: set agent.critic_layer_norm=true"))
        if self.mode not in MODES:
            raise ValueError(f"transfer.mode={self.mode!r} is unknown; allowed: {list(MODES)}")
        if self.mode != "none" and not self.source:
            raise ValueError(f"transfer.mode={self.mode!r} needs transfer.source: a run directory or checkpoint file")
        if self.mode == "none" and self.source:
            raise ValueError(f"transfer.source={self.source!r} is set but transfer.mode is 'none'; pick whole or policy")


class ScheduleState(Protocol):
    """Where a run's fine-tuning schedule stands, kept with the run's progress in every checkpoint."""

    env_steps: int
    critic_warmup_until: int  # critic-only updates (the actor frozen) before this env step
    critic_pretrain_left: int  # critic-only updates still owed before the first regular one


class FineTuning:
    """What transfer does to a run's updates once its parts are loaded, which the training loop asks at each
    update: the critic-only updates owed before the first regular one (``critic_pretrain``), the actor
    frozen until an env step (``critic_warmup``), and the anchor that holds the released actor near the
    loaded one (``actor_anchor``: its weight falls linearly to ``anchor_final`` over ``anchor_steps`` from
    the actor's release, then, with ``anchor_fade_steps``, on to 0 over those)."""

    def __init__(self, config: TransferConfig, state: ScheduleState) -> None:
        self.config, self.state = config, state

    def begin(self, learning_starts: int) -> None:
        """A fresh fine-tuning run: its critic warm-up runs from the first update on, its pre-training is owed."""
        self.state.critic_warmup_until = learning_starts + self.config.critic_warmup
        self.state.critic_pretrain_left = self.config.critic_pretrain

    def hold_actor(self, agent: SAC, resumed_from: str | None = None) -> None:
        """Anchor `agent`'s actor while the schedule holds it: to the actor just loaded (a fresh run), or, for
        a run resumed from a transfer `resumed_from` (its source checkpoint), to that source's actor read
        again, the anchor being no part of a checkpoint."""
        if not self.config.actor_anchor:
            return
        if resumed_from is None:
            agent.set_anchor(agent.actor, self.config.anchor_holds_temperature)
        elif self.anchor_weight() > 0:
            agent.set_anchor(source_actor(agent, resumed_from), self.config.anchor_holds_temperature)

    def actor_frozen(self) -> bool:
        """In the critic warm-up: updates train the critic alone."""
        return self.state.env_steps < self.state.critic_warmup_until

    def take_pretrain(self) -> int:
        """The critic-only updates owed before the first regular one, once."""
        owed, self.state.critic_pretrain_left = self.state.critic_pretrain_left, 0
        return owed

    def anchor_weight(self) -> float:
        """actor_anchor while the actor is frozen, then falling linearly to anchor_final over anchor_steps, and
        anchor_final from then on, or, with anchor_fade_steps, falling on to 0 over those."""
        anchor = self.config
        if not anchor.actor_anchor:
            return 0.0
        since_release = max(0, self.state.env_steps - self.state.critic_warmup_until)
        if anchor.anchor_fade_steps and since_release > anchor.anchor_steps:
            return anchor.anchor_final * (1.0 - min(1.0, (since_release - anchor.anchor_steps) / anchor.anchor_fade_steps))
        released = min(1.0, since_release / anchor.anchor_steps)
        return anchor.actor_anchor + (anchor.anchor_final - anchor.actor_anchor) * released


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


def transfer_parts(config: TransferConfig, learn_alpha: bool) -> tuple[str, ...]:
    """The checkpoint parts a transfer loads: the mode's networks, the temperature as configured, and with
    ``optimizer`` the Adam state of each loaded network."""
    parts = [p for p in MODES[config.mode] if p != "log_alpha"]
    temperature = config.temperature or ("source" if "log_alpha" in MODES[config.mode] else "fresh")
    if temperature == "source" and learn_alpha:  # a fixed temperature is this run's setting, not inherited
        parts.append("log_alpha")
    if config.optimizer:
        optimizers = {"actor": "actor_optimizer", "critic": "critic_optimizer", "log_alpha": "alpha_optimizer"}
        parts += [optimizers[p] for p in list(parts) if p in optimizers]
    return tuple(parts)


def apply_transfer(agent: SAC, config: TransferConfig) -> dict:
    """Load the configured parts into `agent`; returns what was loaded, for the run's records."""
    if config.mode == "none":
        return {"mode": "none"}
    path = resolve_source(config.source)
    if config.replay and not source_replay_path(path).is_file():  # before any folder exists (preflight)
        raise ValueError(missing_replay(path))
    parts = transfer_parts(config, agent.config.learn_alpha)
    try:
        loaded = load(path, agent, parts)
    except ValueError as err:
        raise ValueError(f"transfer.source={config.source!r} does not fit this run ({config.mode} transfer): {err}") from err
    source_steps = int(loaded.counters.get("env_steps", 0))
    return {"mode": config.mode, "checkpoint": str(path.resolve()), "parts": list(loaded.parts),
            "source_env_steps": source_steps, "source_fingerprint": actor_fingerprint(agent.actor)}


def actor_fingerprint(actor: torch.nn.Module) -> str:
    """A short hash of the actor's weights: which source agent a run loaded. Two fine-tuning runs with one
    fingerprint share their source (their seeds are paired); a source trained again is another agent."""
    digest = hashlib.sha256()
    for name, tensor in sorted(actor.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()[:16]


def source_actor(agent: SAC, checkpoint: str | Path) -> torch.nn.Module:
    """The source checkpoint's actor, built like ``agent``'s (the anchor of a resumed run)."""
    twin = SAC(agent.obs_dim, agent.act_dim, agent.config, agent.action_low.numpy(), agent.action_high.numpy())
    try:
        load(checkpoint, twin, ("actor",))
    except (OSError, ValueError) as err:
        raise ValueError(f"transfer.actor_anchor: the anchor is the source's actor, and {checkpoint} does not give "
                         f"it ({str(err).splitlines()[0]}); put the source back or set transfer.actor_anchor=0") from None
    return twin.actor


def source_replay_path(checkpoint: Path) -> Path:
    """Where a source checkpoint's run keeps its replay buffer (saved with save_replay=true)."""
    return checkpoint.parent / "replay.pt"


def missing_replay(checkpoint: Path) -> str:
    return (f"transfer.replay=true needs the source run's replay buffer, {source_replay_path(checkpoint)}, which does "
            "not exist; train the source with save_replay=true, or set transfer.replay=false")


def load_source_replay(checkpoint: str | Path, device: torch.device | str,
                       relabel: Callable[[np.ndarray, np.ndarray], np.ndarray] | None, seed: int) -> ReplayBuffer:
    """The source run's replay buffer as a fixed buffer of its own, rewards recomputed by ``relabel`` (this
    run's reward as a function of (obs, next_obs)) where the source was paid otherwise."""
    path = source_replay_path(Path(checkpoint))
    if not path.is_file():
        raise ValueError(missing_replay(Path(checkpoint)))
    try:
        state = read_replay_state(path)
    except ValueError as err:
        raise ValueError(f"{err}; retrain the source with save_replay=true, or set transfer.replay=false") from None
    size = int(state["size"])
    if size == 0:
        raise ValueError(f"{path} holds no transitions; set transfer.replay=false")
    obs_dim, act_dim = state["obs"].shape[1], state["actions"].shape[1]
    buffer = ReplayBuffer(size, obs_dim, act_dim, device, seed=seed)  # its dones come with the state
    buffer.load_state_dict(state)
    if relabel is not None:
        if state.get("n_step", 1) > 1:
            try:
                rewards = relabel_n_step(state, relabel)
            except ValueError as err:
                raise ValueError(f"{path}: {err}; set transfer.replay=false") from None
        else:
            rewards = relabel(buffer.obs.cpu().numpy(), buffer.next_obs.cpu().numpy())
        buffer.rewards[:] = torch.as_tensor(rewards, dtype=torch.float32, device=buffer.device)
    return buffer


def relabel_n_step(state: dict, relabel: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> np.ndarray:
    """The n-step returns of a saved buffer (ReplayBuffer.state_dict) under another reward, in its row order.

    A row holds s_t, a_t, the return over its k steps and s_(t+k), not the steps between; but rows are stored
    in the order their episodes ran (k < n only at an episode's end, the last row with k = 1), so s_(t+1)
    is the next row's observation, or the waiting window's after the newest row, and each step's reward can
    be recomputed from the observations. Checked: every row's s_(t+k) must be the observation k rows on.
    """
    n, gamma = int(state["n_step"]), float(state["gamma"])
    size, pos, capacity = int(state["size"]), int(state["pos"]), int(state["capacity"])
    order = np.r_[pos:size, 0:pos] if size == capacity else np.arange(size)  # oldest first
    obs, next_obs, dones = (state[name].numpy()[order] for name in ("obs", "next_obs", "dones"))
    if np.any(dones >= 1.0):
        raise ValueError("its n-step rows hold terminal transitions, whose step count cannot be read back")
    steps = np.rint(np.log1p(-dones) / np.log(gamma)).astype(int) + 1  # dones = 1 - gamma^(k - 1)
    # The observations that follow the rows: theirs, then those of the transitions still waiting in the window
    # (a run stopped mid-episode) and the last of those's next observation.
    window = state.get("window") or {}
    waiting = [window[k].numpy() for k in ("obs", "next_obs")] if len(window.get("obs", ())) else [obs[:0]] * 2
    later = np.concatenate([obs, waiting[0], waiting[1][-1:]])
    # s_(t+k) is the observation k rows on, or, where the episode ended at the row k - 1 on, that row's s'
    # (so a buffer whose newest row ended an episode, its window empty, needs nothing after it).
    last = np.arange(size) + steps - 1
    ends = (last < size) & (steps[np.minimum(last, size - 1)] == 1)
    if np.any(~ends & (last + 1 >= len(later))):
        raise ValueError("its newest rows need steps that are not in it, so their steps cannot be recovered")
    reached = np.where(ends[:, None], next_obs[np.minimum(last, size - 1)], later[np.minimum(last + 1, len(later) - 1)])
    if not np.array_equal(reached, next_obs):
        raise ValueError("its rows are not in the order their episodes ran, so their steps cannot be recovered")
    # Each step's reward, the waiting ones included: a row's s_(t+1) is the next row's (its own s' at k = 1).
    row_next = np.where((steps == 1)[:, None], next_obs, later[np.minimum(np.arange(size) + 1, len(later) - 1)])
    step_rewards = np.asarray(relabel(np.concatenate([obs, waiting[0]]), np.concatenate([row_next, waiting[1]])),
                              dtype=np.float64)
    returns = np.zeros(size)
    for j in range(n):  # row i's return: sum over j < k_i of gamma^j r_(i + j)
        use = j < steps
        returns[use] += gamma ** j * step_rewards[np.arange(size)[use] + j]
    out = np.empty(size)
    out[order] = returns
    return out
