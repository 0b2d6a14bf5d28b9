"""The simulated TriFinger edu and its stage: model loading, block resizing, PD control, raw state.

Everything here is in SI units and world coordinates; task.py turns it into CausalWorld's normalized,
floor-relative observation.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Real

import mujoco
import numpy as np

from trifinger_mj.paths import asset

PHYSICS_DT = 0.004  # s, CausalWorld's 250 Hz
FLOOR_HEIGHT = 0.011  # m, the table top; every z in the observation is measured from here
FINGER_ANGLES = (0, 120, 240)  # CausalWorld's finger order
NUM_JOINTS = 9

# Joint targets reachable by an action of -1 and +1 (upper, middle, lower joint of each finger).
JOINT_TARGET_LOW = np.tile([-1.57, -1.2, -3.0], 3)
JOINT_TARGET_HIGH = np.tile([1.0, 1.57, 3.0], 3)
REST_JOINT_POSITIONS = np.tile([0.0, np.pi / 4, -np.pi / 4], 3)
_ACTION_SCALE = 0.5 * (JOINT_TARGET_HIGH - JOINT_TARGET_LOW)
_ACTION_OFFSET = 0.5 * (JOINT_TARGET_HIGH + JOINT_TARGET_LOW)

# Friction as PyBullet simulates it: the product of both bodies' coefficients.
FINGER_LINK_FRICTION = 0.5
WALL_FRICTION = 0.5
DEFAULT_BLOCK_FRICTION = 1.0
DEFAULT_FLOOR_FRICTION = 0.5

DEFAULT_BLOCK_SIZE = np.full(3, 0.065)
DEFAULT_BLOCK_MASS = 0.02

_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


@dataclass
class Snapshot:
    """Everything an intervention can change, so that a rejected one can be undone."""

    state: np.ndarray
    block_size: np.ndarray
    block_mass: float
    goal_size: np.ndarray
    block_friction: float
    floor_friction: float


def box_inertia(mass: float, size: np.ndarray) -> np.ndarray:
    """Principal moments of a solid cuboid with full edge lengths `size`."""
    sx, sy, sz = np.square(size)
    return mass / 12.0 * np.array([sy + sz, sx + sz, sx + sy])


class TriFingerSim:
    """MuJoCo model and data of the robot, block and goal, with CausalWorld's control timing.

    Block size and mass are changed in place (no recompilation): geom size, body mass and inertia are
    written, then `mj_setConst` recomputes the derived constants and collision bounds.
    """

    def __init__(self, skip_frame: int = 10, scene: str = "scene.xml", max_target_step: float | None = None) -> None:
        if not isinstance(skip_frame, (int, np.integer)) or skip_frame < 1:
            raise ValueError(f"skip_frame must be a positive integer, got {skip_frame!r}")
        if max_target_step is not None and not (isinstance(max_target_step, Real) and max_target_step > 0):
            raise ValueError(f"max_target_step must be positive (rad per env step) or None, got {max_target_step!r}")
        self.model = mujoco.MjModel.from_xml_path(str(asset(scene)))
        self.data = mujoco.MjData(self.model)
        self.skip_frame = int(skip_frame)
        self.max_target_step = None if max_target_step is None else float(max_target_step)
        if abs(self.model.opt.timestep - PHYSICS_DT) > 1e-12:
            raise ValueError(f"{scene} has timestep {self.model.opt.timestep}, expected {PHYSICS_DT}")

        model = self.model
        self._home_key = model.key("home").id
        self._block_body = model.body("block").id
        self._block_geom = model.geom("block").id
        self._goal_geom = model.geom("goal").id
        self._goal_mocap = model.body_mocapid[model.body("goal").id]
        block_joint = model.joint("block_joint")
        self._block_qpos = int(block_joint.qposadr[0])
        self._block_qvel = int(block_joint.dofadr[0])
        tip_sites = [model.site(f"fingertip_{a}").id for a in FINGER_ANGLES]
        if tip_sites != list(range(tip_sites[0], tip_sites[0] + 3)):
            raise ValueError("fingertip sites must be consecutive in the model")
        self._tips = slice(tip_sites[0], tip_sites[0] + 3)

        pair_names = [model.pair(i).name for i in range(model.npair)]
        self._pairs_block_floor = [i for i, n in enumerate(pair_names) if n == "block_floor"]
        self._pairs_block_finger = [i for i, n in enumerate(pair_names) if n.startswith("block_finger_")]
        self._pairs_block_wall = [i for i, n in enumerate(pair_names) if n.startswith("block_wall_")]
        self._pairs_finger_floor = [i for i, n in enumerate(pair_names) if n.endswith("_floor") and n.startswith("finger_")]

        self.block_size = np.full(3, np.nan)  # unset, so that set_block below writes the model
        self.block_mass = DEFAULT_BLOCK_MASS
        self.goal_size = DEFAULT_BLOCK_SIZE.copy()
        self.block_friction = DEFAULT_BLOCK_FRICTION
        self.floor_friction = DEFAULT_FLOOR_FRICTION
        self._state_buffer = np.empty(mujoco.mj_stateSize(model, _STATE_SPEC))
        self._bind_views()
        # Live views of the counters MuJoCo raises when it resets a diverged simulation.
        self._divergence_warnings = [
            self.data.warning[int(w)]
            for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)
        ]
        self.set_block(DEFAULT_BLOCK_SIZE, DEFAULT_BLOCK_MASS)
        self.set_goal_size(DEFAULT_BLOCK_SIZE)
        self.set_friction(DEFAULT_BLOCK_FRICTION, DEFAULT_FLOOR_FRICTION)
        self.reset()

    # ----------------------------------------------------------------------------------------- control
    @property
    def control_dt(self) -> float:
        """Seconds of simulated time per env step."""
        return PHYSICS_DT * self.skip_frame

    def step(self, action: np.ndarray) -> None:
        """Hold the joint targets of a normalized action for skip_frame physics steps.

        CausalWorld clips the action to [-1, 1] and maps it affinely onto the target range; here the map
        is written into ctrl and MuJoCo clamps ctrl to ctrlrange, which is the same as clipping first.
        The PD law runs inside MuJoCo.

        With `max_target_step` set (not CausalWorld's interface), each target moves at most that far
        from the previous one per env step; reset and joint-position interventions set the targets to
        the joints' positions, so the limit holds from the first step.
        """
        self.data.ctrl[:] = joint_targets(action, self.data.ctrl, self.max_target_step)
        self.advance()

    def advance(self) -> None:
        """skip_frame physics steps under the joint targets in ctrl (step, once it has written them)."""
        mujoco.mj_step(self.model, self.data, nstep=self.skip_frame)
        # mj_step computes positions before it integrates: without this, fingertips and block rotation
        # would lag the joints and block by one physics step (up to 1 cm and 0.08 in a rotation entry).
        mujoco.mj_kinematics(self.model, self.data)

    def reset(self) -> None:
        """Home pose, block at its default start, goal at its default pose; keeps sizes and masses."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, self._home_key)
        self.data.qpos[self._block_qpos + 2] = self.block_size[2] / 2 + FLOOR_HEIGHT
        self.data.mocap_pos[self._goal_mocap, 2] = self.goal_size[2] / 2 + FLOOR_HEIGHT
        mujoco.mj_forward(self.model, self.data)

    # ----------------------------------------------------------------------------------- parameters
    def set_block(self, size: np.ndarray, mass: float) -> None:
        """Resize and reweigh the block in place; keeps the current state."""
        size = np.asarray(size, dtype=float)
        if np.array_equal(size, self.block_size) and mass == self.block_mass:
            return
        self.block_size = size.copy()
        self.block_mass = float(mass)
        self.model.geom_size[self._block_geom] = size / 2
        self.model.body_mass[self._block_body] = mass
        self.model.body_inertia[self._block_body] = box_inertia(mass, size)
        # mj_setConst uses data as scratch space: keep the state across it.
        mujoco.mj_getState(self.model, self.data, self._state_buffer, _STATE_SPEC)
        mujoco.mj_setConst(self.model, self.data)
        mujoco.mj_setState(self.model, self.data, self._state_buffer, _STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)

    def set_goal_size(self, size: np.ndarray) -> None:
        """Resize the visual-only goal silhouette."""
        size = np.asarray(size, dtype=float)
        self.goal_size = size.copy()
        self.model.geom_size[self._goal_geom] = size / 2
        self.model.geom_rbound[self._goal_geom] = float(np.linalg.norm(size / 2))
        self.model.geom_aabb[self._goal_geom, 3:] = size / 2

    def set_friction(self, block: float, floor: float) -> None:
        """Block and floor friction coefficients; each contact pair gets PyBullet's product."""
        self.block_friction = float(block)
        self.floor_friction = float(floor)
        pair_friction = self.model.pair_friction
        pair_friction[self._pairs_block_floor, :2] = block * floor
        pair_friction[self._pairs_block_finger, :2] = block * FINGER_LINK_FRICTION
        pair_friction[self._pairs_block_wall, :2] = block * WALL_FRICTION
        pair_friction[self._pairs_finger_floor, :2] = floor * FINGER_LINK_FRICTION

    # -------------------------------------------------------------------------------------- poses
    def set_joint_positions(self, positions: np.ndarray) -> None:
        """Place the fingers at rest at `positions` and hold them there."""
        self.data.qpos[:NUM_JOINTS] = positions
        self.data.qvel[:NUM_JOINTS] = 0.0
        self.data.ctrl[:] = positions

    def set_block_pose(self, position: np.ndarray, quat_wxyz: np.ndarray) -> None:
        """Place the block (centre in world coordinates) at rest."""
        adr = self._block_qpos
        self.data.qpos[adr : adr + 3] = position
        self.data.qpos[adr + 3 : adr + 7] = quat_wxyz
        self.data.qvel[self._block_qvel : self._block_qvel + 6] = 0.0

    def set_goal_pose(self, position: np.ndarray, quat_wxyz: np.ndarray) -> None:
        self.data.mocap_pos[self._goal_mocap] = position
        self.data.mocap_quat[self._goal_mocap] = quat_wxyz

    def forward(self) -> None:
        """Recompute positions and contacts after poses were written."""
        mujoco.mj_forward(self.model, self.data)

    # -------------------------------------------------------------------------------------- state
    def _bind_views(self) -> None:
        """Views into MjData, bound once: the env reads them every step."""
        qpos, qvel, b, v = self.data.qpos, self.data.qvel, self._block_qpos, self._block_qvel
        self.joint_positions = qpos[:NUM_JOINTS]
        self.joint_velocities = qvel[:NUM_JOINTS]
        self.fingertip_positions = self.data.site_xpos[self._tips]  # (3, 3), CausalWorld's finger order
        self.block_position = qpos[b : b + 3]  # centre, world frame
        self.block_quat_wxyz = qpos[b + 3 : b + 7]
        self.block_linear_velocity = qvel[v : v + 3]  # world frame
        self._block_angular_velocity_local = qvel[v + 3 : v + 6]
        self.block_rotation = self.data.xmat[self._block_body].reshape(3, 3)
        self.goal_position = self.data.mocap_pos[self._goal_mocap]
        self.goal_quat_wxyz = self.data.mocap_quat[self._goal_mocap]
        self.goal_rotation = self.data.xmat[self.model.body("goal").id].reshape(3, 3)

    def torque_limited_share(self) -> float:
        """Share of the nine actuators at their torque limit now: the PD law asks for more than the motor's
        0.36 Nm, so the finger's motion no longer depends on how far the target is."""
        limit = self.model.actuator_forcerange[:, 1]
        return float(np.mean(np.abs(self.data.actuator_force) >= 0.999 * limit))

    def block_angular_velocity(self) -> np.ndarray:
        """World-frame angular velocity (MuJoCo's free joint stores it in the body frame)."""
        return self.block_rotation @ self._block_angular_velocity_local

    def max_penetration(self) -> tuple[float, float]:
        """Deepest penetration (m, positive) of any block contact and of any robot-only contact."""
        block_depth = robot_depth = 0.0
        contact = self.data.contact
        for i in range(self.data.ncon):
            depth = -contact.dist[i]
            if contact.geom[i, 0] == self._block_geom or contact.geom[i, 1] == self._block_geom:
                block_depth = max(block_depth, depth)
            else:
                robot_depth = max(robot_depth, depth)
        return block_depth, robot_depth

    def diverged(self) -> bool:
        """Whether MuJoCo found non-finite or huge positions, velocities or accelerations (and reset itself)."""
        return any(w.number for w in self._divergence_warnings)

    def physics_warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised so far (bad accelerations, full contact buffers, ...) by name."""
        return {
            mujoco.mjtWarning(i).name: int(self.data.warning[i].number)
            for i in range(mujoco.mjtWarning.mjNWARNING)
            if self.data.warning[i].number > 0
        }

    # --------------------------------------------------------------------------------- snapshots
    def snapshot(self) -> Snapshot:
        state = np.empty(mujoco.mj_stateSize(self.model, _STATE_SPEC))
        mujoco.mj_getState(self.model, self.data, state, _STATE_SPEC)
        return Snapshot(
            state, self.block_size.copy(), self.block_mass, self.goal_size.copy(),
            self.block_friction, self.floor_friction,
        )

    def restore(self, snapshot: Snapshot) -> None:
        self.set_block(snapshot.block_size, snapshot.block_mass)
        self.set_goal_size(snapshot.goal_size)
        self.set_friction(snapshot.block_friction, snapshot.floor_friction)
        mujoco.mj_setState(self.model, self.data, snapshot.state, _STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)


def joint_targets(actions: np.ndarray, previous: np.ndarray | None, max_target_step: float | None) -> np.ndarray:
    """The ctrl TriFingerSim.step holds for normalized actions, one [9] or a batch [K, 9], after the targets
    `previous` (the ctrl now, same shape): CausalWorld's map, each target moved at most max_target_step."""
    if max_target_step is None:  # unclipped: MuJoCo clamps ctrl to ctrlrange, the same as clipping first
        return actions * _ACTION_SCALE + _ACTION_OFFSET
    return np.clip(normalized_to_joint_targets(actions), previous - max_target_step, previous + max_target_step)


def normalized_to_joint_targets(action: np.ndarray) -> np.ndarray:
    """CausalWorld's affine map from an action in [-1, 1]^9 (clipped) to joint targets in rad."""
    return np.clip(action, -1.0, 1.0) * _ACTION_SCALE + _ACTION_OFFSET


def joint_targets_to_normalized(targets: np.ndarray) -> np.ndarray:
    """The inverse map: joint targets in rad to the action in [-1, 1]^9 that asks for them (float32)."""
    return np.clip((targets - _ACTION_OFFSET) / _ACTION_SCALE, -1.0, 1.0).astype(np.float32)
