<!--
  Pushing scene (the robot and peg tool are attached in code, see robot.py).

  - The robot's table: a 1 m cube whose top (z 1.0) carries the iiwa base.
  - The pushing table: a 0.8 x 0.8 m top, 2 cm thick, centred at (0.7, 0), top at
    z 1.17, friction 0.2.
  - The block: 30 x 2 x 6 cm (half-sizes 0.15, 0.01, 0.03 m), 1 kg, friction 0.2, on a
    free joint, standing on its narrow (30 x 2 cm) side at (0.7, 0, 1.2), so its
    underside touches the table top.
  - The target: a visual-only box site of the block's size at (0.7, 0.1, 1.2), rotated
    +45 deg in yaw (quat (cos 22.5 deg, 0, 0, sin 22.5 deg)).
  - Camera `pushing` (for rendering): from above the table's far corner, arm, block
    and target.
  Units: m, kg.
-->
<mujoco model="pushing_scene">
  <worldbody>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.8 0.8 0.8 1"/>
    <light name="key" pos="0.6 0.8 3" dir="-0.1 -0.25 -1" diffuse="0.6 0.6 0.6"/>
    <camera name="pushing" pos="1.7 1.0 1.95" xyaxes="-0.671 0.742 0 -0.354 -0.321 0.879"
            fovy="45"/>
    <geom name="robot_table" type="box" size="0.5 0.5 0.5" pos="0.2 0 0.5" rgba="0.5 0.4 0.3 1"/>
    <geom name="pushing_table" type="box" size="0.4 0.4 0.01" pos="0.7 0 1.16"
          friction="0.2 0.005 0.0001" rgba="0.6 0.5 0.4 1"/>
    <body name="block" pos="0.7 0 1.2">
      <freejoint name="block"/>
      <geom name="block" type="box" size="0.15 0.01 0.03" mass="1"
            friction="0.2 0.005 0.0001" rgba="0.4 0.3 0.3 1"/>
    </body>
    <site name="block_target" type="box" size="0.15 0.01 0.03" pos="0.7 0.1 1.2"
          quat="0.9238795325112867 0 0 0.3826834323650898" rgba="0.2 0.8 0.2 0.3"/>
  </worldbody>
</mujoco>
