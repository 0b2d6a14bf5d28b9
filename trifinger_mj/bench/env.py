"""Simulation speed: env steps/s with random actions and resets, raw mj_step/s, time outside MuJoCo.

    python -m trifinger_mj.bench env [--steps 20000] [--skip-frames 10,3]

MuJoCo's own step timer (mjTIMER_STEP) gives the time spent inside mj_step during the env run, and the
mj_kinematics call that brings positions up to date after each step is timed beside it (MuJoCo keeps no
timer for it), so the share outside MuJoCo comes from the same run. CausalWorld's figures are the
spec's measurements on this machine (it is not installed here).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import mujoco
import numpy as np
import torch

import trifinger_mj  # noqa: F401  (registers the envs)
from trifinger_mj.bench.train import PartTimer
from trifinger_mj.sim import TriFingerSim

CAUSALWORLD_STEPS_PER_S = {10: 285.0, 3: 650.0}  # spec: measured on this machine
CAUSALWORLD_RESET_MS = 48.0
_STEP_TIMER = int(mujoco.mjtTimer.mjTIMER_STEP)


def env_run(env_id: str, skip_frame: int, steps: int, seed: int = 0) -> dict[str, float]:
    """Step `env_id` with uniform random actions, resetting at every episode end (resets timed in)."""
    env = gym.make(env_id, skip_frame=skip_frame)
    data = env.unwrapped.sim.data
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, 9)).astype(np.float32)
    env.reset(seed=seed)
    in_mujoco = 0.0
    resets = 0
    reset_time = 0.0
    timer = PartTimer()
    with timer.patched([(mujoco, "mj_kinematics", "kinematics")]):  # the sim calls it as mujoco.mj_kinematics
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                in_mujoco += data.timer[_STEP_TIMER].duration  # reset clears the timers
                t = time.perf_counter()
                env.reset()
                reset_time += time.perf_counter() - t
                resets += 1
        in_mujoco += data.timer[_STEP_TIMER].duration + timer.seconds["kinematics"]
        elapsed = time.perf_counter() - start
    env.close()
    return {
        "steps_per_s": steps / elapsed,
        "outside_mujoco": 1.0 - in_mujoco / elapsed,
        "reset_ms": 1e3 * reset_time / max(resets, 1),
    }


def raw_run(skip_frame: int, steps: int, seed: int = 0) -> float:
    """mj_step/s of the same model under the same kind of random targets, without the env around it."""
    sim = TriFingerSim(skip_frame)
    episode = int(round(10.0 / sim.control_dt))
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, 9))
    start = time.perf_counter()
    for k, action in enumerate(actions):
        if k % episode == 0:
            sim.reset()
        sim.step(action)
    return steps * skip_frame / (time.perf_counter() - start)


def reset_run(env_id: str, resets: int = 500) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(resets):
        env.reset()
    return 1e3 * (time.perf_counter() - start) / resets


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.bench env", description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=20000, help="env steps per measurement")
    parser.add_argument("--skip-frames", default="10,3", help="comma-separated skip_frame values")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    skip_frames = [int(s) for s in args.skip_frames.split(",")]

    print(f"MuJoCo {mujoco.__version__}, {args.steps} env steps per run, random actions, resets included")
    print(f"{'skip_frame':>10} {'env steps/s':>12} {'raw mj_step/s':>14} {'outside MuJoCo':>15} {'vs CausalWorld':>15}")
    for skip in skip_frames:
        run = env_run("TriFingerPush-v0", skip, args.steps)
        raw = raw_run(skip, args.steps)
        reference = CAUSALWORLD_STEPS_PER_S.get(skip)
        ratio = f"{run['steps_per_s'] / reference:.1f}x" if reference else "n/a"
        print(f"{skip:>10} {run['steps_per_s']:>12.0f} {raw:>14.0f} {run['outside_mujoco']:>14.1%} {ratio:>15}")
    for env_id in ("TriFingerPush-v0", "TriFingerPushSize-v0"):
        ms = reset_run(env_id)
        print(f"reset {env_id}: {ms:.3f} ms ({CAUSALWORLD_RESET_MS / ms:.0f}x faster than CausalWorld's {CAUSALWORLD_RESET_MS:.0f} ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
