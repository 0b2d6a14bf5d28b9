"""Observation layout and normalization, success measures and rewards against the spec."""

import gymnasium as gym
import numpy as np
import pytest

from trifinger_mj.sim import FLOOR_HEIGHT, TriFingerSim
from trifinger_mj.task import (
    PUSH_REWARDS,
    GraspReward,
    GraspTask,
    PushReward,
    PushTask,
    aabb,
    fingertip_distance,
    make_task,
    overlap,
)

pytestmark = pytest.mark.unit


def normalize(x, low, high):
    low, high = np.asarray(low, float), np.asarray(high, float)
    return 2 * (np.asarray(x) - low) / (high - low) - 1


def test_observation_at_reset_matches_spec_layout():
    env = gym.make("TriFingerPush-v0")
    obs, info = env.reset(seed=0)
    sim = env.unwrapped.sim
    assert obs.shape == (56,) and obs.dtype == np.float32
    assert obs[0] == 1.0  # time left, full episode
    np.testing.assert_allclose(obs[1:10], normalize(np.tile([0, np.pi / 4, -np.pi / 4], 3),
                                                    np.tile([-1.57, -1.2, -3.0], 3), np.tile([1.0, 1.57, 3.0], 3)), atol=1e-6)
    np.testing.assert_allclose(obs[10:19], 0.0, atol=1e-6)
    tips = sim.fingertip_positions.copy()
    tips[:, 2] -= FLOOR_HEIGHT
    np.testing.assert_allclose(obs[19:28], normalize(tips, [-0.5, -0.5, 0], [0.5, 0.5, 0.5]).reshape(-1), atol=1e-6)
    assert obs[28] == 1.0 and obs[45] == 20.0  # type ids stay raw
    np.testing.assert_allclose(obs[29:32], normalize(0.065, 0.03, 0.1), atol=1e-6)
    np.testing.assert_allclose(obs[32:35], normalize([0, -0.08, 0.0325], [-0.5, -0.5, 0], [0.5, 0.5, 0.5]), atol=1e-6)
    np.testing.assert_allclose(obs[35:39], [0, 0, 0, 0.1], atol=1e-6)  # identity quaternion (x, y, z, w) / 10
    np.testing.assert_allclose(obs[39:45], 0.0, atol=1e-6)
    np.testing.assert_allclose(obs[46:49], normalize(0.065, 0.03, 0.1), atol=1e-6)
    np.testing.assert_allclose(obs[49:52], normalize([0, 0.08, 0.0325], [-0.5, -0.5, 0], [0.5, 0.5, 0.5]), atol=1e-6)
    np.testing.assert_allclose(obs[52:56], [0, 0, 0, 0.1], atol=1e-6)
    assert info["fractional_success"] == 0.0 and not info["success"]


def test_time_left_counts_down_and_episode_truncates_after_10s():
    env = gym.make("TriFingerPush-v0")
    env.reset(seed=0)
    obs, *_ = env.step(np.zeros(9, np.float32))
    assert obs[0] == pytest.approx(2 * (10 - 0.04) / 10 - 1, abs=1e-6)
    steps, truncated = 1, False
    while not truncated:
        obs, _, terminated, truncated, _ = env.step(np.zeros(9, np.float32))
        assert not terminated
        steps += 1
    assert steps == 250 and obs[0] == pytest.approx(-1.0, abs=1e-6)


def test_small_sizes_normalize_below_minus_one_unclipped():
    env = gym.make("TriFingerPushSize-v0")
    obs, _ = env.reset(seed=0, options={"interventions": {"block_size": [0.015] * 3}})
    np.testing.assert_allclose(obs[29:32], normalize(0.015, 0.03, 0.1), atol=1e-6)
    assert obs[29] == pytest.approx(-1.4286, abs=1e-3)


def test_context_aware_observation_appends_mass_and_friction():
    env = gym.make("TriFingerPushMass-v0", observe_context=("block_mass", "block_friction"))
    obs, _ = env.reset(seed=0, options={"interventions": {"block_mass": 0.6}})
    assert obs.shape == (58,) and env.observation_space.shape == (58,)
    assert obs[56] == pytest.approx(1.0)  # top of the paper space's mass range [0.015, 0.6]
    assert obs[57] == pytest.approx(normalize(1.0, 0.3, 1.0), abs=1e-6)  # the default, top of [0.3, 1.0]


def test_fractional_success_spec_values():
    eye = np.eye(3)
    size = np.full(3, 0.065)
    goal = aabb(np.array([0.0, 0.08, 0.0325]), eye, size)
    assert overlap(goal, goal) == (pytest.approx(1.0), pytest.approx(1.0))
    shifted = aabb(np.array([0.01, 0.08, 0.0325]), eye, size)
    fractional, iou = overlap(shifted, goal)
    assert fractional == pytest.approx(0.846, abs=5e-4)
    assert iou == pytest.approx(0.055 / 0.075, abs=1e-6)  # intersection over union differs
    far = aabb(np.array([0.0, -0.08, 0.0325]), eye, size)
    assert overlap(far, goal) == (0.0, 0.0)


def test_fractional_success_is_over_goal_volume():
    eye = np.eye(3)
    goal = aabb(np.zeros(3), eye, np.full(3, 0.05))
    big_block = aabb(np.zeros(3), eye, np.full(3, 0.1))
    fractional, iou = overlap(big_block, goal)
    assert fractional == pytest.approx(1.0) and iou == pytest.approx(0.125)


def test_aabb_of_rotated_cube():
    yaw = np.pi / 4
    rotation = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    low, high = aabb(np.zeros(3), rotation, np.full(3, 0.1))
    np.testing.assert_allclose(high, [0.05 * np.sqrt(2), 0.05 * np.sqrt(2), 0.05])
    np.testing.assert_allclose(low, -np.array(high))


def test_push_reward_terms():
    sim = TriFingerSim()
    task = PushTask(PushReward(750, 250, 100, 100))
    task.reset(sim)
    tips_before = fingertip_distance(sim)
    goal_before = np.linalg.norm(sim.goal_position - sim.block_position)
    sim.set_block_pose(np.array([0.0, 0.0, FLOOR_HEIGHT + 0.0325]), np.array([np.cos(0.2), 0, 0, np.sin(0.2)]))
    sim.forward()
    reward, terms = task.reward(sim, fractional=0.5, iou=0.25, dt=0.04)
    assert terms["fingertips"] == pytest.approx(0.04 * 750 * (tips_before - fingertip_distance(sim)))
    assert terms["block_to_goal"] == pytest.approx(0.04 * 250 * (goal_before - 0.08))
    assert terms["orientation"] == pytest.approx(0.04 * 100 * (0 - 0.4))
    assert terms["success"] == pytest.approx(0.04 * 100 * 0.5)
    assert reward == pytest.approx(sum(terms.values()))
    # The previous values advance: the same state again gives no dense reward.
    _, terms = task.reward(sim, fractional=0.5, iou=0.25, dt=0.04)
    assert terms["fingertips"] == pytest.approx(0) and terms["block_to_goal"] == pytest.approx(0)


def test_fingertip_distance_is_frobenius_norm():
    sim = TriFingerSim()
    offsets = sim.fingertip_positions - sim.block_position
    assert fingertip_distance(sim) == pytest.approx(np.sqrt((offsets**2).sum()))


def test_iou_success_measure_and_presets():
    assert PUSH_REWARDS["paper"] == PushReward(750, 250, 0, 100, "fractional")
    assert PUSH_REWARDS["causalworld"] == PushReward(750, 250, 100, 1)
    sim = TriFingerSim()
    task = PushTask(PushReward(success_measure="iou"))
    task.reset(sim)
    _, terms = task.reward(sim, fractional=1.0, iou=0.5, dt=0.04)
    assert terms["success"] == pytest.approx(0.04 * 100 * 0.5)
    with pytest.raises(ValueError, match="success_measure"):
        PushReward(success_measure="dice")


def test_grasp_reward_eqn3():
    sim = TriFingerSim()
    task = GraspTask()
    task.reset(sim)
    before = fingertip_distance(sim)
    sim.set_block_pose(np.array([0.0, -0.07, FLOOR_HEIGHT + 0.0325]), np.array([1.0, 0, 0, 0]))
    sim.forward()
    reward, terms = task.reward(sim, 0.0, 0.0, dt=0.04)
    after = fingertip_distance(sim)
    assert terms["distance"] == pytest.approx(-0.04 * 100 * after)
    assert terms["block_motion"] == pytest.approx(-0.04 * 250 * 0.01)
    assert terms["approach"] == pytest.approx(-0.04 * 750 * (after - before))
    assert reward == pytest.approx(sum(terms.values()))


def test_make_task_errors():
    with pytest.raises(ValueError, match="unknown task 'lift'"):
        make_task("lift")
    with pytest.raises(ValueError, match="unknown push reward 'dense'"):
        make_task("push", "dense")
    with pytest.raises(ValueError, match=r"unknown grasp reward 'dense'; allowed: \['paper', 'still_100x'"):
        make_task("grasp", "dense")
    with pytest.raises(ValueError, match="grasp task needs GraspReward weights"):
        make_task("grasp", PUSH_REWARDS["paper"])
    assert make_task("grasp", "still_10x").weights == GraspReward(block_motion=2500.0)
    assert make_task("grasp").weights == GraspReward()
