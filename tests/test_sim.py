"""The MJCF model against the spec: kinematics, control response, in-place resizing."""

import mujoco
import numpy as np
import pytest

from trifinger_mj.paths import asset
from trifinger_mj.sim import (
    FLOOR_HEIGHT,
    JOINT_TARGET_HIGH,
    JOINT_TARGET_LOW,
    PHYSICS_DT,
    REST_JOINT_POSITIONS,
    TriFingerSim,
    box_inertia,
    joint_targets_to_normalized,
    normalized_to_joint_targets,
)

pytestmark = pytest.mark.unit

SPEC_REST_TIPS_XY = np.array([[-0.0595, 0.1586], [0.1671, -0.0278], [-0.1077, -0.1308]])
SPEC_REST_TIP_Z = 0.0669


def test_rest_pose_fingertips_within_1mm_of_spec():
    sim = TriFingerSim()
    np.testing.assert_allclose(sim.joint_positions, REST_JOINT_POSITIONS)
    tips = sim.fingertip_positions
    assert np.abs(tips[:, :2] - SPEC_REST_TIPS_XY).max() < 1e-3
    assert np.abs(tips[:, 2] - SPEC_REST_TIP_Z).max() < 1e-3
    assert np.abs(tips[:, 2] - FLOOR_HEIGHT - 0.0559).max() < 1e-3


def test_model_structure():
    model = mujoco.MjModel.from_xml_path(str(asset("scene.xml")))
    assert model.opt.timestep == PHYSICS_DT
    assert model.nu == 9 and model.nq == 9 + 7
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 0], JOINT_TARGET_LOW)
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], JOINT_TARGET_HIGH)
    np.testing.assert_allclose(model.actuator_forcerange, np.tile([-0.36, 0.36], (9, 1)))
    np.testing.assert_allclose(model.actuator_gainprm[:, 0], 10.0)
    np.testing.assert_allclose(-model.actuator_biasprm[:, 2], np.tile([0.1, 0.3, 0.001], 3))
    masses = [model.body(f"finger_{link}_link_0").mass[0] for link in ("upper", "middle", "lower", "tip")]
    np.testing.assert_allclose(masses, [0.14854, 0.14854, 0.0307, 0.01])
    # Joint order: upper, middle, lower of fingers 0, 120, 240.
    assert [model.joint(i).name for i in range(9)][:3] == [
        "finger_base_to_upper_joint_0", "finger_upper_to_middle_joint_0", "finger_middle_to_lower_joint_0"]


def test_action_mapping_is_affine_and_clipped():
    np.testing.assert_allclose(normalized_to_joint_targets(-np.ones(9)), JOINT_TARGET_LOW)
    np.testing.assert_allclose(normalized_to_joint_targets(np.ones(9)), JOINT_TARGET_HIGH)
    np.testing.assert_allclose(normalized_to_joint_targets(np.zeros(9)), (JOINT_TARGET_LOW + JOINT_TARGET_HIGH) / 2)
    np.testing.assert_allclose(normalized_to_joint_targets(5 * np.ones(9)), JOINT_TARGET_HIGH)


def test_ctrl_clamping_equals_clipping_the_action():
    """The env writes unclipped targets into ctrl; MuJoCo's ctrlrange clamp must equal CausalWorld's clip."""
    a, b = TriFingerSim(), TriFingerSim()
    action = np.linspace(-3, 3, 9)
    for _ in range(20):
        a.step(action)
        b.step(np.clip(action, -1, 1))
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)


def _step_response() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Free-space response from rest to targets (0.3, 0.9, -1.2), held at 250 Hz for 1 s."""
    sim = TriFingerSim(skip_frame=1)
    sim.set_block_pose(np.array([0.2, 0.0, 0.1]), np.array([1.0, 0, 0, 0]))  # out of the way
    sim.forward()
    start = sim.joint_positions[:3].copy()
    target = np.tile([0.3, 0.9, -1.2], 3)
    unit = (target - normalized_to_joint_targets(np.zeros(9))) / (0.5 * (JOINT_TARGET_HIGH - JOINT_TARGET_LOW))
    trajectory = []
    for _ in range(250):
        sim.step(unit)
        trajectory.append(sim.joint_positions[:3].copy())
    return start, target[:3], np.array(trajectory)


def test_step_response_close_to_causalworld():
    start, target, trajectory = _step_response()
    time = np.arange(1, 251) * PHYSICS_DT
    fraction = (trajectory - start) / (target - start)
    rise_upper = time[np.argmax(fraction[:, 0] >= 0.9)]
    rise_lower = time[np.argmax(fraction[:, 2] >= 0.9)]
    # Spec: upper 90 % in about 0.12 s, no overshoot; lower 90 % in about 0.05 s, 4 % overshoot.
    assert 0.09 <= rise_upper <= 0.15, rise_upper
    assert fraction[:, 0].max() < 1.03
    assert 0.035 <= rise_lower <= 0.07, rise_lower
    assert 1.0 < fraction[:, 2].max() < 1.10
    # Spec: the middle joint sags about 0.012 rad under gravity at steady state.
    assert 0.008 <= target[1] - trajectory[-1, 1] <= 0.016


def test_torque_is_clipped_at_036():
    sim = TriFingerSim()
    sim.step(np.ones(9))
    assert np.abs(sim.data.actuator_force).max() <= 0.36 + 1e-9
    assert np.isclose(np.abs(sim.data.actuator_force).max(), 0.36)


def test_torque_limited_share_counts_saturated_actuators():
    sim = TriFingerSim()
    rest_action = joint_targets_to_normalized(REST_JOINT_POSITIONS)
    np.testing.assert_allclose(normalized_to_joint_targets(rest_action), REST_JOINT_POSITIONS, atol=1e-6)
    sim.step(rest_action)  # holding the rest pose takes far less than the motors' limit
    assert sim.torque_limited_share() == 0.0
    sim.step(np.ones(9))  # every target jumps to the top of its range: every motor pushes at its limit
    assert sim.torque_limited_share() == 1.0


def test_max_target_step_moves_targets_gradually_and_keeps_motors_off_their_limit():
    sim = TriFingerSim(max_target_step=0.03)
    start = np.tile([0.1, 0.6, -0.9], 3)
    sim.set_joint_positions(start)  # an intervention on the joints also moves the targets there
    sim.forward()
    sim.step(np.ones(9))  # asks for the top of every range at once
    np.testing.assert_allclose(sim.data.ctrl, start + 0.03)
    assert sim.torque_limited_share() == 0.0  # 10 Nm/rad x 0.03 rad stays under the 0.36 Nm limit
    targets = normalized_to_joint_targets(np.zeros(9))
    previous = sim.data.ctrl.copy()
    for _ in range(200):
        sim.step(np.zeros(9))
        assert np.abs(sim.data.ctrl - previous).max() <= 0.03 + 1e-12
        previous = sim.data.ctrl.copy()
    np.testing.assert_allclose(sim.data.ctrl, targets)  # reached, not stuck at the limit
    sim.reset()
    np.testing.assert_allclose(sim.data.ctrl, REST_JOINT_POSITIONS, atol=1e-7)  # the next episode starts at rest


def test_without_max_target_step_targets_jump():
    sim = TriFingerSim()
    sim.step(np.ones(9))
    np.testing.assert_allclose(sim.data.ctrl, JOINT_TARGET_HIGH)


def _compiled_with_block(size: np.ndarray, mass: float) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(asset("scene.xml")))
    spec.geom("block").size = size / 2
    body = spec.body("block")
    body.mass = mass
    body.inertia = box_inertia(mass, size)
    body.pos = [0, -0.08, FLOOR_HEIGHT + size[2] / 2]
    return spec.compile()


@pytest.mark.parametrize("size, mass", [(np.array([0.04, 0.09, 0.05]), 0.3), (np.array([0.02, 0.02, 0.02]), 0.015)])
def test_in_place_resize_matches_fresh_compile(size, mass, rng):
    sim = TriFingerSim()
    sim.set_block(size, mass)
    sim.reset()
    fresh = _compiled_with_block(size, mass)
    data = mujoco.MjData(fresh)
    mujoco.mj_resetDataKeyframe(fresh, data, fresh.key("home").id)
    data.qpos[sim._block_qpos + 2] = FLOOR_HEIGHT + size[2] / 2
    mujoco.mj_forward(fresh, data)
    for name in ("body_subtreemass", "body_invweight0", "dof_invweight0", "geom_rbound", "geom_aabb", "body_inertia"):
        np.testing.assert_allclose(getattr(sim.model, name), getattr(fresh, name), rtol=1e-9, atol=1e-12, err_msg=name)
    # Push the block around: the trajectories must agree.
    actions = rng.uniform(-1, 1, (100, 9))
    for action in actions:
        sim.step(action)
        data.ctrl[:] = normalized_to_joint_targets(action)
        mujoco.mj_step(fresh, data, nstep=sim.skip_frame)
    np.testing.assert_allclose(sim.data.qpos, data.qpos, atol=1e-9)


def test_set_block_keeps_the_state():
    sim = TriFingerSim()
    for _ in range(5):
        sim.step(np.full(9, 0.3))
    qpos, qvel = sim.data.qpos.copy(), sim.data.qvel.copy()
    sim.set_block(np.array([0.05, 0.06, 0.07]), 0.1)
    np.testing.assert_array_equal(sim.data.qpos, qpos)
    np.testing.assert_array_equal(sim.data.qvel, qvel)


def test_friction_pairs_follow_pybullet_products():
    sim = TriFingerSim()
    model = sim.model
    friction = {model.pair(i).name: model.pair_friction[i, 0] for i in range(model.npair)}
    assert friction["block_floor"] == pytest.approx(1.0 * 0.5)
    assert friction["block_finger_tip_0"] == pytest.approx(1.0 * 0.5)
    assert friction["finger_tip_0_floor"] == pytest.approx(0.5 * 0.5)
    sim.set_friction(0.4, 0.7)
    friction = {model.pair(i).name: model.pair_friction[i, 0] for i in range(model.npair)}
    assert friction["block_floor"] == pytest.approx(0.28)
    assert friction["block_finger_lower_120"] == pytest.approx(0.2)
    assert friction["block_wall_03"] == pytest.approx(0.2)
    assert friction["finger_middle_240_floor"] == pytest.approx(0.35)


def test_invalid_skip_frame():
    with pytest.raises(ValueError, match="skip_frame"):
        TriFingerSim(skip_frame=0)


@pytest.mark.parametrize("step", [0.0, -0.01, "0.03"])
def test_invalid_max_target_step(step):
    with pytest.raises(ValueError, match=rf"max_target_step must be positive .* got {step!r}"):
        TriFingerSim(max_target_step=step)


def test_wall_keeps_the_block_in_the_arena():
    sim = TriFingerSim()
    sim.set_block_pose(np.array([0.18, 0.0, FLOOR_HEIGHT + 0.0325]), np.array([1.0, 0, 0, 0]))
    sim.data.qvel[sim._block_qvel] = 2.0  # thrown outward at 2 m/s
    for _ in range(25):
        sim.step(np.zeros(9))
    assert np.hypot(*sim.block_position[:2]) < 0.242 - 0.0325 + 2e-3
    assert sim.block_position[2] > FLOOR_HEIGHT


def test_positions_after_a_step_belong_to_the_new_joint_and_block_state():
    """mj_step computes positions before it integrates; the sim brings them up to date after."""
    sim = TriFingerSim()
    rng = np.random.default_rng(0)
    fresh = mujoco.MjData(sim.model)
    for _ in range(20):
        sim.step(rng.uniform(-1, 1, 9))
        fresh.qpos[:], fresh.mocap_pos[:], fresh.mocap_quat[:] = sim.data.qpos, sim.data.mocap_pos, sim.data.mocap_quat
        mujoco.mj_kinematics(sim.model, fresh)
        np.testing.assert_array_equal(sim.fingertip_positions, fresh.site_xpos[sim._tips])
        np.testing.assert_array_equal(sim.block_rotation, fresh.xmat[sim._block_body].reshape(3, 3))
