<!--
  KUKA LBR iiwa 14 R820, arm only (no tool, no scene).

  Kinematics and inertias are those of Drake's iiwa14 model
  (drake/manipulation/models/iiwa_description, BSD-3-Clause, Copyright Toyota
  Research Institute / Massachusetts Institute of Technology), which MuJoCo
  Menagerie's kuka_iiwa_14 and the gym-kuka-mujoco study also use.

  Conventions:
  - Every joint is a hinge about its body's local z axis; body frames follow
    Drake's URDF (URDF rpy (pi/2, 0, pi) is written here as euler (pi/2, pi, 0),
    MuJoCo's default intrinsic xyz sequence). Unlike Menagerie, no link frame is
    re-rotated about z, so the tool frame's x/y axes match Drake's.
  - The base (link0) is welded to the world at (0.2, 0, 1.0), on the 1 m table.
  - Units: m, kg, kg m^2, rad, N m. Joint damping 0.5 N m s/rad, armature 0.
  - Actuators are plain torque motors whose ctrlrange is the torque limit.
  - Collision geometry is one capsule per link. MuJoCo's parent filter excludes
    adjacent links except link0-link1 (link0 is welded to the world, which the
    filter skips), so that pair is excluded explicitly.
  - The site `flange` (link7, 5 cm along z) is where a tool is attached.
-->
<mujoco model="iiwa14">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="iiwa">
      <joint type="hinge" axis="0 0 1" damping="0.5" armature="0" limited="true"/>
      <geom type="capsule" rgba="0.95 0.5 0.1 1" contype="1" conaffinity="1" group="0"/>
    </default>
  </default>

  <worldbody>
    <body name="link0" pos="0.2 0 1.0">
      <geom class="iiwa" type="cylinder" size="0.07 0.0775" pos="0 0 0.0775" rgba="0.3 0.3 0.3 1"/>
      <body name="link1" pos="0 0 0.1575">
        <inertial pos="0 -0.03 0.12" mass="5.76" diaginertia="0.033 0.0333 0.0123"/>
        <joint class="iiwa" name="joint1" range="-2.96706 2.96706"/>
        <geom class="iiwa" size="0.065" fromto="0 0 0.03 0 0 0.17"/>
        <body name="link2" pos="0 0 0.2025" euler="1.5707963267948966 3.141592653589793 0">
          <inertial pos="0.0003 0.059 0.042" mass="6.35" diaginertia="0.0305 0.0304 0.011"/>
          <joint class="iiwa" name="joint2" range="-2.0944 2.0944"/>
          <geom class="iiwa" size="0.065" fromto="0 0.03 0 0 0.17 0"/>
          <body name="link3" pos="0 0.2045 0" euler="1.5707963267948966 3.141592653589793 0">
            <inertial pos="0 0.03 0.13" mass="3.5" diaginertia="0.025 0.0238 0.0076"/>
            <joint class="iiwa" name="joint3" range="-2.96706 2.96706"/>
            <geom class="iiwa" size="0.06" fromto="0 0 0.03 0 0 0.18"/>
            <body name="link4" pos="0 0 0.2155" euler="1.5707963267948966 0 0">
              <inertial pos="0 0.067 0.034" mass="3.5" diaginertia="0.017 0.0164 0.006"/>
              <joint class="iiwa" name="joint4" range="-2.0944 2.0944"/>
              <geom class="iiwa" size="0.06" fromto="0 0.03 0 0 0.15 0"/>
              <body name="link5" pos="0 0.1845 0" euler="-1.5707963267948966 0 3.141592653589793">
                <inertial pos="0.0001 0.021 0.076" mass="3.5" diaginertia="0.01 0.0087 0.00449"/>
                <joint class="iiwa" name="joint5" range="-2.96706 2.96706"/>
                <geom class="iiwa" size="0.055" fromto="0 0 0.03 0 0 0.17"/>
                <body name="link6" pos="0 0 0.2155" euler="1.5707963267948966 0 0">
                  <inertial pos="0 0.0006 0.0004" mass="1.8" diaginertia="0.0049 0.0047 0.0036"/>
                  <joint class="iiwa" name="joint6" range="-2.0944 2.0944"/>
                  <geom class="iiwa" type="sphere" size="0.06"/>
                  <body name="link7" pos="0 0.081 0" euler="-1.5707963267948966 0 0">
                    <inertial pos="0 0 0.02" mass="1.2" diaginertia="0.001 0.001 0.001"/>
                    <joint class="iiwa" name="joint7" range="-3.05433 3.05433"/>
                    <geom class="iiwa" type="cylinder" size="0.04 0.02" pos="0 0 0.025" rgba="0.3 0.3 0.3 1"/>
                    <site name="flange" pos="0 0 0.05" size="0.005"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="link0" body2="link1"/>
  </contact>

  <actuator>
    <motor name="joint1" joint="joint1" ctrlrange="-320 320"/>
    <motor name="joint2" joint="joint2" ctrlrange="-320 320"/>
    <motor name="joint3" joint="joint3" ctrlrange="-176 176"/>
    <motor name="joint4" joint="joint4" ctrlrange="-176 176"/>
    <motor name="joint5" joint="joint5" ctrlrange="-110 110"/>
    <motor name="joint6" joint="joint6" ctrlrange="-40 40"/>
    <motor name="joint7" joint="joint7" ctrlrange="-40 40"/>
  </actuator>
</mujoco>
