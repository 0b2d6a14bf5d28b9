"""Evaluation: the deterministic policy over fixed evaluation seeds, the same for every method.

Episode k starts from `env.reset(seed=seed + k)`, so two methods evaluated with the same seed see the same
blocks, goals and masses. On a task with nothing random (the fixed task) every episode would be the same;
`initial_joint_noise` then perturbs the start pose (uniform, in rad, drawn from the episode's seed).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Callable, Mapping

import numpy as np

from trifinger_mj.checks import check, is_finite, non_negative_int, positive_int
from trifinger_mj.env import TriFingerEnv
from trifinger_mj.sim import REST_JOINT_POSITIONS
from trifinger_mj.task import GRASP_MAX_DISPLACEMENT, LIFT_HEIGHT, GraspReward, goal_distance, relative_angle

Policy = Callable[[np.ndarray], np.ndarray]
GRASP_TERMS = tuple(f.name for f in fields(GraspReward))  # Eqn 3's terms, each summed over an episode
GRASP_MEASURES = ("grasp_success", "tips_on_block", "enclosed_share", "lift_seconds", "lift_max", "block_displacement",
                  "block_path", *(f"return_{term}" for term in GRASP_TERMS))


@dataclass(frozen=True)
class EvalConfig:
    every: int = 10_000  # env steps between evaluations during training; 0: only at the end
    episodes: int = 10
    seed: int = 10_000
    initial_joint_noise: float = 0.0  # rad

    def __post_init__(self) -> None:
        check("eval.", [
            ("every", non_negative_int, "a non-negative integer number of env steps (0: evaluate only at the end)"),
            ("episodes", positive_int, "a positive integer"),
            ("seed", non_negative_int, "a non-negative integer"),
            ("initial_joint_noise", lambda v: is_finite(v) and v >= 0, "a finite number of rad, >= 0"),
        ], lambda name: getattr(self, name))


# Called after the reset (step 0) and after every step with (episode index, step): e.g. to render a video.
StepHook = Callable[[int, int], None]


def grasp_succeeded(info: Mapping[str, Any]) -> bool:
    """A grasp task's last step held a grasp: all three fingertips on the block, which stayed put."""
    return info["tips_on_block"] == 3 and info["block_displacement"] < GRASP_MAX_DISPLACEMENT


def noisy_start(seed: int, initial_joint_noise: float) -> np.ndarray | None:
    """Episode `seed`'s start pose: the rest pose perturbed by up to `initial_joint_noise` rad per joint
    (uniform, drawn from the episode's seed), or None (the task's own start) without noise."""
    if initial_joint_noise <= 0:
        return None
    return REST_JOINT_POSITIONS + np.random.default_rng(seed).uniform(-initial_joint_noise, initial_joint_noise, 9)


def reset_from(env: TriFingerEnv, seed: int, start_pose: np.ndarray | None) -> tuple[np.ndarray, dict]:
    """`env.reset(seed=seed)` with the fingers at `start_pose` (9 joint positions), or the task's own start."""
    options = None if start_pose is None else {"interventions": {"joint_positions": start_pose}}
    return env.reset(seed=seed, options=options)


def run_episodes(policy: Policy, env: TriFingerEnv, episodes: int, seed: int,
                 initial_joint_noise: float = 0.0,
                 trace: list[dict[str, float]] | None = None,
                 on_step: StepHook | None = None) -> list[dict[str, float]]:
    """One row per episode: return, last-step and mean fractional success, success, last-step IoU.

    With a `trace` list, one row per step is appended to it as well (`trace_row`); `on_step` is called after
    the reset and after every step of every episode.
    """
    rows = []
    for k in range(episodes):
        start = noisy_start(seed + k, initial_joint_noise)
        rows.append({"episode": k, "seed": seed + k, **run_episode(policy, env, seed + k, start, trace, k, on_step)})
    return rows


def run_episode(policy: Policy, env: TriFingerEnv, seed: int, start_pose: np.ndarray | None = None,
                trace: list[dict[str, float]] | None = None, episode: int = 0,
                on_step: StepHook | None = None) -> dict[str, float]:
    """One episode from `env.reset(seed=seed)`, with the fingers at `start_pose` (9 joint positions) if given."""
    obs, info = reset_from(env, seed, start_pose)
    total, fractional_sum, steps, done = 0.0, 0.0, 0, False
    enclosed_steps, lifted_steps, lift_max = 0, 0, 0.0  # the grasp task's measures (GraspTask.measures)
    block_path, term_sums = 0.0, {}  # the block's path length and the return of each reward term
    block_before = env.sim.block_position.copy()
    if on_step is not None:
        on_step(episode, 0)
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        fractional_sum += info["fractional_success"]
        steps += 1
        done = terminated or truncated
        if "tips_on_block" in info:
            enclosed_steps += info["tips_on_block"] == 3
            lifted_steps += info["block_lift"] > LIFT_HEIGHT
            lift_max = max(lift_max, info["block_lift"])
            block_path += float(np.linalg.norm(env.sim.block_position - block_before))
            block_before[:] = env.sim.block_position
            for name in GRASP_TERMS:
                term_sums[name] = term_sums.get(name, 0.0) + info[f"reward_{name}"]
        if trace is not None:
            trace.append({"episode": episode, "step": steps, **trace_row(env, steps, reward, info)})
        if on_step is not None:
            on_step(episode, steps)
    row = {
        "return": total,
        "fractional_success": info["fractional_success"],
        "mean_fractional_success": fractional_sum / steps,
        "success": float(info["success"]),
        "iou": info["iou"],
    }
    if "tips_on_block" in info:
        row.update({
            "grasp_success": float(grasp_succeeded(info)),
            "tips_on_block": info["tips_on_block"],  # at the end
            "enclosed_share": enclosed_steps / steps,  # of the steps with all three fingertips on the block
            "lift_seconds": lifted_steps * env.dt,
            "lift_max": lift_max,
            "block_displacement": info["block_displacement"],
            "block_path": block_path,
            **{f"return_{name}": value for name, value in term_sums.items()},
        })
    return row


def start_sensitivity(policy: Policy, env: TriFingerEnv, scales: list[float], episodes: int,
                      seed: int) -> list[dict[str, float | str]]:
    """How much the outcome depends on the start pose, and whether the policy or the physics spreads it.

    A reference episode starts from the rest pose. Then, for each noise scale, `episodes` starts perturbed by
    up to that much per joint (uniform, in rad) run twice: closed loop (the policy acts on what it sees) and
    open loop (the reference episode's actions replayed). Every episode resets with the same `seed`, so block
    and goal are the reference's. Open-loop outcomes that spread as widely as the closed-loop ones mean that
    the physics amplifies the start's difference, not the policy. One row per episode.
    """
    reference_actions: list[np.ndarray] = []

    def recording(obs: np.ndarray) -> np.ndarray:
        reference_actions.append(policy(obs))
        return reference_actions[-1]

    reference = run_episode(recording, env, seed, REST_JOINT_POSITIONS)
    rows: list[dict[str, float | str]] = [{"scale": 0.0, "loop": "reference", "start": 0, **reference}]
    for scale in scales:
        noise = np.random.default_rng(seed)
        for k in range(episodes):
            start = REST_JOINT_POSITIONS + noise.uniform(-scale, scale, 9)
            replay = iter(reference_actions)
            rows.append({"scale": scale, "loop": "closed", "start": k, **run_episode(policy, env, seed, start)})
            rows.append({"scale": scale, "loop": "open", "start": k,
                         **run_episode(lambda obs: next(replay), env, seed, start)})
    return rows


def trace_row(env: TriFingerEnv, steps: int, reward: float, info: dict) -> dict[str, float]:
    """What one step did: time, reward, success, where the block is and how fast it moves, how far the
    nearest fingertip is from it, the share of actuators at their torque limit at the step's end. For
    questions like "when does the block come to rest?"."""
    sim = env.sim
    return {
        "time": steps * env.dt,
        "reward": reward,
        "fractional_success": info["fractional_success"],
        "block_x": float(sim.block_position[0]),
        "block_y": float(sim.block_position[1]),
        "goal_distance": goal_distance(sim),
        "goal_angle": relative_angle(sim),
        "block_speed": float(np.linalg.norm(sim.block_linear_velocity)),
        "nearest_fingertip": float(np.linalg.norm(sim.fingertip_positions - sim.block_position, axis=1).min()),
        "torque_limited": sim.torque_limited_share(),
    }


def episodes_of(trace: list[dict[str, float]]) -> list[list[dict[str, float]]]:
    """A trace's rows grouped by episode, in order."""
    by_episode: dict[float, list[dict[str, float]]] = {}
    for row in trace:
        by_episode.setdefault(row["episode"], []).append(row)
    return list(by_episode.values())


def settle_times(trace: list[dict[str, float]], tolerance: float = 0.01) -> list[float]:
    """Per episode of a trace, the time from which fractional success stays within `tolerance` of its
    last-step value: when the episode's outcome was decided."""
    times = []
    for rows in episodes_of(trace):
        final = rows[-1]["fractional_success"]
        settled = rows[-1]["time"]
        for row in reversed(rows):
            if abs(row["fractional_success"] - final) > tolerance:
                break
            settled = row["time"]
        times.append(settled)
    return times


def summarize(rows: list[dict[str, float]]) -> dict[str, float]:
    """Mean and standard deviation over episodes of every per-episode measure."""
    summary: dict[str, float] = {"episodes": float(len(rows))}
    grasp = [key for key in GRASP_MEASURES if rows and key in rows[0]]
    for key in ("return", "fractional_success", "mean_fractional_success", "success", "iou", *grasp):
        values = np.array([row[key] for row in rows], dtype=float)
        summary[f"{key}_mean"] = float(values.mean())
        summary[f"{key}_std"] = float(values.std())
    return summary
