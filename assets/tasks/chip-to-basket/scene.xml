<mujoco model="chip-to-basket">
  <include file="../common.xml"/>
  <include file="../../robot/arm.xml"/>
  <worldbody>
    <body name="object" pos="0.5 -0.12 0.008">
      <freejoint name="object"/>
      <geom name="object" type="box" size="0.032 0.02 0.008" mass="0.02" rgba="0.95 0.78 0.15 1"
            friction="1.5 0.01 0.001" condim="4"/>
    </body>
    <body name="basket" pos="0.5 0.21 0">
      <geom type="box" size="0.095 0.095 0.004" pos="0 0 0.004" rgba="0.55 0.35 0.18 1"/>
      <geom type="box" size="0.095 0.006 0.022" pos="0 0.089 0.022" rgba="0.55 0.35 0.18 1"/>
      <geom type="box" size="0.095 0.006 0.022" pos="0 -0.089 0.022" rgba="0.55 0.35 0.18 1"/>
      <geom type="box" size="0.006 0.095 0.022" pos="0.089 0 0.022" rgba="0.55 0.35 0.18 1"/>
      <geom type="box" size="0.006 0.095 0.022" pos="-0.089 0 0.022" rgba="0.55 0.35 0.18 1"/>
      <site name="target" pos="0 0 0.008" size="0.01" rgba="0 1 0 0"/>
    </body>
  </worldbody>
</mujoco>
