"""Evaluation: the deterministic policy over fixed evaluation seeds, the same for every method.

Episode k starts from `env.reset(seed=seed + k)`, so two methods evaluated with the same seed see the same
blocks, goals and masses. On a task with nothing random (the fixed task) every episode would be the same;
`initial_joint_noise` then perturbs the start pose (uniform, in rad, drawn from the episode's seed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from trifinger_mj.env import TriFingerEnv
from trifinger_mj.sim import REST_JOINT_POSITIONS

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class EvalConfig:
    every: int = 10_000  # env steps between evaluations during training; 0: only at the end
    episodes: int = 10
    seed: int = 10_000
    initial_joint_noise: float = 0.0  # rad

    def __post_init__(self) -> None:
        if self.every < 0:
            raise ValueError(f"eval.every={self.every!r} must be >= 0 (0: evaluate only at the end)")
        if self.episodes < 1:
            raise ValueError(f"eval.episodes={self.episodes!r} must be at least 1")
        if self.initial_joint_noise < 0:
            raise ValueError(f"eval.initial_joint_noise={self.initial_joint_noise!r} must be >= 0")


def run_episodes(policy: Policy, env: TriFingerEnv, episodes: int, seed: int,
                 initial_joint_noise: float = 0.0) -> list[dict[str, float]]:
    """One row per episode: return, last-step and mean fractional success, success, last-step IoU."""
    rows = []
    for k in range(episodes):
        options = None
        if initial_joint_noise > 0:
            noise = np.random.default_rng(seed + k).uniform(-initial_joint_noise, initial_joint_noise, 9)
            options = {"interventions": {"joint_positions": REST_JOINT_POSITIONS + noise}}
        obs, info = env.reset(seed=seed + k, options=options)
        total, fractional_sum, steps, done = 0.0, 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            total += reward
            fractional_sum += info["fractional_success"]
            steps += 1
            done = terminated or truncated
        rows.append({
            "episode": k,
            "seed": seed + k,
            "return": total,
            "fractional_success": info["fractional_success"],
            "mean_fractional_success": fractional_sum / steps,
            "success": float(info["success"]),
            "iou": info["iou"],
        })
    return rows


def summarize(rows: list[dict[str, float]]) -> dict[str, float]:
    """Mean and standard deviation over episodes of every per-episode measure."""
    summary: dict[str, float] = {"episodes": float(len(rows))}
    for key in ("return", "fractional_success", "mean_fractional_success", "success", "iou"):
        values = np.array([row[key] for row in rows], dtype=float)
        summary[f"{key}_mean"] = float(values.mean())
        summary[f"{key}_std"] = float(values.std())
    return summary
