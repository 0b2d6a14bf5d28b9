"""A short rollout with a summary: python -m trifinger_mj.demo [--env TriFingerPushSize-v0] [--frame out.png]

Runs episodes of uniform random actions and prints per-episode return and success, plus the simulation speed.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import trifinger_mj  # noqa: F401  (registers the envs)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.demo", description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="TriFingerPush-v0", help="a registered env id")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frame", help="save the last frame of the first episode as PNG here")
    args = parser.parse_args(argv)

    env = gym.make(args.env, render_mode="rgb_array" if args.frame else None)
    rng = np.random.default_rng(args.seed)
    print(f"{args.env}: {args.episodes} episode(s) of {env.unwrapped.max_episode_steps} steps, uniform random actions")
    steps, start = 0, time.perf_counter()
    for episode in range(args.episodes):
        observation, info = env.reset(seed=args.seed + episode)
        episode_return, done, t = 0.0, False, 0
        while not done:
            observation, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 9).astype(np.float32))
            episode_return += reward
            done, t = terminated or truncated, t + 1
        steps += t
        sim = env.unwrapped.sim
        print(
            f"  episode {episode}: return {episode_return:8.2f}  last-step fractional success "
            f"{info['fractional_success']:.3f}  block size {np.round(sim.block_size, 3)} mass {sim.block_mass:.3f} kg"
        )
        if args.frame and episode == 0:
            import matplotlib.pyplot as plt

            plt.imsave(args.frame, env.render())
            print(f"  saved {args.frame}")
    elapsed = time.perf_counter() - start
    print(f"{steps} env steps in {elapsed:.2f} s: {steps / elapsed:.0f} steps/s (rendering included if --frame)")
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
