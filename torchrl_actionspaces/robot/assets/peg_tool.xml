<!--
  Peg tool, rigidly fixed at the iiwa flange (tool frame = flange frame, z along
  the tool), after the gym-kuka-mujoco study. 1 kg at the tool origin with diagonal
  inertia 0.001 kg m^2 (it matters for joint 7, whose own inertia is tiny).
  Units: m, kg. Site `peg_tip` is the controlled point for peg insertion and pushing.
-->
<mujoco model="peg_tool">
  <worldbody>
    <body name="tool">
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.001 0.001 0.001"/>
      <geom name="tool_mount" type="cylinder" size="0.031 0.0186" pos="0 0 0.0186" rgba="0.4 0.4 0.4 1"/>
      <geom name="tool_plate" type="box" size="0.0381 0.0254 0.0048" pos="0 0 0.042" rgba="0.6 0.6 0.6 1"/>
      <geom name="peg" type="cylinder" size="0.006725 0.0311" pos="0 0 0.0779" rgba="0.8 0.8 0.2 1"/>
      <site name="peg_tip" pos="0 0 0.109" size="0.003"/>
    </body>
  </worldbody>
</mujoco>
