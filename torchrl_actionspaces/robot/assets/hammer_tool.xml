<!--
  Hammer tool, rigidly fixed at the iiwa flange (tool frame = flange frame, z along
  the handle), after the gym-kuka-mujoco study. 1 kg at the tool origin with
  diagonal inertia 0.001 kg m^2. The head is a cylinder whose axis is tool x; the
  site `hammer_face` sits on its -x face, whose outward normal is tool -x.
  Units: m, kg.
-->
<mujoco model="hammer_tool">
  <worldbody>
    <body name="tool">
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.001 0.001 0.001"/>
      <geom name="tool_mount" type="cylinder" size="0.031 0.0186" pos="0 0 0.0186" rgba="0.4 0.4 0.4 1"/>
      <geom name="tool_plate" type="box" size="0.0381 0.0254 0.0048" pos="0 0 0.042" rgba="0.6 0.6 0.6 1"/>
      <geom name="hammer_shaft" type="cylinder" size="0.006725 0.035" pos="0 0 0.0779" rgba="0.6 0.4 0.2 1"/>
      <geom name="hammer_head" type="cylinder" size="0.03 0.03" pos="0 0 0.14" euler="0 1.5707963267948966 0" rgba="0.3 0.3 0.35 1"/>
      <site name="hammer_face" pos="-0.03 0 0.14" size="0.005"/>
    </body>
  </worldbody>
</mujoco>
