"""EnvBatch: envs stepped together are the same envs stepped one at a time, bit for bit."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from trifinger_mj.env import EnvBatch, TriFingerEnv

pytestmark = pytest.mark.unit

K = 3
EPISODE_STEPS = 25  # episode_seconds=1.0 at 25 Hz
STATE = mujoco.mjtState.mjSTATE_INTEGRATION  # everything the next physics step depends on

CASES = {
    # the block's size drawn per episode (model fields rewritten at reset), targets rate-limited
    "size": dict(distribution="size_advanced", max_target_step=0.03),
    # the block's mass drawn per episode and observed, targets unlimited (MuJoCo clamps ctrl)
    "mass": dict(distribution="mass_advanced", observe_context=("block_mass",)),
    # the grasp reward, and its measures in every info
    "grasp": dict(task="grasp", distribution="paper_fixed_jitter", max_target_step=0.05),
}


def make_envs(case: str) -> list[TriFingerEnv]:
    return [TriFingerEnv(episode_seconds=1.0, intervention_space="paper", **CASES[case]) for _ in range(K)]


def bits(array: np.ndarray) -> np.ndarray:
    """An array's bit patterns: equal only if every value is the same float (sign of zero included)."""
    return array.view(np.uint32 if array.dtype == np.float32 else np.uint64)


def state(env: TriFingerEnv) -> np.ndarray:
    values = np.empty(mujoco.mj_stateSize(env.sim.model, STATE))
    mujoco.mj_getState(env.sim.model, env.sim.data, values, STATE)
    return values


def assert_same_step(batched, single, what: str) -> None:
    obs, reward, terminated, truncated, info = batched
    expected_obs, expected_reward, expected_terminated, expected_truncated, expected_info = single
    assert obs.dtype == expected_obs.dtype == np.float32, what
    np.testing.assert_array_equal(bits(obs), bits(expected_obs), err_msg=what)
    assert (reward, terminated, truncated) == (expected_reward, expected_terminated, expected_truncated), what
    assert info == expected_info, what


def assert_same_envs(batched: TriFingerEnv, single: TriFingerEnv, what: str) -> None:
    np.testing.assert_array_equal(bits(state(batched)), bits(state(single)), err_msg=what)
    np.testing.assert_array_equal(bits(batched.sim.model.body_mass), bits(single.sim.model.body_mass), err_msg=what)
    np.testing.assert_array_equal(bits(batched.sim.model.geom_size), bits(single.sim.model.geom_size), err_msg=what)


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_batch_steps_its_envs_as_they_step_alone(case):
    """Three episodes of random actions (some beyond [-1, 1]) on three envs: observations, rewards, ends,
    infos and the full MuJoCo state are identical to three envs stepped one at a time, through resets that
    redraw the block, a reset with requested interventions, a mid-episode intervention, and steps that
    leave a member out."""
    batch, singles = EnvBatch(make_envs(case)), make_envs(case)
    for k, (env, single) in enumerate(zip(batch.envs, singles)):
        assert_same_step((*env.reset(seed=k), 0, 0, 0), (*single.reset(seed=k), 0, 0, 0), f"reset of {k}")
    rng = np.random.default_rng(0)
    episodes, intervened = [0] * K, False
    for t in range(3 * EPISODE_STEPS + 10):
        members = [0, 2] if t % 7 == 3 else list(range(K))  # member 1 falls behind now and then
        actions = rng.uniform(-1.2, 1.2, (len(members), 9)).astype(np.float32)
        results = batch.step(actions, members)
        assert len(results) == len(members)
        for k, action, result in zip(members, actions, results):
            env, single = batch.envs[k], singles[k]
            what = f"{case}: member {k} at step {t}"
            assert_same_step(result, single.step(action), what)
            assert_same_envs(env, single, what)
            if t == 11 and k == 1:  # changes the model mid-episode (mj_setConst)
                assert env.do_intervention({"block_mass": 0.3}) == single.do_intervention({"block_mass": 0.3})
                assert_same_envs(env, single, what + " after an intervention")
                intervened = True
            if result[3]:  # truncated: the next episode redraws the block, once with requested values too
                episodes[k] += 1
                options = {"interventions": {"block_mass": 0.2}} if episodes[k] == 1 and k == 0 else None
                assert_same_step((*env.reset(options=options), 0, 0, 0), (*single.reset(options=options), 0, 0, 0),
                                 what + " reset")
                assert_same_envs(env, single, what + " reset")
    assert min(episodes) >= 2 and intervened


def test_a_refused_action_leaves_its_env_alone_and_the_others_step_on():
    batch, singles = EnvBatch(make_envs("size")), make_envs("size")
    for k, (env, single) in enumerate(zip(batch.envs, singles)):
        env.reset(seed=k)
        single.reset(seed=k)
    actions = np.random.default_rng(1).uniform(-1, 1, (K, 9)).astype(np.float32)
    actions[1, 4] = np.nan
    before = state(batch.envs[1])
    results = batch.step(actions, list(range(K)))
    assert isinstance(results[1], ValueError) and "is not finite" in str(results[1])
    with pytest.raises(ValueError, match="is not finite"):  # as the env alone says it
        singles[1].step(actions[1])
    np.testing.assert_array_equal(bits(state(batch.envs[1])), bits(before))
    for k in (0, 2):
        assert_same_step(results[k], singles[k].step(actions[k]), f"member {k}")
    with pytest.raises(ValueError, match=r"float array of shape \(3, 9\)"):
        batch.step(actions[:2], list(range(K)))


def test_envs_with_other_target_rates_do_not_batch():
    with pytest.raises(ValueError, match="one max_target_step"):
        EnvBatch([TriFingerEnv(max_target_step=0.03), TriFingerEnv()])
