<!-- Quadruped (about 0.70 x 0.31 x 0.42 m, 15 kg; proportions of a Unitree Go2-class robot)
     with its locomotion abstracted: the trunk moves on a planar base (slide x, slide y,
     yaw hinge) driven by body-frame velocity servos on a site (what a trained locomotion
     policy provides: tracking of a forward speed and yaw rate with a lag, no side slip).
     The legs are rigid visual geoms in a standing pose; one collision hull ("chassis")
     encloses trunk and legs and collides with obstacles and pedestrians only.
     See envs/robots/legged.py. -->
<mujoco model="quadruped_robot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.02" integrator="implicitfast" iterations="4" ls_iterations="6">
    <flag eulerdamp="disable"/>
  </option>
  <default>
    <geom solref="0.05 1" solimp="0.9 0.95 0.001"/>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" mass="0.001" rgba="0.25 0.25 0.28 1"/>
    </default>
  </default>
  <worldbody>
    <body name="trunk" pos="0 0 0.3">
      <joint name="base_x" type="slide" axis="1 0 0"/>
      <joint name="base_y" type="slide" axis="0 1 0"/>
      <joint name="base_yaw" type="hinge" axis="0 0 1"/>
      <geom name="chassis" type="box" size="0.35 0.16 0.19" pos="0 0 -0.07" mass="15"
            contype="0" conaffinity="4" rgba="0.9 0.9 0.9 0.15"/>
      <geom name="body" class="visual" type="box" size="0.19 0.07 0.055" rgba="0.85 0.85 0.82 1"/>
      <geom name="head" class="visual" type="box" size="0.05 0.06 0.04" pos="0.23 0 0.01"/>
      <camera name="front" pos="0.28 0 0.05" xyaxes="0 -1 0 0 0 1" fovy="90"/>
      <site name="base" pos="0 0 0"/>
      <!-- legs: thigh from the hip to the knee, calf from the knee to the foot (z = 0.02) -->
      <geom name="fl_thigh" class="visual" type="capsule" size="0.025" fromto="0.19 0.12 0 0.21 0.13 -0.14"/>
      <geom name="fl_calf" class="visual" type="capsule" size="0.02" fromto="0.21 0.13 -0.14 0.17 0.13 -0.28"/>
      <geom name="fr_thigh" class="visual" type="capsule" size="0.025" fromto="0.19 -0.12 0 0.21 -0.13 -0.14"/>
      <geom name="fr_calf" class="visual" type="capsule" size="0.02" fromto="0.21 -0.13 -0.14 0.17 -0.13 -0.28"/>
      <geom name="rl_thigh" class="visual" type="capsule" size="0.025" fromto="-0.19 0.12 0 -0.17 0.13 -0.14"/>
      <geom name="rl_calf" class="visual" type="capsule" size="0.02" fromto="-0.17 0.13 -0.14 -0.21 0.13 -0.28"/>
      <geom name="rr_thigh" class="visual" type="capsule" size="0.025" fromto="-0.19 -0.12 0 -0.17 -0.13 -0.14"/>
      <geom name="rr_calf" class="visual" type="capsule" size="0.02" fromto="-0.17 -0.13 -0.14 -0.21 -0.13 -0.28"/>
    </body>
  </worldbody>
  <actuator>
    <!-- velocity servos in the trunk frame: tau = m / kv = 0.2 s, 3 m/s^2 at most -->
    <velocity name="forward" site="base" gear="1 0 0 0 0 0" kv="75" forcerange="-45 45"/>
    <velocity name="lateral" site="base" gear="0 1 0 0 0 0" kv="150" forcerange="-45 45"/>
    <velocity name="turn" site="base" gear="0 0 0 0 0 1" kv="5" forcerange="-5 5"/>
  </actuator>
</mujoco>
