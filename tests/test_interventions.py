"""Intervention spaces, validation errors, feasibility checks and sampling."""

import gymnasium as gym
import numpy as np
import pytest

from trifinger_mj import interventions as iv
from trifinger_mj.sim import FLOOR_HEIGHT

pytestmark = pytest.mark.unit

PI = np.pi


def _state(env):
    sim = env.unwrapped.sim
    return (sim.data.qpos.copy(), sim.data.qvel.copy(), sim.data.mocap_pos.copy(), sim.block_size.copy(),
            sim.block_mass, sim.goal_size.copy(), sim.model.pair_friction.copy(), sim.model.geom_size.copy())


def _assert_same_state(a, b):
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_causalworld_spaces_match_spec():
    a, b, ab = iv.space("A"), iv.space("B"), iv.space("A_B")
    np.testing.assert_allclose(a["block_size"].low, 0.055)
    np.testing.assert_allclose(b["block_size"].high, 0.095)
    np.testing.assert_allclose(a["block_mass"].high, 0.045)
    np.testing.assert_allclose(b["block_mass"].low, 0.045)
    np.testing.assert_allclose(a["block_position"].high, [0.11, PI])
    np.testing.assert_allclose(b["block_position"].low, [0.11, -PI])
    np.testing.assert_allclose(a["joint_positions"].high, np.tile([-0.69, 0.0, 0.0], 3))
    np.testing.assert_allclose(b["joint_positions"].high, np.tile([1.0, 1.57, 3.0], 3))
    np.testing.assert_allclose(ab["block_size"].low, 0.055)
    np.testing.assert_allclose(ab["block_size"].high, 0.095)
    np.testing.assert_allclose(ab["floor_friction"].low, 0.3)
    np.testing.assert_allclose(ab["floor_friction"].high, 0.8)
    assert set(ab) == set(iv.VARIABLES) - {"block_friction"}  # CausalWorld's pushing spaces do not vary it


def test_default_frictions_lie_in_the_spaces_that_vary_them():
    from trifinger_mj.sim import DEFAULT_BLOCK_FRICTION, DEFAULT_FLOOR_FRICTION

    assert DEFAULT_BLOCK_FRICTION == 1.0 and DEFAULT_FLOOR_FRICTION == 0.5  # CausalWorld's simulated values
    for name in ("A", "B", "A_B"):
        assert "block_friction" not in iv.space(name)
    assert iv.space("paper")["block_friction"].contains(np.array([DEFAULT_BLOCK_FRICTION]))
    assert iv.space("A")["floor_friction"].contains(np.array([DEFAULT_FLOOR_FRICTION]))
    assert iv.space("paper")["floor_friction"].contains(np.array([DEFAULT_FLOOR_FRICTION]))
    env = gym.make("TriFingerPush-v0")  # space A_B
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"block_friction cannot be intervened on in this space"):
        env.unwrapped.do_intervention({"block_friction": 0.5})
    env = gym.make("TriFingerPush-v0", intervention_space="paper")
    env.reset(seed=0, options={"interventions": {"block_friction": 1.0}})  # the default is a valid value
    assert env.unwrapped.sim.block_friction == 1.0


@pytest.mark.parametrize("name, source", [("P10", "A"), ("P11", "B")])
def test_protocols_p10_p11_draw_what_causalworld_does_and_leave_block_friction(name, source):
    dist = iv.protocol(name, iv.distribution("paper_fixed"))
    assert "block_friction" not in dist
    for variable in ("joint_positions", "block_size", "block_mass", "floor_friction", "block_position",
                     "block_yaw", "goal_position", "goal_yaw"):
        np.testing.assert_array_equal(dist[variable].low, iv.space(source)[variable].low)
    env = gym.make("TriFingerPush-v0", intervention_space="paper", distribution=dist)
    frictions = set()
    for seed in range(5):
        env.reset(seed=seed)
        assert env.unwrapped.sim.block_friction == 1.0
        frictions.add(env.unwrapped.sim.floor_friction)
    assert len(frictions) == 5  # the floor's friction is drawn, the block's is not


def test_paper_distributions_match_table1():
    np.testing.assert_allclose(iv.distribution("paper_fixed")["block_size"].low, 0.075)
    np.testing.assert_allclose(iv.distribution("paper_fixed")["block_mass"].low, 0.15)
    np.testing.assert_allclose(iv.distribution("paper_fixed")["goal_position"].low, [0.08, PI / 2, 0.0375])
    size = iv.distribution("size_advanced")["block_size"]
    assert (size.low[0], size.high[0], size.isotropic) == (0.015, 0.095, False)
    assert iv.distribution("size_intermediate")["block_size"].isotropic
    assert iv.distribution("size_advanced_text")["block_size"].low[0] == 0.035
    goal = iv.distribution("goal_intermediate")["goal_position"]
    np.testing.assert_allclose([goal.low, goal.high], [[0.04, 0, 0.0375], [0.12, PI, 0.0375]])
    goal = iv.distribution("goal_advanced")["goal_position"]
    np.testing.assert_allclose([goal.low, goal.high], [[0, -PI, 0.0375], [0.15, PI, 0.0375]])
    mass = iv.distribution("mass_intermediate")["block_mass"]
    np.testing.assert_allclose([mass.low, mass.high], [[0.05], [0.25]])
    mass = iv.distribution("mass_advanced")["block_mass"]
    np.testing.assert_allclose([mass.low, mass.high], [[0.015], [0.5]])
    jitter = iv.distribution("paper_fixed_jitter")["joint_positions"]
    from trifinger_mj.sim import REST_JOINT_POSITIONS
    np.testing.assert_allclose([jitter.low, jitter.high], [REST_JOINT_POSITIONS - 0.02, REST_JOINT_POSITIONS + 0.02])
    for name in ("size", "goal", "mass"):  # every paper distribution fits the paper space
        iv.check_within(iv.distribution(f"{name}_ood"), iv.space("paper"), name)


def test_unknown_space_and_distribution_names():
    with pytest.raises(ValueError, match=r"unknown space 'C'.*'A', 'A_B'|unknown space 'C'"):
        iv.space("C")
    with pytest.raises(ValueError, match="unknown distribution 'size_huge'"):
        iv.distribution("size_huge")


@pytest.mark.parametrize(
    "values, message",
    [
        ({"block_colour": [1, 0, 0]}, r"unknown intervention variable 'block_colour'; allowed: \['block_friction'"),
        ({"block_size": [0.06, 0.07]}, r"block_size: expected 3 values, got 2"),
        ({"block_mass": [0.02, 0.03]}, r"block_mass: expected 1 values, got 2"),
        ({"block_mass": 5.0}, r"block_mass: value 5 is outside the allowed range \[0.015, 0.1\]"),
        ({"block_size": [0.06, 0.06, 0.2]}, r"block_size: value \[0.06, 0.06, 0.2\] is outside the allowed range"),
        ({"joint_positions": [2.0] * 9}, r"joint_positions: value .* is outside the allowed range"),
        ({"goal_position": [0.3, 0.0, float("nan")]},
         r"goal_position \(cylindrical r, theta, z .*\): value \[0.3, 0, nan\] is outside the allowed range "
         r"\[0, -3.142\] to \[0.15, 3.142\] with z resting on the table"),
        ({"goal_position": [0.05, 0.0, 0.0, 1.0]}, r"goal_position \(cylindrical .*\): expected 3 values \(or 2"),
        ({"block_position": [0.3, 0.0]}, r"block_position \(cylindrical r, theta about the arena centre, in m "
                                         r"and rad\): value \[0.3, 0\] is outside"),
        ({"block_mass": "heavy"}, r"block_mass: value 'heavy' is not numeric"),
        ({"block_mass": float("nan")}, r"block_mass: value nan is not finite"),
        ({"goal_size": [0.06] * 3}, r"goal_size is tied to block_size"),
        ({"goal_position": [0.05, 0.0, 0.2]}, r"goal_position \(.*\): z = 0.2 m does not rest the goal on the "
                                              r"table, .* give z = 0.0325 m \(half the goal's 0.065 m height\)"),
        ({"goal_position": [0.05, 0.0, 0.0325], "block_size": [0.07] * 3}, r"z = 0.0325 m does not rest the goal"),
    ],
)
def test_bad_interventions_raise_and_change_nothing(values, message):
    env = gym.make("TriFingerPush-v0")
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.full(9, 0.2, np.float32))
    before = _state(env)
    with pytest.raises(ValueError, match=message):
        env.unwrapped.do_intervention(values)
    _assert_same_state(before, _state(env))
    with pytest.raises(ValueError, match=message):
        env.reset(options={"interventions": values})
    _assert_same_state(before, _state(env))


def test_space_limits_what_can_be_intervened_on():
    env = gym.make("TriFingerPush-v0", intervention_space={"block_mass": [0.01, 0.2]})
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"block_size cannot be intervened on in this space; allowed: \['block_mass'\]"):
        env.unwrapped.do_intervention({"block_size": [0.06] * 3})


def test_a_distribution_may_not_raise_a_goal_the_space_keeps_on_the_floor():
    with pytest.raises(ValueError):
        gym.make("TriFingerPush-v0", distribution={"goal_position": [[0.0, -PI, 0.05], [0.1, PI, 0.05]]})


@pytest.mark.parametrize("space, r", [("A", 0.05), ("B", 0.13), ("A_B", 0.05), ("paper", 0.05)])
def test_a_resting_goal_is_spelled_the_same_in_every_space(space, r):
    env = gym.make("TriFingerPush-v0", intervention_space=space).unwrapped
    sim = env.sim
    on_table = [r * np.cos(0.5), r * np.sin(0.5), FLOOR_HEIGHT + 0.0325]  # half the 0.065 m goal
    for spelling in ([r, 0.5, float("nan")], [r, 0.5, None], [r, 0.5], [r, 0.5, 0.0325]):
        env.reset(seed=0, options={"interventions": {"goal_position": spelling}})
        np.testing.assert_allclose(sim.goal_position, on_table, atol=1e-12)
        env.reset(seed=0)
        checked = env.do_intervention({"goal_position": spelling})
        assert np.isnan(checked["goal_position"][2])  # every spelling means "resting"
        np.testing.assert_allclose(sim.goal_position, on_table, atol=1e-12)
        env.do_intervention({"block_size": [0.075] * 3})  # a resting goal stays on the table as it grows
        assert sim.goal_position[2] == pytest.approx(FLOOR_HEIGHT + 0.0375)
    # An explicit z is compared with the height the goal has after the intervention.
    env.reset(seed=0)
    env.do_intervention({"goal_position": [r, 0.5, 0.0375], "block_size": [0.075] * 3})
    assert sim.goal_position[2] == pytest.approx(FLOOR_HEIGHT + 0.0375)
    env.reset(seed=0, options={"interventions": {"goal_position": [r, 0.5, 0.0375], "block_size": [0.075] * 3}})
    assert sim.goal_position[2] == pytest.approx(FLOOR_HEIGHT + 0.0375)
    # A goal above the table: only a space with a height range admits it.
    env.reset(seed=0)
    if space == "paper":
        env.do_intervention({"goal_position": [r, 0.5, 0.1]})
        assert sim.goal_position[2] == pytest.approx(FLOOR_HEIGHT + 0.1)
    else:
        with pytest.raises(ValueError, match=r"z = 0.1 m does not rest the goal on the table"):
            env.do_intervention({"goal_position": [r, 0.5, 0.1]})


def test_a_resting_goal_must_fit_a_spaces_height_range():
    env = gym.make("TriFingerPush-v0", intervention_space={"goal_position": [[0.0, -PI, 0.05], [0.15, PI, 0.1]]})
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"resting on the table puts the goal's centre at z = 0.0325 m \(half its "
                                         r"height\), outside the allowed range 0.05 to 0.1 m"):
        env.unwrapped.do_intervention({"goal_position": [0.05, 0.0]})
    env.unwrapped.do_intervention({"goal_position": [0.05, 0.0, 0.06]})


def test_a_distributions_fixed_goal_height_on_the_table_reads_as_resting():
    dist = {"block_size": 0.075, "goal_position": [0.08, 1.0, 0.0375]}  # paper_fixed's spelling
    env = gym.make("TriFingerPush-v0", distribution=dist)  # space A_B keeps the goal resting
    env.reset(seed=0)
    assert env.unwrapped.sim.goal_position[2] == pytest.approx(FLOOR_HEIGHT + 0.0375)
    with pytest.raises(ValueError, match=r"distribution: goal_position \(cylindrical r, theta, z"):
        gym.make("TriFingerPush-v0", distribution={**dist, "block_size": [0.06, 0.075]})  # not every draw rests


def test_distribution_outside_space_fails_at_construction():
    with pytest.raises(ValueError, match=r"distribution: block_mass range \[0.015, 0.5\] is outside the allowed range"):
        gym.make("TriFingerPush-v0", distribution="mass_advanced")  # space A_B stops at 0.1 kg


def test_penetrating_block_is_rejected_and_state_restored():
    env = gym.make("TriFingerPush-v0")
    env.reset(seed=0)
    before = _state(env)
    theta = np.arctan2(0.1586, -0.0595)  # where finger 0's tip rests
    with pytest.raises(iv.InfeasibleInterventionError, match=r"the block penetrates .* cm \(at most 3.00 cm\)"):
        env.unwrapped.do_intervention({"block_position": [0.15, theta], "block_size": [0.095] * 3})
    _assert_same_state(before, _state(env))


def test_goal_outside_arena_is_rejected():
    env = gym.make("TriFingerPushGoal-v0")
    env.reset(seed=0)
    before = _state(env)
    with pytest.raises(iv.InfeasibleInterventionError, match=r"of the goal lies inside the arena"):
        env.unwrapped.do_intervention({"goal_position": [0.17, 0.0, 0.0375]})
    _assert_same_state(before, _state(env))
    env.unwrapped.do_intervention({"goal_position": [0.17, PI / 4, 0.0375]})  # the diagonal fits
    with pytest.raises(iv.InfeasibleInterventionError):
        env.reset(options={"interventions": {"goal_position": [0.17, 0.0, 0.0375]}})


def test_samplers_redraw_infeasible_goals():
    env = gym.make("TriFingerPush-v0", intervention_space="paper", distribution="goal_ood")
    low, high = np.array(iv.ARENA_LOW), np.array(iv.ARENA_HIGH)
    radii = []
    for seed in range(60):
        env.reset(seed=seed)
        sim = env.unwrapped.sim
        goal = sim.goal_position - [0, 0, FLOOR_HEIGHT]
        half = sim.goal_size / 2  # yaw only grows the box, so this underestimates what lies outside
        inside = np.prod(np.clip(np.minimum(goal + half, high) - np.maximum(goal - half, low), 0, None))
        assert inside / np.prod(2 * half) >= 0.5 - 1e-9 or abs(sim.goal_position[:2]).max() < 0.15
        radii.append(np.hypot(*sim.goal_position[:2]))
    assert max(radii) > 0.15  # beyond the training range


def test_reset_interventions_apply_and_goal_follows_block():
    env = gym.make("TriFingerPush-v0")
    obs, _ = env.reset(seed=0, options={"interventions": {
        "block_size": [0.06, 0.07, 0.08], "block_position": [0.05, 0.0], "block_yaw": 0.5,
        "goal_position": [0.1, PI / 2, float("nan")], "floor_friction": 0.7, "block_mass": 0.05}})
    sim = env.unwrapped.sim
    np.testing.assert_allclose(sim.block_size, [0.06, 0.07, 0.08])
    np.testing.assert_allclose(sim.goal_size, [0.06, 0.07, 0.08])
    np.testing.assert_allclose(sim.block_position, [0.05, 0.0, FLOOR_HEIGHT + 0.04], atol=1e-12)
    np.testing.assert_allclose(sim.goal_position, [0.0, 0.1, FLOOR_HEIGHT + 0.04], atol=1e-12)
    assert iv.yaw_of(sim.block_quat_wxyz) == pytest.approx(0.5)
    assert sim.block_mass == 0.05 and sim.floor_friction == 0.7
    # The next plain reset returns to the defaults.
    env.reset()
    np.testing.assert_allclose(sim.block_size, 0.065)
    assert sim.floor_friction == 0.5 and sim.block_mass == 0.02


def test_untied_goal_size():
    env = gym.make("TriFingerPush-v0", tie_goal_size=False)
    env.reset(seed=0)
    env.unwrapped.do_intervention({"goal_size": [0.06, 0.06, 0.09]})
    np.testing.assert_allclose(env.unwrapped.sim.goal_size, [0.06, 0.06, 0.09])
    np.testing.assert_allclose(env.unwrapped.sim.block_size, 0.065)
    assert env.unwrapped.sim.goal_position[2] == pytest.approx(FLOOR_HEIGHT + 0.045)  # still on the floor
    env.reset(seed=1)  # back to the default size, as every other variable
    np.testing.assert_allclose(env.unwrapped.sim.goal_size, 0.065)
    assert env.unwrapped.sim.goal_position[2] == pytest.approx(FLOOR_HEIGHT + 0.0325)


def test_goal_height_is_kept_when_only_its_yaw_changes():
    env = gym.make("TriFingerPush-v0", intervention_space="paper")
    env.reset(seed=0)
    env.unwrapped.do_intervention({"goal_position": [0.1, 0.0, 0.15]})
    env.unwrapped.do_intervention({"goal_yaw": 0.5})
    np.testing.assert_allclose(env.unwrapped.sim.goal_position, [0.1, 0.0, FLOOR_HEIGHT + 0.15], atol=1e-12)
    assert iv.yaw_of(env.unwrapped.sim.goal_quat_wxyz) == pytest.approx(0.5)


def test_mid_episode_intervention_keeps_reward_memory():
    env = gym.make("TriFingerPush-v0")
    env.reset(seed=0)
    task = env.unwrapped.task
    before = task._goal_distance
    env.unwrapped.do_intervention({"goal_position": [0.05, 0.0, float("nan")]})
    assert task._goal_distance == before
    _, _, _, _, info = env.step(np.zeros(9, np.float32))
    # The jump in goal distance shows up in the next reward, as in CausalWorld.
    assert abs(info["reward_block_to_goal"]) > 0.1


def test_sampling_is_uniform_within_bounds(rng):
    dist = iv.distribution("size_intermediate")
    draws = np.array([iv.sample(dist, rng)["block_size"] for _ in range(500)])
    assert np.all(draws >= 0.015) and np.all(draws <= 0.095)
    np.testing.assert_array_equal(draws[:, 0], draws[:, 1])  # isotropic: cubes
    draws = np.array([iv.sample(iv.distribution("size_advanced"), rng)["block_size"] for _ in range(500)])
    assert np.std(draws[:, 0] - draws[:, 1]) > 0.01  # independent edges
    assert abs(draws.mean() - 0.055) < 0.005


def test_inline_spaces_parse_like_the_yaml():
    space = iv.as_space({"block_size": [0.02, 0.05], "block_position": [[0.0, -1.0], [0.1, 1.0]], "block_mass": 0.1})
    np.testing.assert_allclose(space["block_size"].high, [0.05] * 3)
    np.testing.assert_allclose(space["block_position"].low, [0.0, -1.0])
    assert space["block_mass"].describe() == "fixed at 0.1"
    with pytest.raises(ValueError, match="low .* exceeds high"):
        iv.as_space({"block_mass": [0.2, 0.1]})
    with pytest.raises(ValueError, match="block_size: 2 values given, expected 3"):
        iv.as_space({"block_size": [[0.01, 0.02], [0.03, 0.04]]})


def test_observation_after_an_intervention_shows_it():
    env = gym.make("TriFingerPush-v0")
    env.reset(seed=0)
    env.unwrapped.do_intervention({"block_size": [0.065, 0.065, 0.09]})
    obs = env.unwrapped.observation()
    assert obs[31] == pytest.approx(2 * 0.06 / 0.07 - 1) and obs[48] == obs[31]  # block and tied goal height
    assert obs[34] == pytest.approx(2 * 0.045 / 0.5 - 1, abs=1e-6)  # put back on the table
