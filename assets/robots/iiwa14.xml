<!--
  KUKA LBR iiwa 14 R820 (7-DoF) with a magnetic end effector, for causarm.
  Written from public kinematic facts (standard DH, no offsets); geometry is a
  coarse primitive approximation (capsules, cylinders).

  DH (d, a, alpha): (0.36,0,-pi/2) (0,0,pi/2) (0.42,0,pi/2) (0,0,-pi/2)
                    (0.40,0,-pi/2) (0,0,pi/2) (0.126,0,0) -> flange.
  Frames: body linkN is DH frame N-1 slid by s_N along its own z (the joint
  axis, so kinematics is unchanged) to sit at the physical joint:
    s = (0.1575, 0, 0.2045, 0, 0.1845, 0, 0.081).
    body N+1 in body N: pos = (0, 0, d_N - s_N) + s_{N+1} (0, -sin a_N, cos a_N),
                        quat = RotX(alpha_N).
  Flange = DH frame 7 = link7 + 0.045 z. Body "magnet" sits at the flange with
  the flange orientation: a cylinder r = 0.03, length 0.04 along flange z.
  Site ef = magnet face = flange + 0.04 along flange z, orientation = flange
  frame (z points out of the tool). At q = 0: flange (0, 0, 1.306), ef (0, 0, 1.346).
  The magnet force itself is not modelled here (apply it from the sim code,
  e.g. xfrc_applied or a weld equality added by the scene builder).

  Names: joints joint1..joint7, actuators act1..act7 (position servos),
  bodies base, link1..link7, magnet; geom "iiwa_magnet_face" is the magnet.

  Collision scheme: every robot geom has contype="2" conaffinity="1".
    robot-robot: (2&1)|(2&1) = 0 -> no self collision at all;
    robot-env with environment geoms at MuJoCo defaults contype="1"
    conaffinity="1" (table, cubes): env.contype 1 & robot.conaffinity 1 -> contact.
  Environment geoms may also use contype="1" conaffinity="3"; both work.

  Gravity compensation: gravcomp="1" on every moving body (passive force, not
  counted against actuator forcerange), so the servos hold any pose exactly.

  Servos (position actuators, force = clamp(kp (ctrl - q) - kv qdot, forcerange)):
    kp / kv (forcerange N m): 1: 3000/200 (320)  2: 3000/250 (320)
    3,4: 2000/120 (176)  5: 1000/40 (110)  6,7: 500/20 (40)
    (about critically damped at a median configuration, no overshoot).
  Armature 1.0 1.2 0.6 0.6 0.2 0.1 0.1 kg m^2 is sized for the timestep: while a
  servo is clamped by forcerange MuJoCo drops its -kv term from the implicit
  integrator, and the explicit kv term is only stable if
  M_jj + armature > kv * timestep; otherwise a saturated joint locks into a
  +-forcerange chatter. Rule used: armature ~ 1.15 kv dt with dt = 1/240 s.

  Composition: everything lives in default class "iiwa" (child "iiwa_magnet"),
  one top-level body "base" (fixed, base origin = world origin, z = 0 table
  top) and the <actuator> block. No keyframe (it would break composition).
  Two tested ways to build a scene (check_robots.py does the first):
   - MJCF text: <include file=".../iiwa14.xml"/> inside the scene's <mujoco> plus
     the scene's own <worldbody> (table, cubes); the robot's compiler/option apply.
   - mjSpec: frame.attach_body(robot_spec.body("base"), prefix, "") brings the
     defaults and actuators along but KEEPS THE PARENT's <option>: set
     timestep 1/240 and integrator implicitfast in the scene yourself.
-->
<mujoco model="iiwa14">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0041666667" integrator="implicitfast"/>

  <default>
    <default class="iiwa">
      <joint type="hinge" axis="0 0 1" damping="1" armature="0.1"/>
      <geom type="capsule" contype="2" conaffinity="1" condim="3" group="0"
            friction="1 0.005 0.0001" rgba="1 0.45 0.05 1"/>
      <site group="3" rgba="1 0 0 1" size="0.005"/>
      <position kp="500" kv="20" forcerange="-40 40"/>
      <default class="iiwa_magnet">
        <geom type="cylinder" condim="4" friction="1.2 0.01 0.0001" solref="0.005 1"
              rgba="0.3 0.3 0.35 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="iiwa">
      <inertial pos="-0.1 0 0.07" mass="5" diaginertia="0.05 0.06 0.03"/>
      <geom name="iiwa_base_g0" type="cylinder" size="0.1 0.07" pos="0 0 0.07" rgba="0.3 0.3 0.3 1"/>
      <geom name="iiwa_base_g1" type="box" size="0.07 0.07 0.05" pos="-0.11 0 0.05" rgba="0.3 0.3 0.3 1"/>

      <body name="link1" pos="0 0 0.1575" gravcomp="1">
        <inertial pos="0 -0.03 0.12" mass="5.76" diaginertia="0.033 0.033 0.0123"/>
        <joint name="joint1" range="-2.96706 2.96706" armature="1.0"/>
        <geom name="iiwa_l1_g0" fromto="0 0 0 0 0 0.16" size="0.075"/>

        <body name="link2" pos="0 0 0.2025" quat="1 -1 0 0" gravcomp="1">
          <inertial pos="0 -0.06 0.03" mass="6.35" diaginertia="0.0305 0.0156 0.0305"/>
          <joint name="joint2" range="-2.0944 2.0944" armature="1.2"/>
          <geom name="iiwa_l2_g0" type="cylinder" fromto="0 0 -0.075 0 0 0.075" size="0.075"/>
          <geom name="iiwa_l2_g1" fromto="0 0 0 0 -0.16 0" size="0.07"/>

          <body name="link3" pos="0 -0.2045 0" quat="1 1 0 0" gravcomp="1">
            <inertial pos="0 0.03 0.13" mass="3.5" diaginertia="0.0172 0.0172 0.0074"/>
            <joint name="joint3" range="-2.96706 2.96706" armature="0.6"/>
            <geom name="iiwa_l3_g0" fromto="0 0 0 0 0 0.17" size="0.065"/>

            <body name="link4" pos="0 0 0.2155" quat="1 1 0 0" gravcomp="1">
              <inertial pos="0 0.07 0.03" mass="3.5" diaginertia="0.017 0.0074 0.017"/>
              <joint name="joint4" range="-2.0944 2.0944" armature="0.6"/>
              <geom name="iiwa_l4_g0" type="cylinder" fromto="0 0 -0.065 0 0 0.065" size="0.065"/>
              <geom name="iiwa_l4_g1" fromto="0 0 0 0 0.15 0" size="0.065"/>

              <body name="link5" pos="0 0.1845 0" quat="1 -1 0 0" gravcomp="1">
                <inertial pos="0 0.02 0.1" mass="3.5" diaginertia="0.016 0.016 0.0063"/>
                <joint name="joint5" range="-2.96706 2.96706" armature="0.2"/>
                <geom name="iiwa_l5_g0" fromto="0 0 0 0 0 0.16" size="0.06"/>

                <body name="link6" pos="0 0 0.2155" quat="1 -1 0 0" gravcomp="1">
                  <inertial pos="0 -0.02 0" mass="1.8" diaginertia="0.005 0.0036 0.0047"/>
                  <joint name="joint6" range="-2.0944 2.0944"/>
                  <geom name="iiwa_l6_g0" type="cylinder" fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
                  <geom name="iiwa_l6_g1" fromto="0 0 0 0 -0.04 0" size="0.055"/>

                  <body name="link7" pos="0 -0.081 0" quat="1 1 0 0" gravcomp="1">
                    <inertial pos="0 0 0.02" mass="1.2" diaginertia="0.001 0.001 0.001"/>
                    <joint name="joint7" range="-3.05433 3.05433"/>
                    <geom name="iiwa_l7_g0" type="cylinder" fromto="0 0 0 0 0 0.045" size="0.045"
                          rgba="0.3 0.3 0.3 1"/>

                    <body name="magnet" pos="0 0 0.045" gravcomp="1">
                      <inertial pos="0 0 0.02" mass="0.2" diaginertia="7.2e-5 7.2e-5 9e-5"/>
                      <geom name="iiwa_magnet_face" class="iiwa_magnet" size="0.03 0.02" pos="0 0 0.02"/>
                      <site name="ef" pos="0 0 0.04"/>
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
    <position name="act1" class="iiwa" joint="joint1" kp="3000" kv="200" ctrlrange="-2.96706 2.96706" forcerange="-320 320"/>
    <position name="act2" class="iiwa" joint="joint2" kp="3000" kv="250" ctrlrange="-2.0944 2.0944" forcerange="-320 320"/>
    <position name="act3" class="iiwa" joint="joint3" kp="2000" kv="120" ctrlrange="-2.96706 2.96706" forcerange="-176 176"/>
    <position name="act4" class="iiwa" joint="joint4" kp="2000" kv="120" ctrlrange="-2.0944 2.0944" forcerange="-176 176"/>
    <position name="act5" class="iiwa" joint="joint5" kp="1000" kv="40" ctrlrange="-2.96706 2.96706" forcerange="-110 110"/>
    <position name="act6" class="iiwa" joint="joint6" kp="500" kv="20" ctrlrange="-2.0944 2.0944" forcerange="-40 40"/>
    <position name="act7" class="iiwa" joint="joint7" kp="500" kv="20" ctrlrange="-3.05433 3.05433" forcerange="-40 40"/>
  </actuator>
</mujoco>
