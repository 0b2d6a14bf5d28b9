<!--
  TriFinger "edu": three identical 3-DoF fingers around a common base, as CausalWorld simulates it.

  Kinematics follow the robot-properties-fingers URDF (BSD-3). Collisions use primitives (capsules and a
  fingertip sphere). Which geoms touch which is set by explicit <pair>s in scene.xml, because PyBullet
  multiplies friction coefficients and MuJoCo's default rule takes the larger one.

  Control: CausalWorld runs a PD law at every 250 Hz physics step,
      tau = clip(clip(Kp (q* - q) - Kd qdot, +-0.36) - Ks qdot, +-0.36)
  with Kp = 10, Kd = (0.1, 0.3, 0.001) and the safety damping Ks = (0.08, 0.08, 0.04). Here the inner PD
  and its clip are position actuators (kp, kv, forcerange) and Ks is joint damping, so that MuJoCo
  integrates both implicitly (implicitfast).
  The outer clip is not reproduced: it only matters while a saturated actuator moves against its own push.
  PyBullet's link damping (a drag m v k, k = 0.5, on every link) adds the joint-space term k M(q) qdot; its
  diagonal at the home pose is folded into the joint damping below (see docs/differences.md).
-->
<mujoco model="trifinger_edu">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="trifinger">
      <joint type="hinge" limited="true" armature="0"/>
      <position kp="10" forcerange="-0.36 0.36"/>
      <default class="upper">
        <joint axis="-1 0 0" range="-1.5707963 1.5707963" damping="0.0813"/>
        <position kv="0.1" ctrlrange="-1.57 1.0"/>
      </default>
      <default class="middle">
        <joint axis="0 1 0" range="-1.5707963 1.5707963" damping="0.0817"/>
        <position kv="0.3" ctrlrange="-1.2 1.57"/>
      </default>
      <default class="lower">
        <joint axis="0 1 0" range="-3.1415927 3.1415927" damping="0.0402"/>
        <position kv="0.001" ctrlrange="-3.0 3.0"/>
      </default>
      <default class="visual">
        <geom type="capsule" contype="0" conaffinity="0" group="2" density="0" rgba="0.75 0.75 0.78 1"/>
      </default>
      <default class="collision">
        <!-- Contacts come only from the explicit pairs in scene.xml. -->
        <geom contype="0" conaffinity="0" group="3" density="0" condim="3" friction="0.5 0.005 0.0001"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- Base frame 0.34 m above the ground, yawed -90 deg; finger bases on a 0.0455 m circle. -->
    <body name="trifinger_base" pos="0 0 0.34" euler="0 0 -1.5707963" childclass="trifinger">
      <geom class="visual" type="cylinder" size="0.06 0.01" pos="0 0 0.03" rgba="0.2 0.2 0.22 1"/>

      <body name="finger_upper_link_0" pos="-0.0455 0 0">
        <inertial pos="0.0195 0 0" mass="0.14854" fullinertia="0.00003 0.00041 0.00041 0.00005 0 0"/>
        <joint name="finger_base_to_upper_joint_0" class="upper"/>
        <geom class="visual" fromto="0.04 0 0 -0.005 0 0" size="0.018"/>
        <body name="finger_middle_link_0" pos="0 -0.014 0">
          <inertial pos="0 -0.019 -0.08" mass="0.14854" fullinertia="0.00041 0.00041 0.00003 0 0 0.00005"/>
          <joint name="finger_upper_to_middle_joint_0" class="middle"/>
          <geom class="visual" fromto="0 -0.02 0 0 -0.03 -0.16" size="0.014"/>
          <geom name="finger_middle_collision_0" class="collision" type="capsule" fromto="0 -0.02 -0.02 0 -0.03 -0.15" size="0.014"/>
          <body name="finger_lower_link_0" pos="0 -0.03745 -0.16">
            <inertial pos="0 -0.004 -0.08" mass="0.0307" diaginertia="0.00012 0.00012 0.000001"/>
            <joint name="finger_middle_to_lower_joint_0" class="lower"/>
            <geom class="visual" fromto="0 0 0 0 -0.008 -0.16" size="0.007"/>
            <geom name="finger_lower_collision_0" class="collision" type="capsule" fromto="0 0 -0.01 0 -0.007 -0.145" size="0.007"/>
            <body name="finger_tip_link_0" pos="0 -0.008 -0.16">
              <inertial pos="0 0 0" mass="0.01" diaginertia="1.6667e-07 1.6667e-07 1.6667e-07"/>
              <geom name="finger_tip_collision_0" class="collision" type="sphere" size="0.0095"/>
              <geom class="visual" type="sphere" size="0.0095" rgba="0.9 0.3 0.3 1"/>
              <site name="fingertip_0" size="0.002"/>
            </body>
          </body>
        </body>
      </body>

      <body name="finger_upper_link_120" pos="0.02275 0.0394 0" euler="0 0 -2.0943951">
        <inertial pos="0.0195 0 0" mass="0.14854" fullinertia="0.00003 0.00041 0.00041 0.00005 0 0"/>
        <joint name="finger_base_to_upper_joint_120" class="upper"/>
        <geom class="visual" fromto="0.04 0 0 -0.005 0 0" size="0.018"/>
        <body name="finger_middle_link_120" pos="0 -0.014 0">
          <inertial pos="0 -0.019 -0.08" mass="0.14854" fullinertia="0.00041 0.00041 0.00003 0 0 0.00005"/>
          <joint name="finger_upper_to_middle_joint_120" class="middle"/>
          <geom class="visual" fromto="0 -0.02 0 0 -0.03 -0.16" size="0.014"/>
          <geom name="finger_middle_collision_120" class="collision" type="capsule" fromto="0 -0.02 -0.02 0 -0.03 -0.15" size="0.014"/>
          <body name="finger_lower_link_120" pos="0 -0.03745 -0.16">
            <inertial pos="0 -0.004 -0.08" mass="0.0307" diaginertia="0.00012 0.00012 0.000001"/>
            <joint name="finger_middle_to_lower_joint_120" class="lower"/>
            <geom class="visual" fromto="0 0 0 0 -0.008 -0.16" size="0.007"/>
            <geom name="finger_lower_collision_120" class="collision" type="capsule" fromto="0 0 -0.01 0 -0.007 -0.145" size="0.007"/>
            <body name="finger_tip_link_120" pos="0 -0.008 -0.16">
              <inertial pos="0 0 0" mass="0.01" diaginertia="1.6667e-07 1.6667e-07 1.6667e-07"/>
              <geom name="finger_tip_collision_120" class="collision" type="sphere" size="0.0095"/>
              <geom class="visual" type="sphere" size="0.0095" rgba="0.3 0.9 0.3 1"/>
              <site name="fingertip_120" size="0.002"/>
            </body>
          </body>
        </body>
      </body>

      <body name="finger_upper_link_240" pos="0.02275 -0.0394 0" euler="0 0 -4.1887902">
        <inertial pos="0.0195 0 0" mass="0.14854" fullinertia="0.00003 0.00041 0.00041 0.00005 0 0"/>
        <joint name="finger_base_to_upper_joint_240" class="upper"/>
        <geom class="visual" fromto="0.04 0 0 -0.005 0 0" size="0.018"/>
        <body name="finger_middle_link_240" pos="0 -0.014 0">
          <inertial pos="0 -0.019 -0.08" mass="0.14854" fullinertia="0.00041 0.00041 0.00003 0 0 0.00005"/>
          <joint name="finger_upper_to_middle_joint_240" class="middle"/>
          <geom class="visual" fromto="0 -0.02 0 0 -0.03 -0.16" size="0.014"/>
          <geom name="finger_middle_collision_240" class="collision" type="capsule" fromto="0 -0.02 -0.02 0 -0.03 -0.15" size="0.014"/>
          <body name="finger_lower_link_240" pos="0 -0.03745 -0.16">
            <inertial pos="0 -0.004 -0.08" mass="0.0307" diaginertia="0.00012 0.00012 0.000001"/>
            <joint name="finger_middle_to_lower_joint_240" class="lower"/>
            <geom class="visual" fromto="0 0 0 0 -0.008 -0.16" size="0.007"/>
            <geom name="finger_lower_collision_240" class="collision" type="capsule" fromto="0 0 -0.01 0 -0.007 -0.145" size="0.007"/>
            <body name="finger_tip_link_240" pos="0 -0.008 -0.16">
              <inertial pos="0 0 0" mass="0.01" diaginertia="1.6667e-07 1.6667e-07 1.6667e-07"/>
              <geom name="finger_tip_collision_240" class="collision" type="sphere" size="0.0095"/>
              <geom class="visual" type="sphere" size="0.0095" rgba="0.3 0.3 0.9 1"/>
              <site name="fingertip_240" size="0.002"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="finger_upper_0" joint="finger_base_to_upper_joint_0" class="upper"/>
    <position name="finger_middle_0" joint="finger_upper_to_middle_joint_0" class="middle"/>
    <position name="finger_lower_0" joint="finger_middle_to_lower_joint_0" class="lower"/>
    <position name="finger_upper_120" joint="finger_base_to_upper_joint_120" class="upper"/>
    <position name="finger_middle_120" joint="finger_upper_to_middle_joint_120" class="middle"/>
    <position name="finger_lower_120" joint="finger_middle_to_lower_joint_120" class="lower"/>
    <position name="finger_upper_240" joint="finger_base_to_upper_joint_240" class="upper"/>
    <position name="finger_middle_240" joint="finger_upper_to_middle_joint_240" class="middle"/>
    <position name="finger_lower_240" joint="finger_middle_to_lower_joint_240" class="lower"/>
  </actuator>

</mujoco>
