<!--
  Hammering scene (the robot and hammer tool are attached in code, see robot.py).

  - The robot's table: a 1 m cube whose top (z 1.0) carries the iiwa base.
  - A fixed block, a 0.2 m cube centred at (0.65, 0, 1.395); its top (z 1.495) is
    10 cm below the nail head's underside, so the head reaches it at full depth.
  - The nail: a slide joint along world z, range [-0.10, 0] m (depth), static
    friction 20 N (frictionloss) and damping 0.5 N s/m, 0.1 kg. Shaft r 7.5 mm,
    half-length 5 cm; head r 15 mm, half-height 5 mm; head top starts at z 1.605.
    The solver impedance (solimp) of its friction and limit is set by HammerEnv
    (stiff by default: with MuJoCo's soft defaults the nail creeps about 1 cm/s per
    newton below 20 N and overshoots its limit by 1-2 cm).
  - Block and nail both hang off the world body, which the parent filter does not
    cover, so their contact is excluded explicitly.
  - Camera `hammer` (for rendering): from the side (+y), the arm's swing and the nail.
-->
<mujoco model="hammer_scene">
  <worldbody>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.8 0.8 0.8 1"/>
    <light name="key" pos="0.6 0.8 3" dir="-0.1 -0.25 -1" diffuse="0.6 0.6 0.6"/>
    <camera name="hammer" pos="0.42 1.45 1.65" xyaxes="-1 0 0 0 -0.137 0.991" fovy="45"/>
    <geom name="robot_table" type="box" size="0.5 0.5 0.5" pos="0.2 0 0.5" rgba="0.5 0.4 0.3 1"/>
    <body name="nail_block" pos="0.65 0 1.395">
      <geom name="nail_block" type="box" size="0.1 0.1 0.1" rgba="0.55 0.45 0.3 1"/>
    </body>
    <body name="nail" pos="0.65 0 1.595">
      <joint name="nail" type="slide" axis="0 0 1" range="-0.10 0" limited="true"
             frictionloss="20" damping="0.5"/>
      <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-5"/>
      <geom name="nail_head" type="cylinder" size="0.015 0.005" pos="0 0 0.005" rgba="0.7 0.7 0.75 1"/>
      <geom name="nail_shaft" type="cylinder" size="0.0075 0.05" pos="0 0 -0.05" rgba="0.7 0.7 0.75 1"/>
      <site name="nail_top" pos="0 0 0.01" size="0.003"/>
    </body>
  </worldbody>
  <contact>
    <exclude body1="nail_block" body2="nail"/>
  </contact>
</mujoco>
