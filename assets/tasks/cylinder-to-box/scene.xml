<mujoco model="cylinder-to-box">
  <include file="../common.xml"/>
  <include file="../../robot/arm.xml"/>
  <worldbody>
    <body name="object" pos="0.5 -0.12 0.04">
      <freejoint name="object"/>
      <geom name="object" type="cylinder" size="0.022 0.04" mass="0.1" rgba="0.85 0.15 0.12 1"
            friction="1.5 0.01 0.001" condim="4"/>
    </body>
    <body name="box" pos="0.5 0.2 0">
      <geom type="box" size="0.08 0.08 0.005" pos="0 0 0.005" rgba="0.15 0.35 0.75 1"/>
      <geom type="box" size="0.08 0.005 0.03" pos="0 0.075 0.03" rgba="0.15 0.35 0.75 1"/>
      <geom type="box" size="0.08 0.005 0.03" pos="0 -0.075 0.03" rgba="0.15 0.35 0.75 1"/>
      <geom type="box" size="0.005 0.08 0.03" pos="0.075 0 0.03" rgba="0.15 0.35 0.75 1"/>
      <geom type="box" size="0.005 0.08 0.03" pos="-0.075 0 0.03" rgba="0.15 0.35 0.75 1"/>
      <site name="target" pos="0 0 0.01" size="0.01" rgba="0 1 0 0"/>
    </body>
  </worldbody>
</mujoco>
