"""Scripted demonstrations in a learner's replay: episodes of a scripted policy (trifinger_mj/scripted.py) on
the run's own task and reward, kept in a buffer of their own and sampled beside the learner's transitions
(`MixedReplay`, as a transfer source's buffer is: RLPD's symmetric sampling at fraction 0.5).

They are made again, identically, when a run resumes (same seed, same episodes), so checkpoints hold only
their sampler's position. The scripts read the simulator's state and are written for a block that stays
where the fixed task puts it, so demonstrations exist for the grasp task and the fixed push only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from trifinger_mj.agent import ReplayBuffer
from trifinger_mj.checks import check, non_negative_int
from trifinger_mj.env import TriFingerEnv
from trifinger_mj.evaluation import grasp_succeeded, noisy_start, reset_from
from trifinger_mj.scripted import ScriptedGrasp, ScriptedPush
from trifinger_mj.task import GraspTask

# The stage distributions a script is written for (the fixed task's block and goal; its jittered start).
SCRIPTED_DISTRIBUTIONS = ("paper_fixed", "paper_fixed_jitter")


@dataclass(frozen=True)
class DemoConfig:
    episodes: int = 0  # scripted episodes in the demonstration buffer (0: none)
    fraction: float | None = 0.5  # share of every batch from it; None: uniform over both buffers
    joint_noise: float = 0.02  # rad, uniform per joint: each episode's start pose (the evaluation's noise)
    clone_weight: float = 0.0  # behaviour cloning of them in the actor's loss, x mean|Q| (0: none; SAC.set_cloning)

    def __post_init__(self) -> None:
        check("demos.", [
            ("episodes", non_negative_int, "a non-negative integer number of episodes (0: no demonstrations)"),
            ("fraction", lambda v: v is None or (isinstance(v, float) and 0.0 < v < 1.0),
             "null (uniform over both buffers) or a number with 0 < fraction < 1"),
            ("joint_noise", lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < 1,
             "a start-pose noise in rad, 0 <= joint_noise < 1"),
            ("clone_weight", lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < float("inf"),
             "a non-negative number (0: no cloning)"),
        ], lambda name: getattr(self, name))
        if self.clone_weight and self.fraction is None:
            raise ValueError(f"demos.clone_weight={self.clone_weight} clones the demonstration rows of every batch, "
                             "which needs a fixed demos.fraction (e.g. 0.5), not null")


def scripted_policy(env: TriFingerEnv) -> ScriptedGrasp | ScriptedPush:
    """The script for `env`'s task: the still grasp on the grasp task, the push on a push task."""
    return ScriptedGrasp(env) if isinstance(env.task, GraspTask) else ScriptedPush(env)


def demonstration_buffer(config: DemoConfig, env: TriFingerEnv, buffer: ReplayBuffer, seed: int) -> dict[str, Any]:
    """`config.episodes` scripted episodes on `env` into `buffer` (empty, made like the learner's, so that
    time-outs and n-step returns are stored alike); episode k resets with seed `seed + k`. Returns what
    the demonstrations scored: mean return, and for the grasp task the share that ends in a grasp."""
    if len(buffer):
        raise ValueError(f"demonstration_buffer needs an empty buffer, got one with {len(buffer)} transitions")
    policy = scripted_policy(env)
    returns, grasps = [], []
    for k in range(config.episodes):
        obs, _ = reset_from(env, seed + k, noisy_start(seed + k, config.joint_noise))
        total, done = 0.0, False
        while not done:
            action = policy(obs)
            next_obs, reward, terminated, truncated, info = env.step(action)
            buffer.add(obs, action, reward, next_obs, terminated, truncated)
            obs, total, done = next_obs, total + reward, terminated or truncated
        returns.append(total)
        if "tips_on_block" in info:
            grasps.append(grasp_succeeded(info))
    scores: dict[str, Any] = {"episodes": config.episodes, "transitions": len(buffer),
                              "return_mean": float(np.mean(returns))}
    if grasps:
        scores["grasp_success_mean"] = float(np.mean(grasps))
    return scores


def seed_of_demonstrations(run_seed: int) -> int:
    """The first demonstration episode's seed: apart from the run's env stream and the evaluation seeds."""
    return int(np.random.SeedSequence([run_seed, 3]).generate_state(1)[0] % 1_000_000) + 1_000_000


def make_demonstrations(config: DemoConfig, env: TriFingerEnv, like: ReplayBuffer, run_seed: int) -> tuple[ReplayBuffer, dict[str, Any]]:
    """A buffer of `config.episodes` demonstrations, stored as `like` stores (device, n-step, time-outs)."""
    steps = config.episodes * env.max_episode_steps
    buffer = ReplayBuffer(steps, like.obs.shape[1], like.actions.shape[1], like.device, like.timeout_as_terminal,
                          seed=int(np.random.SeedSequence([run_seed, 4]).generate_state(1)[0]), n_step=like.n_step,
                          gamma=like.gamma)
    scores = demonstration_buffer(config, env, buffer, seed_of_demonstrations(run_seed))
    return buffer, scores

