<mujoco model="can-stacking">
  <include file="../common.xml"/>
  <include file="../../robot/arm.xml"/>
  <worldbody>
    <body name="object" pos="0.5 -0.12 0.05">
      <freejoint name="object"/>
      <geom name="object" type="cylinder" size="0.028 0.05" mass="0.15" rgba="0.2 0.65 0.3 1"
            friction="1.5 0.01 0.001" condim="4"/>
    </body>
    <body name="base_can" pos="0.5 0.2 0.05">
      <freejoint name="base_can"/>
      <geom name="base_can" type="cylinder" size="0.03 0.05" mass="0.3" rgba="0.85 0.85 0.9 1"
            friction="1.2 0.01 0.001" condim="4"/>
      <site name="target" pos="0 0 0.05" size="0.01" rgba="0 1 0 0"/>
    </body>
  </worldbody>
</mujoco>
