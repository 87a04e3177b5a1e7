<!--
  seed2scale's 7-DoF arm with a parallel two-finger gripper.
  Kinematics follow the Franka Emika Panda's published (modified DH) parameters:
    d1 = 0.333, d3 = 0.316, a4 = 0.0825, a5 = -0.0825, d5 = 0.384, a7 = 0.088, flange d = 0.107,
  with the Panda's joint limits. Geometry is primitives only (capsules, cylinders, boxes) so
  rendering stays cheap on a software rasteriser. Include this file inside <mujoco> of a scene;
  the scene supplies the table, objects, lights and the front camera.
  Names a task relies on: joints joint1..joint7, finger_left/finger_right, site "tcp",
  camera "wrist", actuators act1..act7, act_finger_left/right.
-->
<mujoco>
  <default>
    <default class="arm">
      <joint armature="0.1" damping="1" frictionloss="0.1"/>
      <geom type="capsule" contype="2" conaffinity="1" group="1" rgba="0.92 0.92 0.95 1" condim="3"/>
      <position ctrlrange="-3.1 3.1" forcerange="-87 87" kp="1200" kv="80"/>
      <default class="wrist">
        <position kp="400" kv="25" forcerange="-12 12"/>
      </default>
      <default class="dark">
        <geom rgba="0.25 0.25 0.28 1"/>
      </default>
      <default class="finger">
        <joint type="slide" axis="0 1 0" range="0 0.04" armature="0.01" damping="5" frictionloss="0"/>
        <geom type="box" rgba="0.3 0.3 0.32 1" friction="2 0.02 0.002" solref="0.005 1" solimp="0.95 0.99 0.001" condim="4"/>
        <position kp="400" kv="20" ctrlrange="0 0.04" forcerange="-25 25"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="arm">
      <geom class="dark" type="cylinder" size="0.07 0.07" pos="0 0 0.07" mass="4"/>
      <body name="link1" pos="0 0 0.333" gravcomp="1">
        <joint name="joint1" axis="0 0 1" range="-2.8973 2.8973"/>
        <geom fromto="0 0 -0.19 0 0 -0.02" size="0.06" mass="3"/>
        <geom class="dark" type="cylinder" fromto="0 -0.065 0 0 0.065 0" size="0.058" mass="0.5"/>
        <body name="link2" quat="1 -1 0 0" gravcomp="1">
          <joint name="joint2" axis="0 0 1" range="-1.7628 1.7628"/>
          <geom fromto="0 0 0 0 -0.22 0" size="0.058" mass="2"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0" gravcomp="1">
            <joint name="joint3" axis="0 0 1" range="-2.8973 2.8973"/>
            <geom fromto="0 0 -0.12 0 0 -0.02" size="0.055" mass="1.5"/>
            <geom class="dark" fromto="0 0 0 0.0825 0 0" size="0.055" mass="1"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0" gravcomp="1">
              <joint name="joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
              <geom fromto="0 0 0 -0.0825 0.08 0" size="0.055" mass="1.5"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0" gravcomp="1">
                <joint name="joint5" axis="0 0 1" range="-2.8973 2.8973"/>
                <geom fromto="0 0 -0.30 0 0 -0.06" size="0.05" mass="1.5"/>
                <geom class="dark" type="cylinder" fromto="0 0 -0.06 0 0 0.02" size="0.052" mass="0.5"/>
                <body name="link6" quat="1 1 0 0" gravcomp="1">
                  <joint name="joint6" axis="0 0 1" range="-0.0175 3.7525"/>
                  <geom fromto="0 0 0 0.088 0 0" size="0.045" mass="1"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0" gravcomp="1">
                    <joint name="joint7" axis="0 0 1" range="-2.8973 2.8973"/>
                    <geom class="dark" type="cylinder" fromto="0 0 -0.03 0 0 0.09" size="0.045" mass="0.5"/>
                    <body name="hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834" gravcomp="1">
                      <geom type="box" size="0.025 0.095 0.03" pos="0 0 0.03" mass="0.6"/>
                      <geom class="dark" type="cylinder" size="0.04 0.012" pos="0 0 0.006" mass="0.1"/>
                      <site name="tcp" pos="0 0 0.1" size="0.005" rgba="1 0 0 0" group="3"/>
                      <camera name="wrist" pos="0.075 0 0.035" xyaxes="0 -1 0 -0.94 0 -0.34" fovy="75"/>
                      <body name="finger_left" pos="0 0 0.0584" gravcomp="1">
                        <joint name="finger_left" class="finger"/>
                        <geom class="finger" size="0.012 0.006 0.024" pos="0 0.006 0.024" mass="0.05"/>
                      </body>
                      <body name="finger_right" pos="0 0 0.0584" gravcomp="1">
                        <joint name="finger_right" class="finger" axis="0 -1 0"/>
                        <geom class="finger" size="0.012 0.006 0.024" pos="0 -0.006 0.024" mass="0.05"/>
                      </body>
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
    <position name="act1" joint="joint1" class="arm"/>
    <position name="act2" joint="joint2" class="arm"/>
    <position name="act3" joint="joint3" class="arm"/>
    <position name="act4" joint="joint4" class="arm"/>
    <position name="act5" joint="joint5" class="wrist"/>
    <position name="act6" joint="joint6" class="wrist" ctrlrange="-0.1 3.8"/>
    <position name="act7" joint="joint7" class="wrist"/>
    <position name="act_finger_left" joint="finger_left" class="finger"/>
    <position name="act_finger_right" joint="finger_right" class="finger"/>
  </actuator>
</mujoco>
