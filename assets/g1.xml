<!-- G1-class humanoid (legs only actuated) for MJX locomotion. Authored here from public
     figures of the Unitree G1 (masses, link offsets, joint ranges, torque limits, armature;
     see shared/LOCOMOTION.md); primitives only (capsule, sphere, box), no meshes, no cylinders.
     Torso, waist, head and arms are lumped into one welded body "torso" (no joint).
     Masses and inertias are explicit <inertial> elements, so no geom contributes mass.
     Collision: every geom is contype=0 conaffinity=0 by default; the feet collide with the
     floor only through explicit <pair>s in the scene file. "chassis" (conaffinity 4) is the
     hull that obstacles collide with; it never touches the floor or the robot itself.
     Joint axes: pitch = +y (hip_pitch < 0 swings the leg forward, knee > 0 bends it),
     roll = +x, yaw = +z. Home pose: knees slightly bent, pelvis at z = 0.7515 (soles on z = 0). -->
<mujoco model="g1">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.004" iterations="3" ls_iterations="5" integrator="Euler">
    <flag eulerdamp="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0" condim="1"/>
    <joint type="hinge" damping="2" frictionloss="0.1"/>
    <position inheritrange="1"/>
    <default class="visual">
      <geom group="1" mass="0" rgba="0.2 0.2 0.22 1"/>
      <default class="shell">
        <geom rgba="0.78 0.78 0.76 1"/>
      </default>
    </default>
    <!-- Per joint family: axis, range, armature (public G1 figures), PD gain, torque limit.
         Gains: a zero-action PD stand of a 33 kg robot with its COM 0.66 m above the ankles
         needs 2 kp_ankle_pitch > m g h (about 215 N m/rad) plus the knee/hip coupling, so the
         ankle pitch (200), knee (300) and hip pitch (150) are stiffer than the 20/75/75 of
         learned-policy setups; hip roll 150 (with ankle roll 20) keeps the sideways sway mode
         stiff enough to survive a 0.2 m/s lateral push. Environments may override
         actuator_gainprm/biasprm. -->
    <default class="hip_pitch">
      <joint axis="0 1 0" armature="0.010178" range="-2.5307 2.8798"/>
      <position kp="150" forcerange="-88 88"/>
    </default>
    <default class="hip_roll">
      <joint axis="1 0 0" armature="0.025102"/>
      <position kp="150" forcerange="-139 139"/>
    </default>
    <default class="hip_yaw">
      <joint axis="0 0 1" armature="0.010178" range="-2.7576 2.7576"/>
      <position kp="75" forcerange="-88 88"/>
    </default>
    <default class="knee">
      <joint axis="0 1 0" armature="0.025102" range="-0.087267 2.8798"/>
      <position kp="300" forcerange="-139 139"/>
    </default>
    <default class="ankle_pitch">
      <joint axis="0 1 0" armature="0.00722" damping="1" range="-0.87267 0.5236"/>
      <position kp="200" forcerange="-50 50"/>
    </default>
    <default class="ankle_roll">
      <joint axis="1 0 0" armature="0.00722" damping="1" range="-0.2618 0.2618"/>
      <position kp="20" forcerange="-50 50"/>
    </default>
  </default>

  <worldbody>
    <body name="pelvis" pos="0 0 0.7515">
      <freejoint name="root"/>
      <site name="imu" pos="0 0 0"/>
      <inertial pos="0 0 -0.07" mass="3.813" diaginertia="0.011 0.009 0.012"/>
      <!-- obstacle hull from the pelvis to the top of the head (z 0.55..1.33 m when standing) -->
      <geom name="chassis" type="capsule" fromto="0 0 0 0 0 0.38" size="0.2" mass="0.001"
            contype="0" conaffinity="4" group="3" rgba="0.9 0.9 0.9 0.15"/>
      <geom name="pelvis_vis" class="shell" type="box" size="0.06 0.1 0.05" pos="0 0 -0.06"/>

      <!-- waist + torso + head + arms (0.30 + 7.818 + 2 x 3.519 kg) welded to the pelvis -->
      <body name="torso" pos="0 0 0">
        <inertial pos="0 0 0.21" mass="15.156" diaginertia="0.36 0.29 0.16"/>
        <geom name="waist_vis" type="capsule" class="visual" fromto="0 0 0 0 0 0.12" size="0.06"/>
        <geom name="torso_vis" type="box" class="shell" size="0.07 0.11 0.13" pos="0 0 0.25"/>
        <geom name="neck_vis" type="capsule" class="visual" fromto="0 0 0.38 0 0 0.44" size="0.035"/>
        <geom name="head_vis" type="sphere" class="shell" size="0.07" pos="0 0 0.49"/>
        <camera name="front" pos="0.075 0 0.45" xyaxes="0 -1 0 0 0 1" fovy="90"/>
        <geom name="left_upper_arm_vis" type="capsule" class="shell" fromto="0 0.16 0.34 0 0.18 0.16" size="0.035"/>
        <geom name="left_forearm_vis" type="capsule" class="visual" fromto="0 0.18 0.16 0.13 0.18 0.07" size="0.03"/>
        <geom name="left_hand_vis" type="sphere" class="visual" size="0.035" pos="0.15 0.18 0.06"/>
        <geom name="right_upper_arm_vis" type="capsule" class="shell" fromto="0 -0.16 0.34 0 -0.18 0.16" size="0.035"/>
        <geom name="right_forearm_vis" type="capsule" class="visual" fromto="0 -0.18 0.16 0.13 -0.18 0.07" size="0.03"/>
        <geom name="right_hand_vis" type="sphere" class="visual" size="0.035" pos="0.15 -0.18 0.06"/>
      </body>

      <!-- ===================== left leg =====================
           The hip_roll frame is pitched by -0.1745 rad (undone at the knee) so that with the
           public link offsets the knee sits under the hip at zero joint angles; thigh
           (hip_pitch -> knee) 0.337 m, shank 0.300 m, ankle pitch->roll 0.0176 m, sole 0.030 m. -->
      <body name="left_hip_pitch_link" pos="0 0.0645 -0.1027">
        <inertial pos="0 0.03 -0.01" mass="1.35" diaginertia="0.0018 0.0014 0.0013"/>
        <joint name="left_hip_pitch" class="hip_pitch"/>
        <geom name="left_hip_pitch_vis" type="capsule" class="visual" fromto="0 0 0 0 0.052 -0.03" size="0.045"/>
        <body name="left_hip_roll_link" pos="0 0.052 -0.0305" euler="0 -0.1745 0">
          <inertial pos="0.02 0 -0.06" mass="1.52" diaginertia="0.0025 0.0025 0.0015"/>
          <joint name="left_hip_roll" class="hip_roll" range="-0.5236 2.9671"/>
          <geom name="left_hip_roll_vis" type="capsule" class="visual" fromto="0 0 0 0.025 0 -0.1" size="0.045"/>
          <body name="left_hip_yaw_link" pos="0.025 0 -0.1241">
            <inertial pos="-0.035 0 -0.08" mass="1.702" diaginertia="0.0065 0.0067 0.0018"/>
            <joint name="left_hip_yaw" class="hip_yaw"/>
            <geom name="left_thigh_vis" type="capsule" class="shell" fromto="0 0 0 -0.078 0.002 -0.177" size="0.05"/>
            <body name="left_knee_link" pos="-0.0783 0.0021 -0.1773" euler="0 0.1745 0">
              <inertial pos="0 0 -0.12" mass="1.932" diaginertia="0.0125 0.0125 0.0015"/>
              <joint name="left_knee" class="knee"/>
              <geom name="left_shank_vis" type="capsule" class="visual" fromto="0 0 0 0 0 -0.29" size="0.04"/>
              <body name="left_ankle_pitch_link" pos="0 0 -0.3">
                <inertial pos="0 0 -0.01" mass="0.074" diaginertia="1e-5 1e-5 1e-5"/>
                <joint name="left_ankle_pitch" class="ankle_pitch"/>
                <body name="left_ankle_roll_link" pos="0 0 -0.0176">
                  <inertial pos="0.03 0 -0.02" mass="0.608" diaginertia="0.0004 0.0018 0.0020"/>
                  <joint name="left_ankle_roll" class="ankle_roll"/>
                  <!-- foot: 0.18 x 0.06 m sole, 0.03 m below the ankle roll axis -->
                  <geom name="left_foot" type="box" size="0.09 0.03 0.008" pos="0.04 0 -0.022"
                        rgba="0.15 0.15 0.15 1"/>
                  <site name="left_foot_site" pos="0.04 0 -0.03"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- ===================== right leg (mirror of the left) ===================== -->
      <body name="right_hip_pitch_link" pos="0 -0.0645 -0.1027">
        <inertial pos="0 -0.03 -0.01" mass="1.35" diaginertia="0.0018 0.0014 0.0013"/>
        <joint name="right_hip_pitch" class="hip_pitch"/>
        <geom name="right_hip_pitch_vis" type="capsule" class="visual" fromto="0 0 0 0 -0.052 -0.03" size="0.045"/>
        <body name="right_hip_roll_link" pos="0 -0.052 -0.0305" euler="0 -0.1745 0">
          <inertial pos="0.02 0 -0.06" mass="1.52" diaginertia="0.0025 0.0025 0.0015"/>
          <joint name="right_hip_roll" class="hip_roll" range="-2.9671 0.5236"/>
          <geom name="right_hip_roll_vis" type="capsule" class="visual" fromto="0 0 0 0.025 0 -0.1" size="0.045"/>
          <body name="right_hip_yaw_link" pos="0.025 0 -0.1241">
            <inertial pos="-0.035 0 -0.08" mass="1.702" diaginertia="0.0065 0.0067 0.0018"/>
            <joint name="right_hip_yaw" class="hip_yaw"/>
            <geom name="right_thigh_vis" type="capsule" class="shell" fromto="0 0 0 -0.078 -0.002 -0.177" size="0.05"/>
            <body name="right_knee_link" pos="-0.0783 -0.0021 -0.1773" euler="0 0.1745 0">
              <inertial pos="0 0 -0.12" mass="1.932" diaginertia="0.0125 0.0125 0.0015"/>
              <joint name="right_knee" class="knee"/>
              <geom name="right_shank_vis" type="capsule" class="visual" fromto="0 0 0 0 0 -0.29" size="0.04"/>
              <body name="right_ankle_pitch_link" pos="0 0 -0.3">
                <inertial pos="0 0 -0.01" mass="0.074" diaginertia="1e-5 1e-5 1e-5"/>
                <joint name="right_ankle_pitch" class="ankle_pitch"/>
                <body name="right_ankle_roll_link" pos="0 0 -0.0176">
                  <inertial pos="0.03 0 -0.02" mass="0.608" diaginertia="0.0004 0.0018 0.0020"/>
                  <joint name="right_ankle_roll" class="ankle_roll"/>
                  <geom name="right_foot" type="box" size="0.09 0.03 0.008" pos="0.04 0 -0.022"
                        rgba="0.15 0.15 0.15 1"/>
                  <site name="right_foot_site" pos="0.04 0 -0.03"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- joint-space PD servos; ctrlrange = joint range (inheritrange), forcerange = torque limit -->
  <actuator>
    <position name="left_hip_pitch" joint="left_hip_pitch" class="hip_pitch"/>
    <position name="left_hip_roll" joint="left_hip_roll" class="hip_roll"/>
    <position name="left_hip_yaw" joint="left_hip_yaw" class="hip_yaw"/>
    <position name="left_knee" joint="left_knee" class="knee"/>
    <position name="left_ankle_pitch" joint="left_ankle_pitch" class="ankle_pitch"/>
    <position name="left_ankle_roll" joint="left_ankle_roll" class="ankle_roll"/>
    <position name="right_hip_pitch" joint="right_hip_pitch" class="hip_pitch"/>
    <position name="right_hip_roll" joint="right_hip_roll" class="hip_roll"/>
    <position name="right_hip_yaw" joint="right_hip_yaw" class="hip_yaw"/>
    <position name="right_knee" joint="right_knee" class="knee"/>
    <position name="right_ankle_pitch" joint="right_ankle_pitch" class="ankle_pitch"/>
    <position name="right_ankle_roll" joint="right_ankle_roll" class="ankle_roll"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <velocimeter name="local_linvel" site="imu"/>
    <framezaxis name="upvector" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <!-- qpos: root xyz, quat wxyz, then 12 leg joints; ctrl = the same joint targets -->
    <key name="home"
         qpos="0 0 0.7515 1 0 0 0
               -0.312 0 0 0.669 -0.363 0
               -0.312 0 0 0.669 -0.363 0"
         ctrl="-0.312 0 0 0.669 -0.363 0
               -0.312 0 0 0.669 -0.363 0"/>
  </keyframe>
</mujoco>
