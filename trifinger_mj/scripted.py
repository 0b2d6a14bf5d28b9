"""python -m trifinger_mj.scripted [--task push|grasp] [--speed 0.1] [--episodes 100] [--joint-noise 0.02]

Scripted policies, not learners: references for what the simulated robot can do, and for what a reward
pays. The push: two fingertips go behind the block, come down, and push it along the line to the goal at a
set speed, slowing to stop at the goal; the third finger stays home (docs/learning.md compares it with the
learned strikes). The grasp: each fingertip goes to a stand-off point outside the centre of the block face
that faces it, then in to the face (or a set gap from it), and holds there, so the block stays where it is
(docs/transfer.md scores it with Eqn 3 beside the learned grasp sources). Joint targets come from
damped-least-squares inverse kinematics on the fingertip sites, rate-limited so that the motors stay off
their torque limits. Both read the simulator's state directly, so they are privileged, and both are written
for the fixed task (no yaw to correct).
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

from trifinger_mj.env import TriFingerEnv
from trifinger_mj.evaluation import run_episodes, summarize
from trifinger_mj.sim import FINGER_ANGLES, REST_JOINT_POSITIONS, TriFingerSim, joint_targets_to_normalized
from trifinger_mj.task import TOUCH_DISTANCE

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
GRASP_APPROACH_SECONDS = 0.2  # fingertips towards their stand-off points (the rate limit sets the pace)
GRASP_CLOSE_SECONDS = 0.1  # then in to the faces
STAND_OFF = 0.03  # m outside the face, along its normal, while approaching
TIP_RADIUS = 0.0095  # m, the fingertip sphere


def _ik_step(sim: TriFingerSim, jacobian: np.ndarray, site: int, finger: int, goal: np.ndarray, targets: np.ndarray) -> None:
    """Move finger `finger`'s joint targets one rate-limited damped-least-squares step towards `goal`."""
    joints = slice(3 * finger, 3 * finger + 3)
    mujoco.mj_jacSite(sim.model, sim.data, jacobian, None, site)
    j = jacobian[:, joints]
    error = goal - sim.fingertip_positions[finger]
    step = j.T @ np.linalg.solve(j @ j.T + DAMPING * np.eye(3), error)
    q = sim.joint_positions[joints]
    # Half of the previous target's lead is kept: it holds the fingertip against gravity and the block.
    lead = targets[joints] - q
    targets[joints] = q + np.clip(step, -MAX_JOINT_STEP, MAX_JOINT_STEP) + 0.5 * lead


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
            _ik_step(sim, self._jacobian, self._tips[finger], finger, self._tip_goal(offset, time), self._targets)
        return joint_targets_to_normalized(self._targets)


class ScriptedGrasp:
    """A still grasp for a `TriFingerEnv`: every fingertip `gap` m from the block face that faces it."""

    def __init__(self, env: TriFingerEnv, gap: float = 0.0) -> None:
        if not 0 <= gap <= TOUCH_DISTANCE - TIP_RADIUS:
            raise ValueError(f"gap must be within [0, {TOUCH_DISTANCE - TIP_RADIUS:.4f}] m (a fingertip that "
                             f"touches the block by GraspTask.measures), got {gap}")
        self.env, self.gap = env, gap
        self._jacobian = np.zeros((3, env.sim.model.nv))
        self._tips = [env.sim.model.site(f"fingertip_{a}").id for a in FINGER_ANGLES]

    def _plan(self) -> None:
        """At an episode's first step: for each fingertip, the centre of the side face nearest its direction
        from the block (the point of that face nearest the block's centre, which Eqn 3's distance pays for)."""
        sim = self.env.sim
        centre, rotation, half = sim.block_position.copy(), sim.block_rotation.copy(), sim.block_size / 2
        self._faces, self._normals = [], []
        for tip in sim.fingertip_positions:
            direction = rotation.T @ (tip - centre)
            axis = int(np.argmax(np.abs(direction[:2])))
            normal = np.zeros(3)
            normal[axis] = np.sign(direction[axis])
            self._faces.append(centre + rotation @ (normal * half[axis]))
            self._normals.append(rotation @ normal)
        self._targets = sim.joint_positions.copy()

    def _tip_goal(self, finger: int, time: float) -> np.ndarray:
        """Where fingertip `finger` should be `time` s into the episode: out at the stand-off, then in."""
        closing = np.clip((time - GRASP_APPROACH_SECONDS) / GRASP_CLOSE_SECONDS, 0.0, 1.0)
        clearance = TIP_RADIUS + self.gap + (1.0 - closing) * STAND_OFF
        return self._faces[finger] + clearance * self._normals[finger]

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        sim = self.env.sim
        if sim.data.time == 0.0:
            self._plan()
        for finger in range(3):
            _ik_step(sim, self._jacobian, self._tips[finger], finger, self._tip_goal(finger, sim.data.time),
                     self._targets)
        return joint_targets_to_normalized(self._targets)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.scripted", description=__doc__.split("\n")[2])
    parser.add_argument("--task", choices=("push", "grasp"), default="push")
    parser.add_argument("--speed", type=float, default=0.1, help="push speed in m/s (default 0.1)")
    parser.add_argument("--gap", type=float, default=0.0, help="grasp: fingertip to face, m (default 0)")
    parser.add_argument("--reward", default="paper", help="grasp: the reward preset that scores it (default paper)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=20_000, help="first episode's seed (default 20000)")
    parser.add_argument("--joint-noise", type=float, default=0.02, help="start-pose noise in rad (default 0.02)")
    parser.add_argument("--episode-seconds", type=float, default=5.0, help="the quickstart's 5 s by default")
    args = parser.parse_args(argv)
    if args.speed <= 0 or args.episodes < 1 or args.joint_noise < 0 or args.episode_seconds <= 0:
        parser.error(f"need --speed > 0, --episodes >= 1, --joint-noise >= 0 and --episode-seconds > 0; got "
                     f"{args.speed}, {args.episodes}, {args.joint_noise}, {args.episode_seconds}")
    try:
        if args.task == "push":
            env = TriFingerEnv(task="push", reward="paper", intervention_space="paper",
                               episode_seconds=args.episode_seconds)
            policy = ScriptedPush(env, args.speed)
        else:  # the grasp sources' task: the fixed push's start (conf/task/grasp.yaml)
            env = TriFingerEnv(task="grasp", reward=args.reward, intervention_space="paper",
                               distribution="paper_fixed", episode_seconds=args.episode_seconds)
            policy = ScriptedGrasp(env, args.gap)
    except ValueError as error:
        parser.error(str(error))
    r = summarize(run_episodes(policy, env, args.episodes, args.seed, args.joint_noise))
    start = f"{args.episodes} episodes from seed {args.seed}, start-pose noise {args.joint_noise:g} rad"
    if args.task == "push":
        print(f"scripted push at {args.speed:g} m/s, fixed task, {start}: fractional success "
              f"{r['fractional_success_mean']:.3f} +- {r['fractional_success_std']:.3f} (episode mean "
              f"{r['mean_fractional_success_mean']:.3f}), success rate {r['success_mean']:.2f}, return "
              f"{r['return_mean']:.1f}")
    else:
        print(f"scripted still grasp, gap {args.gap * 1000:g} mm, {start}: grasp success "
              f"{r['grasp_success_mean']:.2f}, {r['tips_on_block_mean']:.2f} fingertips on the block at the end, all three on it "
              f"{r['enclosed_share_mean']:.0%} of the steps, block moved {100 * r['block_displacement_mean']:.2f} cm "
              f"(path {100 * r['block_path_mean']:.2f} cm); {args.reward} reward: return {r['return_mean']:.2f} = "
              f"distance {r['return_distance_mean']:.2f} + block motion {r['return_block_motion_mean']:.3f} + "
              f"approach {r['return_approach_mean']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
