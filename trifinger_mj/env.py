"""Gymnasium environment: the TriFinger pushes (or grasps) a block, with CausalWorld's interventions and clock."""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import gymnasium as gym
import mujoco
import numpy as np

from trifinger_mj import interventions as iv
from trifinger_mj.checks import check, is_bool, is_finite, list_of, optional, positive_int
from trifinger_mj.sim import (
    DEFAULT_BLOCK_FRICTION,
    DEFAULT_FLOOR_FRICTION,
    FLOOR_HEIGHT,
    PHYSICS_DT,
    REST_JOINT_POSITIONS,
    TriFingerSim,
    joint_targets,
)
from trifinger_mj.task import (AABB, SUCCESS_THRESHOLD, GraspReward, GraspTask, Observer, PushReward, aabb, make_task,
                               overlap, reward_from_observations)

CONTEXT_VARIABLES = ("block_mass", "block_friction", "floor_friction")
MAX_RESAMPLES = 10  # CausalWorld retries an infeasible intervention 5 times; samplers here draw up to 10


ACTION_SHAPE = (9,)  # one normalized joint target per joint: 3 fingers x (upper, middle, lower)


def _as_action(action: Any) -> np.ndarray:
    """`action` as a float array of shape (9,), or a ValueError naming the shape expected and the one given."""
    try:
        array = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action {action!r:.200} is not an array of numbers; expected shape {ACTION_SHAPE}, "
                         "one value per joint") from None
    if array.shape != ACTION_SHAPE:
        raise ValueError(f"action has shape {array.shape}; expected shape {ACTION_SHAPE}, one value per joint "
                         "(3 fingers x upper, middle, lower), each in [-1, 1]")
    return array


def _not_finite(action: np.ndarray) -> ValueError:
    return ValueError(f"action {np.asarray(action).tolist()} is not finite (or too large to square); "
                      "actions are 9 finite numbers, clipped to [-1, 1]")


Step = tuple[np.ndarray, float, bool, bool, dict]  # what TriFingerEnv.step returns


class PhysicsError(RuntimeError):
    """The simulation diverged (MuJoCo reset itself) or the block left the arena through the floor."""


class TriFingerEnv(gym.Env):
    """CausalWorld's pushing task on a MuJoCo TriFinger edu.

    Every reset starts from the defaults (CausalWorld's pushing task), applies one draw of `distribution`,
    then `options["interventions"]`. Values are checked against `intervention_space`.

    Args:
        task: "push" or "grasp" (the paper's pre-training task, Eqn 3).
        reward: a preset of the task's reward or its weights: push "paper" (Eqn 2), "causalworld",
            "causalworld_sac" or PushReward; grasp "paper" (Eqn 3), "still_10x", "still_100x" or GraspReward.
        skip_frame: physics steps (4 ms each) per env step; 10 gives CausalWorld's 25 Hz.
        episode_seconds: simulated seconds per episode (10 in CausalWorld).
        max_target_step: if set, each joint target moves at most this many rad per env step (not
            CausalWorld's interface: it bounds how fast the joints swing; docs/learning.md).
        intervention_space: "A", "B", "A_B", "paper" or a mapping of variable -> [low, high].
        distribution: sampled at every reset; a name from assets/spaces.yaml, a mapping, or None (defaults only).
        observe_context: hidden variables appended to the observation (context-aware), e.g. ("block_mass",).
        tie_goal_size: the goal silhouette follows the block's size.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        task: str = "push",
        reward: str | PushReward | GraspReward | None = None,
        skip_frame: int = 10,
        episode_seconds: float = 10.0,
        max_target_step: float | None = None,
        intervention_space: str | Mapping[str, Any] = "A_B",
        distribution: str | Mapping[str, Any] | None = None,
        observe_context: Sequence[str] = (),
        tie_goal_size: bool = True,
        render_mode: str | None = None,
        width: int = 256,
        height: int = 256,
        camera: str = "perspective",
    ) -> None:
        arguments = locals()
        step = skip_frame * PHYSICS_DT if positive_int(skip_frame) else PHYSICS_DT  # s per env step
        check("", [  # task, reward, intervention_space and distribution are checked where they are read
            ("skip_frame", positive_int, "a positive integer (physics steps of 4 ms per env step)"),
            ("episode_seconds", is_finite, "a finite number of seconds"),
            ("episode_seconds", lambda v: v > 0, "positive"),
            ("episode_seconds", lambda v: round(v / step) >= 1,
             f"at least one env step ({step:g} s at skip_frame={skip_frame!r})"),
            ("max_target_step", optional(lambda v: is_finite(v) and v > 0),
             "positive (rad per env step) and finite, or None"),
            ("observe_context", list_of(lambda v: isinstance(v, str)), f"a list of names from {list(CONTEXT_VARIABLES)}"),
            ("tie_goal_size", is_bool, "True or False"),
            ("render_mode", lambda v: v in (None, "rgb_array"), "None or 'rgb_array'"),
            ("width", positive_int, "a positive integer (pixels)"),
            ("height", positive_int, "a positive integer (pixels)"),
            ("camera", lambda v: isinstance(v, str), "a camera name"),
        ], arguments.__getitem__, "{name} must be {allowed}, got {value!r}")
        unknown = [name for name in observe_context if name not in CONTEXT_VARIABLES]
        if unknown:
            raise ValueError(f"observe_context: unknown {unknown}; allowed: {list(CONTEXT_VARIABLES)}")
        self.task = make_task(task, reward)
        self._grasp = isinstance(self.task, GraspTask)  # its measures go into every step's info
        self.sim = TriFingerSim(skip_frame, max_target_step=max_target_step)
        self.space = iv.as_space(intervention_space, "space")
        self.tie_goal_size = tie_goal_size
        self.set_distribution(distribution)
        self.dt = self.sim.control_dt
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.dt}  # 25 at skip_frame 10
        self.episode_seconds = float(episode_seconds)
        self.max_episode_steps = int(round(episode_seconds / self.dt))

        context = []
        for name in observe_context:
            bounds = self.space.get(name, iv.Range(np.zeros(1), np.zeros(1)))
            context.append((name, float(bounds.low[0]), float(bounds.high[0])))
        self._observer = Observer(self.episode_seconds, context)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self._observer.size,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, ACTION_SHAPE, np.float32)

        self.render_mode = render_mode
        self._render_size = (height, width)
        self._camera = camera
        self._renderer: mujoco.Renderer | None = None
        self._steps = 0
        self._goal_aabb = self._compute_goal_aabb()
        self._defaults = {name: r.low for name, r in iv.distribution("causalworld_default").items()}
        self._defaults["block_friction"] = np.array([DEFAULT_BLOCK_FRICTION])
        self._defaults["floor_friction"] = np.array([DEFAULT_FLOOR_FRICTION])
        self._defaults["joint_positions"] = REST_JOINT_POSITIONS
        if not tie_goal_size:  # an untied goal has a size of its own, back to the default at every reset
            self._defaults["goal_size"] = self._defaults["block_size"]

    # ---------------------------------------------------------------------------------------- API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"interventions"}
        if unknown:
            raise ValueError(f"reset options: unknown keys {sorted(unknown)}; allowed: ['interventions']")
        requested = iv.validate(options.get("interventions", {}), self.space, self.tie_goal_size)
        snapshot = self.sim.snapshot()
        for attempt in range(MAX_RESAMPLES):
            drawn = iv.sample(self.distribution, self.np_random)
            if self.tie_goal_size:
                drawn.pop("goal_size", None)  # the goal follows the drawn block
            values = {**self._defaults, **drawn, **requested}
            if "goal_position" in requested or "goal_position" in drawn:
                # The goal's height is known now: check its z against it (state still untouched).
                values = iv.resting_goal(values, self.space, self.sim.goal_size[2], self.tie_goal_size)
            self.sim.reset()
            iv.apply(self.sim, values, self.tie_goal_size)
            self._goal_aabb = self._compute_goal_aabb()
            problem = iv.infeasibility(self.sim, self._goal_aabb)
            if problem is None:
                break
            if not self.distribution or set(self.distribution) <= set(requested):
                break  # nothing random to redraw: the requested values themselves are infeasible
        if problem is not None:
            self.sim.restore(snapshot)
            self._goal_aabb = self._compute_goal_aabb()
            raise iv.InfeasibleInterventionError(f"reset: {problem} (after {attempt + 1} draw(s))")
        self._steps = 0
        self.task.reset(self.sim)
        fractional, iou = overlap(self._block_aabb(), self._goal_aabb)
        info = {"fractional_success": fractional, "iou": iou, "success": fractional > SUCCESS_THRESHOLD}
        return self._observer(self.sim, self.episode_seconds), info

    def step(self, action: np.ndarray) -> Step:
        # Exactly 9 values: numpy would broadcast a scalar or a one-element action to all joints. A type and
        # a tuple comparison on the hot path; lists, tensors and wrong shapes go through _as_action.
        if type(action) is not np.ndarray or action.shape != ACTION_SHAPE:
            action = _as_action(action)
        # MuJoCo would zero the controls with only a warning. One dot product is the cheapest check (a
        # third of np.isfinite(...).all()'s cost per step); it also refuses values whose square overflows.
        try:
            finite = math.isfinite(np.dot(action, action))
        except (ValueError, TypeError):  # an array of shape (9,) that holds no numbers (dtype object)
            raise ValueError(f"action {action.tolist()!r} is not numeric; actions are 9 finite numbers") from None
        if not finite:
            raise _not_finite(action)
        self.sim.step(action)
        return self._after_physics()

    def _after_physics(self) -> Step:
        """The rest of `step` once the physics has run: clock, checks, success, reward, observation, info."""
        self._steps += 1
        self._check_physics()
        fractional, iou = overlap(self._block_aabb(), self._goal_aabb)
        reward, terms = self.task.reward(self.sim, fractional, iou, self.dt)
        observation = self._observer(self.sim, self.episode_seconds - self._steps * self.dt)
        info = {"fractional_success": fractional, "iou": iou, "success": fractional > SUCCESS_THRESHOLD}
        for name, value in terms.items():
            info[f"reward_{name}"] = value
        if self._grasp:
            info.update(self.task.measures(self.sim))
        return observation, reward, False, self._steps >= self.max_episode_steps, info

    def rewards_of(self, obs: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
        """What this env's reward pays for each transition obs -> next_obs ([N, obs_dim]), from the
        observations alone (relabels a transfer source's replay buffer: task.reward_from_observations)."""
        return reward_from_observations(self.task, self._observer, obs, next_obs, self.dt)

    def do_intervention(self, values: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """Apply interventions now, mid-episode. Invalid values raise ValueError and change nothing.

        As in CausalWorld, the reward's "previous" values are not reset. Returns the validated values.
        """
        checked = iv.validate(values, self.space, self.tie_goal_size)
        checked = iv.resting_goal(checked, self.space, self.sim.goal_size[2], self.tie_goal_size)
        snapshot = self.sim.snapshot()
        iv.apply(self.sim, checked, self.tie_goal_size)
        goal_aabb = self._compute_goal_aabb()
        problem = iv.infeasibility(self.sim, goal_aabb)
        if problem is not None:
            self.sim.restore(snapshot)
            raise iv.InfeasibleInterventionError(f"intervention {sorted(checked)} rejected: {problem}")
        self._goal_aabb = goal_aabb
        return checked

    def set_distribution(self, distribution: str | Mapping[str, Any] | None) -> None:
        """Draw the following resets from `distribution` (a curriculum stage); checked against the space."""
        dist = iv.as_space(distribution, "distribution") if distribution is not None else {}
        dist = iv.resting_distribution(dist, self.space, self.tie_goal_size)
        iv.check_within(dist, self.space, "distribution")
        self.distribution = dist

    def observation(self) -> np.ndarray:
        """The current observation (for example right after do_intervention)."""
        return self._observer(self.sim, self.episode_seconds - self._steps * self.dt)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            height, width = self._render_size
            offscreen = self.sim.model.vis.global_  # the scene's buffer is 640 x 480: grow it for larger frames
            offscreen.offwidth, offscreen.offheight = max(offscreen.offwidth, width), max(offscreen.offheight, height)
            self._renderer = mujoco.Renderer(self.sim.model, height, width)
        self._renderer.update_scene(self.sim.data, camera=self._camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ----------------------------------------------------------------------------------- helpers
    def _block_aabb(self) -> AABB:
        return aabb(self.sim.block_position, self.sim.block_rotation, self.sim.block_size)

    def _compute_goal_aabb(self) -> AABB:
        return aabb(self.sim.goal_position, self.sim.goal_rotation, self.sim.goal_size)

    def _check_physics(self) -> None:
        if self.sim.diverged():
            raise PhysicsError(
                f"the simulation diverged at step {self._steps} of the episode and MuJoCo reset it "
                f"(warnings: {self.sim.physics_warnings()})"
            )
        if self.sim.block_position[2] < FLOOR_HEIGHT - 0.05:
            raise PhysicsError(f"the block fell through the floor (z = {self.sim.block_position[2]:.3f} m)")


class EnvBatch:
    """Several TriFingerEnvs stepped together, each as its own `step` would (tests/test_batched_env.py).

    A population (population_training.train_population) steps its members' envs with it: the actions are checked and
    turned into joint targets for all envs in one go, then each env runs its own physics and the rest of its
    `step`. Each env keeps its own model (its block's size and mass change per episode), clock, reward and
    random streams, and resets and interventions go through each env as usual.
    """

    def __init__(self, envs: Sequence[TriFingerEnv]) -> None:
        rates = {env.sim.max_target_step for env in envs}
        if len(rates) != 1:
            raise ValueError(f"EnvBatch needs envs with one max_target_step (their targets are computed "
                             f"together), got {sorted(rates, key=str)}")
        self.envs = list(envs)
        self._max_target_step = rates.pop()

    def step(self, actions: np.ndarray, members: Sequence[int]) -> list[Step | ValueError | PhysicsError]:
        """`self.envs[k].step(action)` for each k in `members` with its row of `actions` ([len(members), 9]).

        A member whose action is not finite, or whose physics fails, gets the ValueError or PhysicsError its
        `step` would raise in place of its result, so that the others step on; a refused action leaves its
        env as it was.
        """
        envs = [self.envs[k] for k in members]
        if type(actions) is not np.ndarray or actions.dtype.kind != "f" or actions.shape != (len(envs), *ACTION_SHAPE):
            raise ValueError(f"actions must be a float array of shape {(len(envs), *ACTION_SHAPE)}, one row per "
                             f"member stepped; got {type(actions).__name__} {np.shape(actions)}")
        finite = np.isfinite(np.square(actions).sum(axis=1))  # step's check (finite squares), one row per env
        stepping = [env for env, ok in zip(envs, finite) if ok]
        if stepping:
            previous = None if self._max_target_step is None else np.stack([env.sim.data.ctrl for env in stepping])
            for env, target in zip(stepping, joint_targets(actions[finite], previous, self._max_target_step)):
                env.sim.data.ctrl[:] = target
                env.sim.advance()
        results: list[Step | ValueError | PhysicsError] = []
        for env, action, ok in zip(envs, actions, finite):
            if not ok:
                results.append(_not_finite(action))
                continue
            try:
                results.append(env._after_physics())
            except PhysicsError as err:
                results.append(err)
        return results
