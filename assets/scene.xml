<!--
  The CausalWorld stage around a TriFinger edu: a table top at z = 0.011 m, a circular wall (inner radius
  0.242 m, 0.25 m tall) built from boxes because MuJoCo collides meshes by their convex hull, one cuboid
  block and a visual-only goal silhouette.

  Friction: PyBullet multiplies the two bodies' coefficients (finger links 0.5, block 1.0, floor and wall
  0.5), so every contact that matters is an explicit pair carrying the product. The block pairs are
  rewritten by trifinger_mj.sim when block or floor friction is intervened on. The wall touches only the
  block: a stretched finger can reach it above the block, but testing the fingers against it cost
  about 10 % of env throughput (docs/differences.md).
-->
<mujoco model="trifinger_edu_stage">
  <include file="trifinger_edu.xml"/>

  <option timestep="0.004" integrator="implicitfast" cone="pyramidal" gravity="0 0 -9.81"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0"/>
  </visual>

  <default>
    <default class="stage">
      <geom contype="0" conaffinity="0" condim="3"/>
      <default class="wall">
        <geom type="box" group="2" rgba="0.55 0.5 0.45 0.35"/>
      </default>
    </default>
    <default class="block_contact">
      <pair condim="3"/>
    </default>
    <default class="robot_contact">
      <pair condim="3"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.35 0.38" rgb2="0.3 0.3 0.33" width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="8 8"/>
  </asset>

  <worldbody>
    <light name="top" pos="0 0 1.2" dir="0 0 -1" directional="true" castshadow="false"/>
    <camera name="overhead" pos="0 0 0.9" xyaxes="1 0 0 0 1 0"/>
    <camera name="perspective" pos="0.5 -0.5 0.5" xyaxes="0.7071 0.7071 0 -0.35 0.35 0.87"/>
    <geom name="floor" class="stage" type="plane" pos="0 0 0.011" size="0.4 0.4 0.01" material="table"/>
    <geom name="wall_00" class="wall" pos="0.24700 0.00000 0.136" euler="0 0 0.00000" size="0.005 0.0332 0.125"/>
    <geom name="wall_01" class="wall" pos="0.23858 0.06393 0.136" euler="0 0 0.26180" size="0.005 0.0332 0.125"/>
    <geom name="wall_02" class="wall" pos="0.21391 0.12350 0.136" euler="0 0 0.52360" size="0.005 0.0332 0.125"/>
    <geom name="wall_03" class="wall" pos="0.17466 0.17466 0.136" euler="0 0 0.78540" size="0.005 0.0332 0.125"/>
    <geom name="wall_04" class="wall" pos="0.12350 0.21391 0.136" euler="0 0 1.04720" size="0.005 0.0332 0.125"/>
    <geom name="wall_05" class="wall" pos="0.06393 0.23858 0.136" euler="0 0 1.30900" size="0.005 0.0332 0.125"/>
    <geom name="wall_06" class="wall" pos="0.00000 0.24700 0.136" euler="0 0 1.57080" size="0.005 0.0332 0.125"/>
    <geom name="wall_07" class="wall" pos="-0.06393 0.23858 0.136" euler="0 0 1.83260" size="0.005 0.0332 0.125"/>
    <geom name="wall_08" class="wall" pos="-0.12350 0.21391 0.136" euler="0 0 2.09440" size="0.005 0.0332 0.125"/>
    <geom name="wall_09" class="wall" pos="-0.17466 0.17466 0.136" euler="0 0 2.35619" size="0.005 0.0332 0.125"/>
    <geom name="wall_10" class="wall" pos="-0.21391 0.12350 0.136" euler="0 0 2.61799" size="0.005 0.0332 0.125"/>
    <geom name="wall_11" class="wall" pos="-0.23858 0.06393 0.136" euler="0 0 2.87979" size="0.005 0.0332 0.125"/>
    <geom name="wall_12" class="wall" pos="-0.24700 0.00000 0.136" euler="0 0 3.14159" size="0.005 0.0332 0.125"/>
    <geom name="wall_13" class="wall" pos="-0.23858 -0.06393 0.136" euler="0 0 3.40339" size="0.005 0.0332 0.125"/>
    <geom name="wall_14" class="wall" pos="-0.21391 -0.12350 0.136" euler="0 0 3.66519" size="0.005 0.0332 0.125"/>
    <geom name="wall_15" class="wall" pos="-0.17466 -0.17466 0.136" euler="0 0 3.92699" size="0.005 0.0332 0.125"/>
    <geom name="wall_16" class="wall" pos="-0.12350 -0.21391 0.136" euler="0 0 4.18879" size="0.005 0.0332 0.125"/>
    <geom name="wall_17" class="wall" pos="-0.06393 -0.23858 0.136" euler="0 0 4.45059" size="0.005 0.0332 0.125"/>
    <geom name="wall_18" class="wall" pos="-0.00000 -0.24700 0.136" euler="0 0 4.71239" size="0.005 0.0332 0.125"/>
    <geom name="wall_19" class="wall" pos="0.06393 -0.23858 0.136" euler="0 0 4.97419" size="0.005 0.0332 0.125"/>
    <geom name="wall_20" class="wall" pos="0.12350 -0.21391 0.136" euler="0 0 5.23599" size="0.005 0.0332 0.125"/>
    <geom name="wall_21" class="wall" pos="0.17466 -0.17466 0.136" euler="0 0 5.49779" size="0.005 0.0332 0.125"/>
    <geom name="wall_22" class="wall" pos="0.21391 -0.12350 0.136" euler="0 0 5.75959" size="0.005 0.0332 0.125"/>
    <geom name="wall_23" class="wall" pos="0.23858 -0.06393 0.136" euler="0 0 6.02139" size="0.005 0.0332 0.125"/>

    <body name="block" pos="0 -0.08 0.0435">
      <freejoint name="block_joint"/>
      <!-- Size and mass are rewritten per episode by trifinger_mj.sim (geom_size, body_mass, body_inertia, mj_setConst). -->
      <inertial pos="0 0 0" mass="0.02" diaginertia="1.40833e-05 1.40833e-05 1.40833e-05"/>
      <geom name="block" class="stage" type="box" size="0.0325 0.0325 0.0325" rgba="0.8 0.15 0.15 1"/>
    </body>

    <body name="goal" mocap="true" pos="0 0.08 0.0435">
      <geom name="goal" class="stage" type="box" size="0.0325 0.0325 0.0325" group="1" rgba="0.15 0.8 0.15 0.35"/>
    </body>
  </worldbody>

  <contact>
    <pair name="block_floor" class="block_contact" geom1="block" geom2="floor" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_finger_middle_0" class="block_contact" geom1="block" geom2="finger_middle_collision_0" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_finger_lower_0" class="block_contact" geom1="block" geom2="finger_lower_collision_0" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_finger_tip_0" class="block_contact" geom1="block" geom2="finger_tip_collision_0" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_finger_middle_120" class="block_contact" geom1="block" geom2="finger_middle_collision_120" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_finger_lower_120" class="block_contact" geom1="block" geom2="finger_lower_collision_120" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_finger_tip_120" class="block_contact" geom1="block" geom2="finger_tip_collision_120" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_finger_middle_240" class="block_contact" geom1="block" geom2="finger_middle_collision_240" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_finger_lower_240" class="block_contact" geom1="block" geom2="finger_lower_collision_240" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_finger_tip_240" class="block_contact" geom1="block" geom2="finger_tip_collision_240" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_00" class="block_contact" geom1="block" geom2="wall_00" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_01" class="block_contact" geom1="block" geom2="wall_01" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_02" class="block_contact" geom1="block" geom2="wall_02" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_03" class="block_contact" geom1="block" geom2="wall_03" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_04" class="block_contact" geom1="block" geom2="wall_04" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_05" class="block_contact" geom1="block" geom2="wall_05" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_06" class="block_contact" geom1="block" geom2="wall_06" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_07" class="block_contact" geom1="block" geom2="wall_07" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_08" class="block_contact" geom1="block" geom2="wall_08" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_09" class="block_contact" geom1="block" geom2="wall_09" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_10" class="block_contact" geom1="block" geom2="wall_10" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_11" class="block_contact" geom1="block" geom2="wall_11" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_12" class="block_contact" geom1="block" geom2="wall_12" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_13" class="block_contact" geom1="block" geom2="wall_13" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_14" class="block_contact" geom1="block" geom2="wall_14" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_15" class="block_contact" geom1="block" geom2="wall_15" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_16" class="block_contact" geom1="block" geom2="wall_16" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_17" class="block_contact" geom1="block" geom2="wall_17" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_18" class="block_contact" geom1="block" geom2="wall_18" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_19" class="block_contact" geom1="block" geom2="wall_19" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_20" class="block_contact" geom1="block" geom2="wall_20" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_21" class="block_contact" geom1="block" geom2="wall_21" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_22" class="block_contact" geom1="block" geom2="wall_22" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="block_wall_23" class="block_contact" geom1="block" geom2="wall_23" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="finger_middle_0_floor" class="robot_contact" geom1="finger_middle_collision_0" geom2="floor" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_lower_0_floor" class="robot_contact" geom1="finger_lower_collision_0" geom2="floor" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_tip_0_floor" class="robot_contact" geom1="finger_tip_collision_0" geom2="floor" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_middle_120_floor" class="robot_contact" geom1="finger_middle_collision_120" geom2="floor" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_lower_120_floor" class="robot_contact" geom1="finger_lower_collision_120" geom2="floor" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_tip_120_floor" class="robot_contact" geom1="finger_tip_collision_120" geom2="floor" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_middle_240_floor" class="robot_contact" geom1="finger_middle_collision_240" geom2="floor" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_lower_240_floor" class="robot_contact" geom1="finger_lower_collision_240" geom2="floor" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_tip_240_floor" class="robot_contact" geom1="finger_tip_collision_240" geom2="floor" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_lower_0_lower_120" class="robot_contact" geom1="finger_lower_collision_0" geom2="finger_lower_collision_120" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_lower_0_tip_120" class="robot_contact" geom1="finger_lower_collision_0" geom2="finger_tip_collision_120" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_tip_0_lower_120" class="robot_contact" geom1="finger_tip_collision_0" geom2="finger_lower_collision_120" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_tip_0_tip_120" class="robot_contact" geom1="finger_tip_collision_0" geom2="finger_tip_collision_120" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_lower_0_lower_240" class="robot_contact" geom1="finger_lower_collision_0" geom2="finger_lower_collision_240" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_lower_0_tip_240" class="robot_contact" geom1="finger_lower_collision_0" geom2="finger_tip_collision_240" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_tip_0_lower_240" class="robot_contact" geom1="finger_tip_collision_0" geom2="finger_lower_collision_240" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_tip_0_tip_240" class="robot_contact" geom1="finger_tip_collision_0" geom2="finger_tip_collision_240" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_lower_120_lower_240" class="robot_contact" geom1="finger_lower_collision_120" geom2="finger_lower_collision_240" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_lower_120_tip_240" class="robot_contact" geom1="finger_lower_collision_120" geom2="finger_tip_collision_240" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_tip_120_lower_240" class="robot_contact" geom1="finger_tip_collision_120" geom2="finger_lower_collision_240" friction="0.25 0.25 0.005 0.0001 0.0001"/>
    <pair name="finger_tip_120_tip_240" class="robot_contact" geom1="finger_tip_collision_120" geom2="finger_tip_collision_240" friction="0.25 0.25 0.005 0.0001 0.0001"/>
  </contact>

  <keyframe>
    <!-- Rest pose (0, pi/4, -pi/4) per finger; block at its default start, 0.08 m behind the centre. -->
    <key name="home"
         qpos="0 0.7853982 -0.7853982 0 0.7853982 -0.7853982 0 0.7853982 -0.7853982 0 -0.08 0.0435 1 0 0 0"
         ctrl="0 0.7853982 -0.7853982 0 0.7853982 -0.7853982 0 0.7853982 -0.7853982"
         mpos="0 0.08 0.0435" mquat="1 0 0 0"/>
  </keyframe>
</mujoco>
