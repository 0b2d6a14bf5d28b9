"""What the agent sees and is paid for: CausalWorld's structured observation, the rewards, the success measure.

The reward lives here and only here: `PushTask.reward` (the paper's Eqn 2 or CausalWorld's weighted dense
reward) and `GraspTask.reward` (the paper's Eqn 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from trifinger_mj.sim import FLOOR_HEIGHT, JOINT_TARGET_HIGH, JOINT_TARGET_LOW, TriFingerSim

OBSERVATION_SIZE = 56
BLOCK_TYPE_ID = 1.0
GOAL_TYPE_ID = 20.0
SUCCESS_THRESHOLD = 0.9  # fractional success above which an episode counts as solved
# What the grasp measures count (GraspTask.measures): a fingertip sphere (radius 9.5 mm) touches the block
# when its centre is within TOUCH_DISTANCE of the block's surface, 5 mm of slack; the block is lifted when
# its lowest corner is LIFT_HEIGHT above the table; a grasp holds when all three touch at the episode's end
# and the block moved less than GRASP_MAX_DISPLACEMENT from where it started (Eqn 3 pays for exactly that).
TOUCH_DISTANCE = 0.0145
LIFT_HEIGHT = 0.01
GRASP_MAX_DISPLACEMENT = 0.02


def observation_bounds(episode_seconds: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """CausalWorld's normalization bounds of the 56 values; the type ids stay raw (lo = -1, hi = 1)."""
    xyz_low, xyz_high = [-0.5, -0.5, 0.0], [0.5, 0.5, 0.5]
    parts = [
        ([0.0], [episode_seconds]),  # 0: time left, s
        (JOINT_TARGET_LOW, JOINT_TARGET_HIGH),  # 1-9: joint positions
        ([-50.0] * 9, [50.0] * 9),  # 10-18: joint velocities
        (xyz_low * 3, xyz_high * 3),  # 19-27: fingertip positions, floor-relative
        ([-1.0], [1.0]),  # 28: block type id (raw)
        ([0.03] * 3, [0.1] * 3),  # 29-31: block size
        (xyz_low, xyz_high),  # 32-34: block position
        ([-10.0] * 4, [10.0] * 4),  # 35-38: block quaternion (x, y, z, w)
        ([-0.5] * 3, [0.5] * 3),  # 39-41: block linear velocity
        ([-np.pi] * 3, [np.pi] * 3),  # 42-44: block angular velocity
        ([-1.0], [1.0]),  # 45: goal type id (raw)
        ([0.03] * 3, [0.1] * 3),  # 46-48: goal size
        (xyz_low, xyz_high),  # 49-51: goal position
        ([-10.0] * 4, [10.0] * 4),  # 52-55: goal quaternion
    ]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


class Observer:
    """Builds the normalized observation, 2 (x - lo) / (hi - lo) - 1, never clipped.

    Raw values are gathered into one preallocated vector and normalized with a single multiply-add.
    Hidden context variables (mass, friction) can be appended, normalized by the given bounds.
    """

    def __init__(self, episode_seconds: float = 10.0, context_bounds: Sequence[tuple[str, float, float]] = ()) -> None:
        low, high = observation_bounds(episode_seconds)
        low = np.concatenate([low, [b[1] for b in context_bounds]])
        high = np.concatenate([high, [b[2] for b in context_bounds]])
        width = np.where(high > low, high - low, 2.0)  # a fixed context value is passed through raw
        self._scale = 2.0 / width
        self._offset = -2.0 * low / width - 1.0
        floor = np.zeros_like(low)
        floor[[21, 24, 27, 34, 51]] = FLOOR_HEIGHT  # z of the fingertips, block and goal
        self._offset -= floor * self._scale
        self._offset[28], self._scale[28] = BLOCK_TYPE_ID, 0.0
        self._offset[45], self._scale[45] = GOAL_TYPE_ID, 0.0
        self.context_names = tuple(b[0] for b in context_bounds)
        self.size = low.size
        self._raw = np.zeros(self.size)
        self._out = np.zeros(self.size)

    def __call__(self, sim: TriFingerSim, time_left: float) -> np.ndarray:
        raw = self._raw
        raw[0] = time_left
        raw[1:10] = sim.joint_positions
        raw[10:19] = sim.joint_velocities
        raw[19:28] = sim.fingertip_positions.reshape(-1)
        raw[29:32] = sim.block_size
        raw[32:35] = sim.block_position
        raw[35:39] = sim.block_quat_wxyz[_XYZW]
        raw[39:42] = sim.block_linear_velocity
        raw[42:45] = sim.block_angular_velocity()
        raw[46:49] = sim.goal_size
        raw[49:52] = sim.goal_position
        raw[52:56] = sim.goal_quat_wxyz[_XYZW]
        for i, name in enumerate(self.context_names):
            raw[OBSERVATION_SIZE + i] = getattr(sim, name)
        np.multiply(raw, self._scale, out=self._out)
        self._out += self._offset
        return self._out.astype(np.float32)


_XYZW = np.array([1, 2, 3, 0])  # MuJoCo stores quaternions as (w, x, y, z); CausalWorld observes (x, y, z, w)


# ------------------------------------------------------------------------------------------ success
AABB = tuple[list[float], list[float]]  # (low corner, high corner); plain floats, it is computed every step


def aabb(center: np.ndarray, rotation: np.ndarray, size: np.ndarray) -> AABB:
    """Axis-aligned bounding box of a rotated cuboid with full edge lengths `size`.

    Written out in floats: on 3-vectors Python arithmetic beats numpy's per-call overhead.
    """
    hx, hy, hz = (0.5 * size).tolist()
    (cx, cy, cz), rows = center.tolist(), rotation.tolist()
    ex, ey, ez = (abs(r[0]) * hx + abs(r[1]) * hy + abs(r[2]) * hz for r in rows)
    return [cx - ex, cy - ey, cz - ez], [cx + ex, cy + ey, cz + ez]


def overlap(block: AABB, goal: AABB) -> tuple[float, float]:
    """(fractional success, IoU) of two AABBs.

    Fractional success is CausalWorld's intersection over the goal's volume; IoU is the paper's Eqn 2.
    """
    intersection = goal_volume = block_volume = 1.0
    for b_low, b_high, g_low, g_high in zip(*block, *goal):
        intersection *= max(min(b_high, g_high) - max(b_low, g_low), 0.0)
        goal_volume *= g_high - g_low
        block_volume *= b_high - b_low
    return intersection / goal_volume, intersection / (goal_volume + block_volume - intersection)


def fingertip_distance(sim: TriFingerSim) -> float:
    """CausalWorld's D: the Frobenius norm of the three fingertip-to-block-centre vectors."""
    return math.dist(sim.fingertip_positions.reshape(-1).tolist(), sim.block_position.tolist() * 3)


def goal_distance(sim: TriFingerSim) -> float:
    return math.dist(sim.goal_position.tolist(), sim.block_position.tolist())


# ------------------------------------------------------------------------------------------ rewards
@dataclass(frozen=True)
class PushReward:
    """reward = dt * (fingertips r1 + block_to_goal r2 + orientation r3 + success * measure)."""

    fingertips: float = 750.0
    block_to_goal: float = 250.0
    orientation: float = 0.0
    success: float = 100.0
    success_measure: str = "fractional"  # "fractional" (what CausalWorld computes) or "iou" (the paper's text)

    def __post_init__(self) -> None:
        if self.success_measure not in ("fractional", "iou"):
            raise ValueError(f"success_measure must be 'fractional' or 'iou', got {self.success_measure!r}")


PUSH_REWARDS = {
    "paper": PushReward(),  # Eqn 2
    "causalworld": PushReward(750.0, 250.0, 100.0, 1.0),  # CausalWorld's pushing default
    "causalworld_sac": PushReward(750.0, 250.0, 0.0, 1.0),  # CausalWorld's SAC baseline
}


@dataclass(frozen=True)
class GraspReward:
    """The paper's Eqn 3: -distance d(o,e) - block_motion |o(t) - o(t-1)| - approach (d(t) - d(t-1)), times dt."""

    distance: float = 100.0
    block_motion: float = 250.0
    approach: float = 750.0


# Eqn 3 as printed, and two variants that pay more for a still block. Over a 5 s episode Eqn 3's distance term
# is about 12,500 x the mean tip distance and its motion term 250 x the block's path, so pushing the block
# 5 cm costs what 1 mm less tip distance earns (docs/transfer.md, "What Eqn 3 pays for").
GRASP_REWARDS = {
    "paper": GraspReward(),
    "still_10x": GraspReward(block_motion=2_500.0),
    "still_100x": GraspReward(block_motion=25_000.0),
}


class PushTask:
    """Push the block onto the goal. The "previous" values reset at every episode start only."""

    name = "push"

    def __init__(self, weights: PushReward = PUSH_REWARDS["paper"]) -> None:
        self.weights = weights

    def reset(self, sim: TriFingerSim) -> None:
        self._fingertip_distance = fingertip_distance(sim)
        self._goal_distance = goal_distance(sim)
        self._angle = relative_angle(sim)

    def reward(self, sim: TriFingerSim, fractional: float, iou: float, dt: float) -> tuple[float, dict[str, float]]:
        w = self.weights
        tips, goal, angle = fingertip_distance(sim), goal_distance(sim), relative_angle(sim)
        terms = {
            "fingertips": dt * w.fingertips * (self._fingertip_distance - tips),
            "block_to_goal": dt * w.block_to_goal * (self._goal_distance - goal),
            "orientation": dt * w.orientation * (self._angle - angle),
            "success": dt * w.success * (fractional if w.success_measure == "fractional" else iou),
        }
        self._fingertip_distance, self._goal_distance, self._angle = tips, goal, angle
        return terms["fingertips"] + terms["block_to_goal"] + terms["orientation"] + terms["success"], terms


class GraspTask:
    """Reach and enclose the block from the push's start without moving it (pre-training, Eqn 3)."""

    name = "grasp"

    def __init__(self, weights: GraspReward = GraspReward()) -> None:
        self.weights = weights

    def reset(self, sim: TriFingerSim) -> None:
        self._fingertip_distance = fingertip_distance(sim)
        self._block_position = sim.block_position.copy()
        self._start_position = sim.block_position.copy()

    def measures(self, sim: TriFingerSim) -> dict[str, float]:
        """What a grasp looks like, for evaluation (not paid): fingertips touching the block, the block's
        lift above the table and how far it moved since the episode began."""
        local = (sim.fingertip_positions - sim.block_position) @ sim.block_rotation  # in the block's frame
        outside = np.maximum(np.abs(local) - 0.5 * sim.block_size, 0.0)
        touching = int((np.linalg.norm(outside, axis=1) <= TOUCH_DISTANCE).sum())
        lowest = aabb(sim.block_position, sim.block_rotation, sim.block_size)[0][2]
        return {"tips_on_block": float(touching), "block_lift": lowest - FLOOR_HEIGHT,
                "block_displacement": math.dist(sim.block_position.tolist(), self._start_position.tolist())}

    def reward(self, sim: TriFingerSim, fractional: float, iou: float, dt: float) -> tuple[float, dict[str, float]]:
        w = self.weights
        tips = fingertip_distance(sim)
        block = sim.block_position
        terms = {
            "distance": -dt * w.distance * tips,
            "block_motion": -dt * w.block_motion * math.dist(block.tolist(), self._block_position.tolist()),
            "approach": -dt * w.approach * (tips - self._fingertip_distance),
        }
        self._fingertip_distance = tips
        self._block_position[:] = block
        return terms["distance"] + terms["block_motion"] + terms["approach"], terms


def reward_from_observations(task: PushTask | GraspTask, observer: Observer, obs: np.ndarray, next_obs: np.ndarray,
                             dt: float) -> np.ndarray:
    """The reward `task` pays for each transition obs -> next_obs ([N, obs_dim] arrays), from the observations
    alone: the same terms as its ``reward``, whose "previous" values are the state before the step. It relabels
    a transfer source's replay buffer with a target task's reward (transfer.replay). Positions are known up to
    the observation's floor offset, which every term cancels (distances and the overlap are translation-free).
    """
    before, after = _observed_state(observer, obs), _observed_state(observer, next_obs)
    tips_before, tips_after = _tip_distance(before), _tip_distance(after)
    if isinstance(task, GraspTask):
        w = task.weights
        motion = np.linalg.norm(after["block_position"] - before["block_position"], axis=1)
        return dt * (-w.distance * tips_after - w.block_motion * motion - w.approach * (tips_after - tips_before))
    w = task.weights
    goal_before = np.linalg.norm(before["goal_position"] - before["block_position"], axis=1)
    goal_after = np.linalg.norm(after["goal_position"] - after["block_position"], axis=1)
    fractional, iou = _observed_overlap(after)
    measure = fractional if w.success_measure == "fractional" else iou
    return dt * (w.fingertips * (tips_before - tips_after) + w.block_to_goal * (goal_before - goal_after)
                 + w.orientation * (_observed_angle(before) - _observed_angle(after)) + w.success * measure)


def _observed_state(observer: Observer, obs: np.ndarray) -> dict[str, np.ndarray]:
    """The raw (un-normalized) quantities of a batch of observations, by name (quaternions as wxyz)."""
    scale, offset = observer._scale[:OBSERVATION_SIZE], observer._offset[:OBSERVATION_SIZE]
    raw = (np.asarray(obs, dtype=np.float64)[:, :OBSERVATION_SIZE] - offset) / np.where(scale == 0, 1.0, scale)
    xyzw_to_wxyz = [3, 0, 1, 2]
    return {"tips": raw[:, 19:28].reshape(-1, 3, 3), "block_size": raw[:, 29:32], "block_position": raw[:, 32:35],
            "block_quat": raw[:, 35:39][:, xyzw_to_wxyz], "goal_size": raw[:, 46:49],
            "goal_position": raw[:, 49:52], "goal_quat": raw[:, 52:56][:, xyzw_to_wxyz]}


def _tip_distance(state: dict[str, np.ndarray]) -> np.ndarray:
    return np.linalg.norm((state["tips"] - state["block_position"][:, None, :]).reshape(-1, 9), axis=1)


def _observed_angle(state: dict[str, np.ndarray]) -> np.ndarray:
    w = np.abs(np.einsum("ij,ij->i", state["goal_quat"], state["block_quat"]))
    return 2.0 * np.arccos(np.minimum(w, 1.0))


def _rotation_matrices(quat_wxyz: np.ndarray) -> np.ndarray:
    q = quat_wxyz / np.linalg.norm(quat_wxyz, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], 1)


def _observed_overlap(state: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """`overlap` of the block's and goal's AABBs for a batch of observed states."""
    def box(position: np.ndarray, quat: np.ndarray, size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        extent = np.einsum("nij,nj->ni", np.abs(_rotation_matrices(quat)), 0.5 * size)
        return position - extent, position + extent
    (b_low, b_high) = box(state["block_position"], state["block_quat"], state["block_size"])
    (g_low, g_high) = box(state["goal_position"], state["goal_quat"], state["goal_size"])
    intersection = np.prod(np.maximum(np.minimum(b_high, g_high) - np.maximum(b_low, g_low), 0.0), axis=1)
    goal_volume, block_volume = np.prod(g_high - g_low, axis=1), np.prod(b_high - b_low, axis=1)
    return intersection / goal_volume, intersection / (goal_volume + block_volume - intersection)


def relative_angle(sim: TriFingerSim) -> float:
    """Rotation angle between goal and block, 2 arccos(|w|) of their relative quaternion."""
    w = abs(float(sim.goal_quat_wxyz @ sim.block_quat_wxyz))
    return 2.0 * math.acos(min(w, 1.0))


def make_task(name: str, reward: str | PushReward | GraspReward | None = None) -> PushTask | GraspTask:
    """A task by name ("push" or "grasp"); `reward` names a reward preset of that task or passes weights."""
    kinds = {"push": (PushTask, PushReward, PUSH_REWARDS), "grasp": (GraspTask, GraspReward, GRASP_REWARDS)}
    if name not in kinds:
        raise ValueError(f"unknown task {name!r}; allowed: {sorted(kinds)}")
    task, weights, presets = kinds[name]
    if reward is None or isinstance(reward, str):
        preset = reward or "paper"
        if preset not in presets:
            raise ValueError(f"unknown {name} reward {preset!r}; allowed: {sorted(presets)}")
        return task(presets[preset])
    if not isinstance(reward, weights):
        raise ValueError(f"{name} task needs {weights.__name__} weights, got {reward!r}")
    return task(reward)
