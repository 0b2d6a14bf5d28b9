"""python -m trifinger_mj.scripted [--speed 0.1] [--episodes 100] [--joint-noise 0.02]

A scripted push, not a learner: a reference for what the simulated robot can do. Two fingertips go behind
the block, come down, and push it along the line to the goal at a set speed, slowing to stop at the goal;
the third finger stays home. Joint targets come from damped-least-squares inverse kinematics on the
fingertip sites, rate-limited so that the motors stay off their torque limits. It reads the simulator's
state directly (block and goal positions), so it is privileged, and it is written for the fixed task (block
face square to the push, no yaw to correct). docs/learning.md compares it with the learned strikes.
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

from trifinger_mj.env import TriFingerEnv
from trifinger_mj.evaluation import run_episodes, summarize
from trifinger_mj.sim import FINGER_ANGLES, REST_JOINT_POSITIONS, joint_targets_to_normalized

APPROACH_SECONDS = 0.6  # fingertips to above the block's back
DESCEND_SECONDS = 0.4  # then down to pushing height
CLEARANCE = 0.03  # m behind the block's back face while approaching
APPROACH_HEIGHT = 0.07  # m above the floor while approaching: clear of the block's top
PUSH_HEIGHT = 0.03  # m above the floor
LATERAL_OFFSET = 0.025  # m either side of the push line: two contacts keep the block from turning
PUSH_START_GAP = 0.012  # m between the block's back face and the fingertip centres when the push starts
TIP_GAP = 0.009  # the same at the end of the push
MAX_JOINT_STEP = 0.03  # rad per control step: keeps each target within the motors' unsaturated range
DAMPING = 1e-4  # of the damped least squares


class ScriptedPush:
    """A policy (observation -> normalized action) for a `TriFingerEnv`; it restarts when the sim does."""

    def __init__(self, env: TriFingerEnv, speed: float = 0.1) -> None:
        if speed <= 0:
            raise ValueError(f"speed must be > 0 m/s, got {speed}")
        self.env, self.speed = env, speed
        self._jacobian = np.zeros((3, env.sim.model.nv))
        self._tips = [env.sim.model.site(f"fingertip_{a}").id for a in FINGER_ANGLES]

    def _plan(self) -> None:
        """At an episode's first step: the push line, and which two fingers push on which side of it."""
        sim = self.env.sim
        self._start = sim.block_position[:2].copy()
        to_goal = sim.goal_position[:2] - self._start
        self._length = float(np.linalg.norm(to_goal))
        self._direction = to_goal / self._length
        self._side = np.array([self._direction[1], -self._direction[0]])  # the push line's right-hand normal
        self._half = float(sim.block_size[1]) / 2  # the fixed task pushes along the block's y extent
        behind = self._start - (self._half + CLEARANCE) * self._direction
        tips = sim.fingertip_positions[:, :2]
        pushers = sorted(np.argsort(np.linalg.norm(tips - behind, axis=1))[:2], key=lambda f: tips[f] @ self._side)
        self._offsets = {int(f): sign * LATERAL_OFFSET for f, sign in zip(pushers, (-1.0, 1.0))}
        self._targets = REST_JOINT_POSITIONS.copy()  # the finger that does not push goes home

    def _tip_goal(self, offset: float, time: float) -> np.ndarray:
        """Where a fingertip `offset` m to the side of the push line should be `time` s into the episode."""
        if time < APPROACH_SECONDS + DESCEND_SECONDS:
            along = -self._half - CLEARANCE
            height = APPROACH_HEIGHT if time < APPROACH_SECONDS else PUSH_HEIGHT
        else:
            pushed = self.speed * (time - APPROACH_SECONDS - DESCEND_SECONDS)
            along = min(-self._half - PUSH_START_GAP + pushed, self._length - self._half - TIP_GAP)
            height = PUSH_HEIGHT
        xy = self._start + along * self._direction + offset * self._side
        return np.array([xy[0], xy[1], height])

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        sim = self.env.sim
        if sim.data.time == 0.0:
            self._plan()
        time = sim.data.time
        for finger, offset in self._offsets.items():
            joints = slice(3 * finger, 3 * finger + 3)
            mujoco.mj_jacSite(sim.model, sim.data, self._jacobian, None, self._tips[finger])
            jacobian = self._jacobian[:, joints]
            error = self._tip_goal(offset, time) - sim.fingertip_positions[finger]
            step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + DAMPING * np.eye(3), error)
            q = sim.joint_positions[joints]
            # Half of the previous target's lead is kept: it holds the fingertip against gravity and the block.
            lead = self._targets[joints] - q
            self._targets[joints] = q + np.clip(step, -MAX_JOINT_STEP, MAX_JOINT_STEP) + 0.5 * lead
        return joint_targets_to_normalized(self._targets)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.scripted", description=__doc__.split("\n")[2])
    parser.add_argument("--speed", type=float, default=0.1, help="push speed in m/s (default 0.1)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=20_000, help="first episode's seed (default 20000)")
    parser.add_argument("--joint-noise", type=float, default=0.02, help="start-pose noise in rad (default 0.02)")
    parser.add_argument("--episode-seconds", type=float, default=5.0, help="the quickstart's 5 s by default")
    args = parser.parse_args(argv)
    if args.speed <= 0 or args.episodes < 1 or args.joint_noise < 0 or args.episode_seconds <= 0:
        parser.error(f"need --speed > 0, --episodes >= 1, --joint-noise >= 0 and --episode-seconds > 0; got "
                     f"{args.speed}, {args.episodes}, {args.joint_noise}, {args.episode_seconds}")
    env = TriFingerEnv(task="push", reward="paper", intervention_space="paper",
                       episode_seconds=args.episode_seconds)
    rows = run_episodes(ScriptedPush(env, args.speed), env, args.episodes, args.seed, args.joint_noise)
    r = summarize(rows)
    print(f"scripted push at {args.speed:g} m/s, fixed task, {args.episodes} episodes from seed {args.seed}, "
          f"start-pose noise {args.joint_noise:g} rad: fractional success {r['fractional_success_mean']:.3f} +- "
          f"{r['fractional_success_std']:.3f} (episode mean {r['mean_fractional_success_mean']:.3f}), success rate "
          f"{r['success_mean']:.2f}, return {r['return_mean']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
