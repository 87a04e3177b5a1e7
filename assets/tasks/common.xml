<!-- Shared by the built-in scenes: physics options, visuals, the table, lights, front camera. -->
<mujoco>
  <compiler angle="radian" autolimits="true"/>
  <!-- 480 Hz physics: 32 substeps per 15 Hz control step. -->
  <option timestep="0.00208333333" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0" offsamples="0" numslices="16" numstacks="8" numquads="1"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>
  <asset>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.32 0.34 0.38" rgb2="0.28 0.3 0.34" width="64" height="64"/>
    <material name="floor" texture="floor" texrepeat="8 8"/>
    <material name="table" rgba="0.62 0.5 0.38 1"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" pos="0.5 0.5 2" dir="-0.2 -0.2 -1" castshadow="false" diffuse="0.5 0.5 0.5"/>
    <geom name="table" type="box" size="0.55 0.6 0.375" pos="0.4 0 -0.375" material="table" contype="1" conaffinity="1"/>
    <!-- The floor after the table: MuJoCo draws opaque geoms in model order, so the table's depth
         now rejects the textured floor's hidden fragments before llvmpipe samples the texture
         (0.2 ms of a 96x96 frame; the images and the physics are unchanged, BENCHMARKS.md). -->
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.75" material="floor" contype="1" conaffinity="1"/>
    <camera name="front" pos="1.25 0 0.7" xyaxes="0 1 0 -0.66 0 0.75" fovy="48"/>
  </worldbody>
</mujoco>
