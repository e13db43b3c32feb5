<!--
  Franka Emika Panda (7-DoF arm + parallel gripper) for causarm.
  Written from public kinematic facts (Franka modified DH); geometry is a
  coarse primitive approximation (capsules, cylinders, boxes).

  Frames: body linkN is the modified-DH frame N, its joint turns about local z.
    body i in body i-1: pos = (a_{i-1}, -sin(alpha_{i-1}) d_i, cos(alpha_{i-1}) d_i),
                        quat = RotX(alpha_{i-1}).
  hand  = flange (link7 + 0.107 z) rotated -pi/4 about z.
  site ef = TCP = hand + 0.1034 along hand z; its orientation is the hand frame
  (z points out of the tool, fingers slide along hand +-y).
  At q = 0: flange (0.088, 0, 0.926), TCP (0.088, 0, 0.8226).

  Names: joints joint1..joint7, finger_left, finger_right (slide, 0..0.04 m each,
  value = opening of one finger, gap between pads = 2*q).
  Actuators act1..act7 (position servos) and act_finger_left, act_finger_right:
  the gripper is NOT coupled by an equality; each finger has its own position
  servo and both receive the same ctrl theta_7 (0..0.04 m). With a grasped
  object the two servos push symmetrically, which self-centres the object.

  Collision scheme: every robot geom has contype="2" conaffinity="1".
    robot-robot: (2&1)|(2&1) = 0 -> no self collision at all;
    robot-env with environment geoms at MuJoCo defaults contype="1"
    conaffinity="1" (table, cubes): env.contype 1 & robot.conaffinity 1 -> contact.
  Environment geoms may also use contype="1" conaffinity="3"; both work.

  Gravity compensation: gravcomp="1" on every moving body (passive force, not
  counted against actuator forcerange), so the servos hold any pose exactly.

  Servos (position actuators, force = clamp(kp (ctrl - q) - kv qdot, forcerange)):
    joints 1-2 kp/kv 4500/450 (87 N m), 3-4 3500/350 (87), 5-7 2000/200 (12);
    fingers 1000/30 (70 N), ctrlrange 0..0.04.
  Armature (2.2 / 1.7 / 1.0 kg m^2, fingers 0.15 kg) is sized for the timestep:
  while a servo is clamped by forcerange MuJoCo drops its -kv term from the
  implicit integrator, and the explicit kv term is only stable if
  M_jj + armature > kv * timestep; otherwise a saturated joint locks into a
  +-forcerange chatter and stays off target. Rule used: armature ~ 1.15 kv dt
  with dt = 1/240 s. If you lower the timestep you may lower armature in
  proportion (check_robots.py checks the margin).

  Composition: everything lives in default class "panda" (children
  "panda_finger", "panda_pad"), one top-level body "base" (fixed to the world,
  base origin = world origin, z = 0 table top) and the <actuator> block.
  Two tested ways to build a scene (check_robots.py does the first):
   - MJCF text: <include file=".../panda.xml"/> inside the scene's <mujoco> plus the
     scene's own <worldbody> (table, cubes); the robot's compiler/option apply.
   - mjSpec: frame.attach_body(robot_spec.body("base"), prefix, "") brings the
     defaults and actuators along but KEEPS THE PARENT's <option>: set
     timestep 1/240 and integrator implicitfast in the scene yourself.
  No keyframe (it would break composition). Suggested home pose:
  q = (0, 0, 0, -1.5708, 0, 1.5708, -0.7854), fingers 0.04.
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0041666667" integrator="implicitfast"/>

  <default>
    <default class="panda">
      <joint type="hinge" axis="0 0 1" damping="1" armature="1.0"/>
      <geom type="capsule" contype="2" conaffinity="1" condim="3" group="0"
            friction="1 0.005 0.0001" rgba="0.92 0.92 0.92 1"/>
      <site group="3" rgba="1 0 0 1" size="0.005"/>
      <position kp="2000" kv="200" forcerange="-12 12"/>
      <default class="panda_finger">
        <joint type="slide" axis="0 1 0" range="0 0.04" damping="2" armature="0.15"/>
        <position kp="1000" kv="30" ctrlrange="0 0.04" forcerange="-70 70"/>
        <default class="panda_pad">
          <geom type="box" size="0.01 0.007 0.025" pos="0 0.007 0.025" condim="4"
                friction="1.5 0.005 0.0001" solref="0.005 1" rgba="0.2 0.2 0.2 1"/>
        </default>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="panda">
      <inertial pos="-0.03 0 0.06" mass="3" diaginertia="0.012 0.015 0.012"/>
      <geom name="panda_base_g0" type="cylinder" size="0.075 0.07" pos="0 0 0.07"/>
      <geom name="panda_base_g1" type="box" size="0.06 0.06 0.05" pos="-0.07 0 0.05"/>

      <body name="link1" pos="0 0 0.333" gravcomp="1">
        <inertial pos="0 -0.02 -0.1" mass="4.971" diaginertia="0.021 0.021 0.009"/>
        <joint name="joint1" range="-2.8973 2.8973" armature="2.2"/>
        <geom name="panda_l1_g0" fromto="0 0 -0.2 0 0 -0.06" size="0.06"/>

        <body name="link2" quat="1 -1 0 0" gravcomp="1">
          <inertial pos="0 -0.06 0.02" mass="0.647" diaginertia="0.0042 0.0012 0.0042"/>
          <joint name="joint2" range="-1.7628 1.7628" armature="2.2"/>
          <geom name="panda_l2_g0" type="cylinder" fromto="0 0 -0.065 0 0 0.065" size="0.06"/>
          <geom name="panda_l2_g1" fromto="0 0 0 0 -0.2 0" size="0.06"/>

          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0" gravcomp="1">
            <inertial pos="0.03 0.02 -0.06" mass="3.229" diaginertia="0.015 0.015 0.008"/>
            <joint name="joint3" range="-2.8973 2.8973" armature="1.7"/>
            <geom name="panda_l3_g0" fromto="0 0 -0.12 0 0 -0.02" size="0.06"/>
            <geom name="panda_l3_g1" fromto="0 0 -0.02 0.0825 0 -0.02" size="0.055"/>

            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0" gravcomp="1">
              <inertial pos="-0.04 0.05 0" mass="3.588" diaginertia="0.015 0.012 0.015"/>
              <joint name="joint4" range="-3.0718 -0.0698" armature="1.7"/>
              <geom name="panda_l4_g0" type="cylinder" fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
              <geom name="panda_l4_g1" fromto="0 0 0 -0.0825 0.1 0" size="0.055"/>

              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0" gravcomp="1">
                <inertial pos="0 0.02 -0.15" mass="1.226" diaginertia="0.0087 0.0087 0.0018"/>
                <joint name="joint5" range="-2.8973 2.8973"/>
                <geom name="panda_l5_g0" fromto="0 0 -0.28 0 0 -0.06" size="0.055"/>
                <geom name="panda_l5_g1" type="box" size="0.03 0.03 0.06" pos="0 0.05 -0.12"/>

                <body name="link6" quat="1 1 0 0" gravcomp="1">
                  <inertial pos="0.05 0 0" mass="1.667" diaginertia="0.003 0.005 0.005"/>
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <geom name="panda_l6_g0" type="cylinder" fromto="0 0 -0.05 0 0 0.05" size="0.055"/>
                  <geom name="panda_l6_g1" fromto="0 0 0 0.088 0 0" size="0.045"/>

                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0" gravcomp="1">
                    <inertial pos="0 0 0.05" mass="0.736" diaginertia="0.001 0.001 0.0006"/>
                    <joint name="joint7" range="-2.8973 2.8973"/>
                    <geom name="panda_l7_g0" type="cylinder" fromto="0 0 0 0 0 0.1" size="0.045"/>

                    <body name="hand" pos="0 0 0.107" quat="0.9238795325112867 0 0 -0.3826834323650898" gravcomp="1">
                      <inertial pos="0 0 0.03" mass="0.73" diaginertia="0.0024 0.0004 0.0024"/>
                      <geom name="panda_hand_g0" type="box" size="0.025 0.095 0.029" pos="0 0 0.029"/>
                      <site name="ef" pos="0 0 0.1034"/>

                      <body name="finger_left_body" pos="0 0 0.0584" gravcomp="1">
                        <inertial pos="0 0.007 0.025" mass="0.015" diaginertia="3.3e-6 3.6e-6 7.5e-7"/>
                        <joint name="finger_left" class="panda_finger"/>
                        <geom name="panda_pad_left" class="panda_pad"/>
                      </body>
                      <body name="finger_right_body" pos="0 0 0.0584" quat="0 0 0 1" gravcomp="1">
                        <inertial pos="0 0.007 0.025" mass="0.015" diaginertia="3.3e-6 3.6e-6 7.5e-7"/>
                        <joint name="finger_right" class="panda_finger"/>
                        <geom name="panda_pad_right" class="panda_pad"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="act1" class="panda" joint="joint1" kp="4500" kv="450" ctrlrange="-2.8973 2.8973" forcerange="-87 87"/>
    <position name="act2" class="panda" joint="joint2" kp="4500" kv="450" ctrlrange="-1.7628 1.7628" forcerange="-87 87"/>
    <position name="act3" class="panda" joint="joint3" kp="3500" kv="350" ctrlrange="-2.8973 2.8973" forcerange="-87 87"/>
    <position name="act4" class="panda" joint="joint4" kp="3500" kv="350" ctrlrange="-3.0718 -0.0698" forcerange="-87 87"/>
    <position name="act5" class="panda" joint="joint5" kp="2000" kv="200" ctrlrange="-2.8973 2.8973" forcerange="-12 12"/>
    <position name="act6" class="panda" joint="joint6" kp="2000" kv="200" ctrlrange="-0.0175 3.7525" forcerange="-12 12"/>
    <position name="act7" class="panda" joint="joint7" kp="2000" kv="200" ctrlrange="-2.8973 2.8973" forcerange="-12 12"/>
    <position name="act_finger_left" class="panda_finger" joint="finger_left"/>
    <position name="act_finger_right" class="panda_finger" joint="finger_right"/>
  </actuator>
</mujoco>
