"""The Gymnasium face of the environment: registration, checker, determinism, rendering, physics guard."""

import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from trifinger_mj.env import PhysicsError, TriFingerEnv
from trifinger_mj.sim import REST_JOINT_POSITIONS

pytestmark = pytest.mark.unit

ENV_IDS = ["TriFingerPush-v0", "TriFingerPushFixed-v0", "TriFingerPushSize-v0", "TriFingerPushGoal-v0",
           "TriFingerPushMass-v0", "TriFingerGrasp-v0"]


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value is.*infinity")
def test_env_checker_passes(env_id):
    check_env(gym.make(env_id).unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", ["TriFingerPushSize-v0", "TriFingerPushGoal-v0"])
def test_same_seed_same_trajectory(env_id):
    def rollout(seed):
        env = gym.make(env_id)
        obs, _ = env.reset(seed=seed)
        actions = np.random.default_rng(seed).uniform(-1, 1, (60, 9)).astype(np.float32)
        trajectory, rewards = [obs], []
        for action in actions:
            obs, reward, *_ = env.step(action)
            trajectory.append(obs)
            rewards.append(reward)
        obs, _ = env.reset()  # the second episode's draw is seeded too
        trajectory.append(obs)
        return np.array(trajectory), np.array(rewards)

    a, b, c = rollout(3), rollout(3), rollout(4)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_info_carries_success_measures_and_reward_terms():
    env = gym.make("TriFingerPush-v0")
    _, info = env.reset(seed=0, options={"interventions": {"goal_position": [0.08, -np.pi / 2, float("nan")]}})
    assert info["fractional_success"] == pytest.approx(1.0) and info["iou"] == pytest.approx(1.0)
    assert info["success"]
    _, reward, _, _, info = env.step(np.zeros(9, np.float32))
    assert {"fractional_success", "iou", "success", "reward_fingertips", "reward_block_to_goal",
            "reward_orientation", "reward_success"} <= set(info)
    assert reward == pytest.approx(sum(v for k, v in info.items() if k.startswith("reward_")))
    env = gym.make("TriFingerGrasp-v0")
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(9, np.float32))
    assert {"reward_distance", "reward_block_motion", "reward_approach", "fractional_success"} <= set(info)
    assert reward < 0


def test_skip_frame_and_episode_length():
    env = gym.make("TriFingerPush-v0", skip_frame=3)
    assert env.unwrapped.dt == pytest.approx(0.012)
    assert env.unwrapped.max_episode_steps == 833
    assert env.unwrapped.metadata["render_fps"] == pytest.approx(1 / 0.012)
    assert gym.make("TriFingerPush-v0").unwrapped.metadata["render_fps"] == pytest.approx(25.0)
    env = gym.make("TriFingerPush-v0", episode_seconds=2.0)
    assert env.unwrapped.max_episode_steps == 50


def test_max_target_step_starts_from_the_perturbed_start_pose():
    env = TriFingerEnv(max_target_step=0.03)
    start = REST_JOINT_POSITIONS + 0.01
    env.reset(seed=0, options={"interventions": {"joint_positions": start}})
    env.step(-np.ones(9, dtype=np.float32))
    np.testing.assert_allclose(env.sim.data.ctrl, start - 0.03, atol=1e-7)


def test_constructor_errors():
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array', got 'human'"):
        TriFingerEnv(render_mode="human")
    with pytest.raises(ValueError, match=r"observe_context: unknown \['colour'\]"):
        TriFingerEnv(observe_context=("colour",))
    with pytest.raises(ValueError, match="episode_seconds must be positive"):
        TriFingerEnv(episode_seconds=0)
    with pytest.raises(ValueError, match=r"reset options: unknown keys \['intervention'\]"):
        TriFingerEnv().reset(options={"intervention": {}})


def test_render_rgb_array_offscreen():
    env = gym.make("TriFingerPush-v0", render_mode="rgb_array", width=96, height=64)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # a scene, not a blank buffer
    env = gym.make("TriFingerPush-v0", render_mode="rgb_array", width=700, height=500)  # beyond 640 x 480
    env.reset(seed=0)
    assert env.render().shape == (500, 700, 3)
    env.close()


def test_physics_blow_up_raises(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    env = gym.make("TriFingerPush-v0")
    env.reset(seed=0)
    env.unwrapped.sim.data.qvel[:] = 1e12  # MuJoCo will reset itself on the next step
    with pytest.raises(PhysicsError, match="diverged .* MuJoCo reset it"):
        env.step(np.zeros(9, np.float32))


def test_block_pushed_by_fingers_moves():
    """A smoke test of contact: closing all fingers on the block displaces it."""
    env = gym.make("TriFingerPush-v0")
    env.reset(seed=0)
    start = env.unwrapped.sim.block_position.copy()
    rng = np.random.default_rng(1)
    moved = 0.0
    for _ in range(250):
        env.step(rng.uniform(-1, 1, 9).astype(np.float32))
        moved = max(moved, np.linalg.norm(env.unwrapped.sim.block_position - start))
    assert moved > 0.005


def test_a_non_finite_action_is_an_error_not_a_silent_zero():
    env = gym.make("TriFingerPush-v0")
    env.reset(seed=0)
    action = np.zeros(9, np.float32)
    action[4] = np.nan
    with pytest.raises(ValueError, match=r"action \[0.0, 0.0, 0.0, 0.0, nan.* is not finite"):
        env.step(action)
    with pytest.raises(ValueError, match=r"action \[None, .*\] is not numeric"):
        env.step(np.array([None] * 9))


@pytest.mark.parametrize("action, shape", [
    (0.2, r"\(\)"), (np.float32(0.2), r"\(\)"), (np.full(1, 0.2, np.float32), r"\(1,\)"), ([0.2], r"\(1,\)"),
    (np.zeros(8, np.float32), r"\(8,\)"), (np.zeros(10, np.float32), r"\(10,\)"),
    (np.zeros((1, 9), np.float32), r"\(1, 9\)"), (np.zeros((9, 1)), r"\(9, 1\)"), ([[0.0] * 9], r"\(1, 9\)"),
])
def test_an_action_of_the_wrong_shape_is_refused_not_broadcast(action, shape):
    env = gym.make("TriFingerPush-v0")
    env.reset(seed=0)
    before = env.unwrapped.sim.data.qpos.copy()
    with pytest.raises(ValueError, match=rf"action has shape {shape}; expected shape \(9,\), one value per joint"):
        env.step(action)
    np.testing.assert_array_equal(env.unwrapped.sim.data.qpos, before)  # nothing was stepped
    assert env.unwrapped._steps == 0
    with pytest.raises(ValueError, match=r"action .* is not an array of numbers; expected shape \(9,\)"):
        env.step([[0.0] * 5, [0.0] * 4])


def test_an_action_may_be_any_sequence_of_nine_numbers():
    env = gym.make("TriFingerPush-v0")
    env.reset(seed=0)
    a = env.step(np.full(9, 0.3, np.float32))[0]
    env.reset(seed=0)
    b = env.step([0.3] * 9)[0]
    env.reset(seed=0)
    c = env.step(np.full(9, 0.3))[0]  # float64
    np.testing.assert_allclose(a, b, atol=1e-6)
    np.testing.assert_allclose(a, c, atol=1e-6)
    assert env.action_space.shape == (9,)
    env.step(env.action_space.sample())


def test_env_benchmark_counts_the_kinematics_as_mujoco_time_and_restores_it():
    import mujoco

    from trifinger_mj.bench.env import env_run

    calls, original = [], mujoco.mj_kinematics

    def counted(model, data):  # slow enough that the share would be mostly this, were it not timed
        calls.append(1)
        time.sleep(0.002)
        original(model, data)

    mujoco.mj_kinematics = counted
    try:
        run = env_run("TriFingerPush-v0", skip_frame=10, steps=300)  # one reset inside
        assert mujoco.mj_kinematics is counted  # the benchmark's timer around it is gone again
    finally:
        mujoco.mj_kinematics = original
    assert len(calls) == 300  # one per env step
    assert 0.0 < run["outside_mujoco"] < 0.5  # the 0.6 s of "kinematics" counted as MuJoCo's time
    assert run["steps_per_s"] > 0 and run["reset_ms"] > 0
