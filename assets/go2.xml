<!-- Go2-class quadruped for MJX joystick locomotion (envs/locomotion.py), authored here from
     primitives and the public figures of the Unitree Go2: trunk 6.92 kg, per leg hip 0.68 /
     thigh 1.15 / calf 0.24 kg (15.2 kg in all); hips at (+-0.1934, +-0.0465), thigh and calf
     0.213 m, foot sphere r 0.022; abduction +-1.05 rad, knee -2.72..-0.84 rad; torque limits
     23.7 / 23.7 / 45.4 N m. Joint position servos (kp 50, joint damping 0.5 = Kd). Every geom
     is collision-free except the feet (explicit foot-floor pairs, go2_scene.xml) and the
     "chassis" hull (conaffinity 4: obstacles and pedestrians of the sidewalk scene).
     Home pose (0, 0.9, -1.8) per leg puts the trunk at 0.287 m. -->
<mujoco model="go2">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.004" iterations="1" ls_iterations="5" integrator="Euler" cone="pyramidal">
    <flag eulerdamp="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0" condim="1"/>
    <default class="go2">
      <joint damping="0.5" armature="0.01" frictionloss="0"/>
      <position kp="50"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-1.0472 1.0472"/>
        <position ctrlrange="-1.0472 1.0472" forcerange="-23.7 23.7"/>
      </default>
      <default class="front_hip">
        <joint axis="0 1 0" range="-1.5708 3.4907"/>
        <position ctrlrange="-1.5708 3.4907" forcerange="-23.7 23.7"/>
      </default>
      <default class="back_hip">
        <joint axis="0 1 0" range="-0.5236 4.5379"/>
        <position ctrlrange="-0.5236 4.5379" forcerange="-23.7 23.7"/>
      </default>
      <default class="knee">
        <joint axis="0 1 0" range="-2.7227 -0.83776"/>
        <position ctrlrange="-2.7227 -0.83776" forcerange="-45.43 45.43"/>
      </default>
      <default class="visual">
        <geom group="1" rgba="0.85 0.85 0.82 1"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.022" mass="0.001" rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>
  <worldbody>
    <body name="trunk" pos="0 0 0.287" childclass="go2">
      <freejoint name="root"/>
      <site name="imu" pos="-0.02557 0 0.04232"/>
      <geom name="trunk" class="visual" type="box" size="0.1881 0.04675 0.057" mass="6.421"/>
      <geom name="head" class="visual" type="box" size="0.04 0.05 0.045" pos="0.22 0 0.01"
            mass="0.5" rgba="0.25 0.25 0.28 1"/>
      <geom name="chassis" type="box" size="0.36 0.16 0.18" pos="0.01 0 -0.09" mass="0"
            conaffinity="4" rgba="0.9 0.9 0.9 0.15" group="3"/>
      <camera name="front" pos="0.27 0 0.03" xyaxes="0 -1 0 0 0 1" fovy="90"/>
      <!-- legs: body frames at the joints; leg geoms hang along -z of their body -->
      <body name="FL_hip" pos="0.1934 0.0465 0">
        <joint name="FL_hip_joint" class="abduction"/>
        <geom class="visual" type="capsule" size="0.046" fromto="0 -0.02 0 0 0.06 0" mass="0.678"
              rgba="0.25 0.25 0.28 1"/>
        <body name="FL_thigh" pos="0 0.0955 0">
          <joint name="FL_thigh_joint" class="front_hip"/>
          <geom class="visual" type="capsule" size="0.024" fromto="0 0 0 0 0 -0.2" mass="1.152"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <joint name="FL_calf_joint" class="knee"/>
            <geom class="visual" type="capsule" size="0.013" fromto="0 0 0 0 0 -0.2" mass="0.240"
                  rgba="0.25 0.25 0.28 1"/>
            <geom name="FL_foot" class="foot" pos="0 0 -0.213"/>
            <site name="FL_foot_site" pos="0 0 -0.213"/>
          </body>
        </body>
      </body>
      <body name="FR_hip" pos="0.1934 -0.0465 0">
        <joint name="FR_hip_joint" class="abduction"/>
        <geom class="visual" type="capsule" size="0.046" fromto="0 0.02 0 0 -0.06 0" mass="0.678"
              rgba="0.25 0.25 0.28 1"/>
        <body name="FR_thigh" pos="0 -0.0955 0">
          <joint name="FR_thigh_joint" class="front_hip"/>
          <geom class="visual" type="capsule" size="0.024" fromto="0 0 0 0 0 -0.2" mass="1.152"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <joint name="FR_calf_joint" class="knee"/>
            <geom class="visual" type="capsule" size="0.013" fromto="0 0 0 0 0 -0.2" mass="0.240"
                  rgba="0.25 0.25 0.28 1"/>
            <geom name="FR_foot" class="foot" pos="0 0 -0.213"/>
            <site name="FR_foot_site" pos="0 0 -0.213"/>
          </body>
        </body>
      </body>
      <body name="RL_hip" pos="-0.1934 0.0465 0">
        <joint name="RL_hip_joint" class="abduction"/>
        <geom class="visual" type="capsule" size="0.046" fromto="0 -0.02 0 0 0.06 0" mass="0.678"
              rgba="0.25 0.25 0.28 1"/>
        <body name="RL_thigh" pos="0 0.0955 0">
          <joint name="RL_thigh_joint" class="back_hip"/>
          <geom class="visual" type="capsule" size="0.024" fromto="0 0 0 0 0 -0.2" mass="1.152"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <joint name="RL_calf_joint" class="knee"/>
            <geom class="visual" type="capsule" size="0.013" fromto="0 0 0 0 0 -0.2" mass="0.240"
                  rgba="0.25 0.25 0.28 1"/>
            <geom name="RL_foot" class="foot" pos="0 0 -0.213"/>
            <site name="RL_foot_site" pos="0 0 -0.213"/>
          </body>
        </body>
      </body>
      <body name="RR_hip" pos="-0.1934 -0.0465 0">
        <joint name="RR_hip_joint" class="abduction"/>
        <geom class="visual" type="capsule" size="0.046" fromto="0 0.02 0 0 -0.06 0" mass="0.678"
              rgba="0.25 0.25 0.28 1"/>
        <body name="RR_thigh" pos="0 -0.0955 0">
          <joint name="RR_thigh_joint" class="back_hip"/>
          <geom class="visual" type="capsule" size="0.024" fromto="0 0 0 0 0 -0.2" mass="1.152"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <joint name="RR_calf_joint" class="knee"/>
            <geom class="visual" type="capsule" size="0.013" fromto="0 0 0 0 0 -0.2" mass="0.240"
                  rgba="0.25 0.25 0.28 1"/>
            <geom name="RR_foot" class="foot" pos="0 0 -0.213"/>
            <site name="RR_foot_site" pos="0 0 -0.213"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="FL_hip" joint="FL_hip_joint" class="abduction"/>
    <position name="FL_thigh" joint="FL_thigh_joint" class="front_hip"/>
    <position name="FL_calf" joint="FL_calf_joint" class="knee"/>
    <position name="FR_hip" joint="FR_hip_joint" class="abduction"/>
    <position name="FR_thigh" joint="FR_thigh_joint" class="front_hip"/>
    <position name="FR_calf" joint="FR_calf_joint" class="knee"/>
    <position name="RL_hip" joint="RL_hip_joint" class="abduction"/>
    <position name="RL_thigh" joint="RL_thigh_joint" class="back_hip"/>
    <position name="RL_calf" joint="RL_calf_joint" class="knee"/>
    <position name="RR_hip" joint="RR_hip_joint" class="abduction"/>
    <position name="RR_thigh" joint="RR_thigh_joint" class="back_hip"/>
    <position name="RR_calf" joint="RR_calf_joint" class="knee"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 0 0.287 1 0 0 0  0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8"
         ctrl="0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8"/>
  </keyframe>
  <sensor>
    <gyro name="gyro" site="imu"/>
    <velocimeter name="local_linvel" site="imu"/>
    <accelerometer name="accelerometer" site="imu"/>
    <framezaxis name="upvector" objtype="site" objname="imu"/>
  </sensor>
</mujoco>
