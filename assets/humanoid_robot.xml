<!-- Humanoid (about 1.32 m tall, 0.48 m across the shoulders, 35 kg; proportions of a
     Unitree G1-class robot) with its locomotion abstracted: the body moves on a planar base
     (slide x, slide y, yaw hinge) driven by body-frame velocity servos on a site (what a
     trained walking policy provides: tracking of a forward speed and yaw rate with a lag,
     no side slip). Limbs are rigid visual geoms in a standing pose; one collision hull
     ("chassis") encloses the body and collides with obstacles and pedestrians only. The
     camera sits in the head at 1.22 m. See envs/robots/legged.py. -->
<mujoco model="humanoid_robot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.02" integrator="implicitfast" iterations="4" ls_iterations="6">
    <flag eulerdamp="disable"/>
  </option>
  <default>
    <geom solref="0.05 1" solimp="0.9 0.95 0.001"/>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" mass="0.001" rgba="0.3 0.3 0.33 1"/>
    </default>
  </default>
  <worldbody>
    <body name="trunk" pos="0 0 0">
      <joint name="base_x" type="slide" axis="1 0 0"/>
      <joint name="base_y" type="slide" axis="0 1 0"/>
      <joint name="base_yaw" type="hinge" axis="0 0 1"/>
      <geom name="chassis" type="box" size="0.14 0.24 0.63" pos="0 0 0.68" mass="35"
            contype="0" conaffinity="4" rgba="0.9 0.9 0.9 0.15"/>
      <geom name="pelvis" class="visual" type="box" size="0.07 0.11 0.05" pos="0 0 0.72"/>
      <geom name="torso" class="visual" type="box" size="0.08 0.15 0.18" pos="0 0 0.95" rgba="0.85 0.85 0.82 1"/>
      <geom name="head" class="visual" type="sphere" size="0.09" pos="0.01 0 1.2"/>
      <camera name="front" pos="0.1 0 1.22" xyaxes="0 -1 0 0 0 1" fovy="90"/>
      <site name="base" pos="0 0 0.7"/>
      <geom name="l_thigh" class="visual" type="capsule" size="0.045" fromto="0 0.08 0.68 0.01 0.09 0.38"/>
      <geom name="l_shin" class="visual" type="capsule" size="0.038" fromto="0.01 0.09 0.38 -0.01 0.09 0.07"/>
      <geom name="l_foot" class="visual" type="box" size="0.1 0.04 0.025" pos="0.04 0.09 0.03"/>
      <geom name="r_thigh" class="visual" type="capsule" size="0.045" fromto="0 -0.08 0.68 0.01 -0.09 0.38"/>
      <geom name="r_shin" class="visual" type="capsule" size="0.038" fromto="0.01 -0.09 0.38 -0.01 -0.09 0.07"/>
      <geom name="r_foot" class="visual" type="box" size="0.1 0.04 0.025" pos="0.04 -0.09 0.03"/>
      <geom name="l_arm" class="visual" type="capsule" size="0.03" fromto="0 0.19 1.08 0.02 0.21 0.8"/>
      <geom name="l_forearm" class="visual" type="capsule" size="0.026" fromto="0.02 0.21 0.8 0.15 0.2 0.72"/>
      <geom name="r_arm" class="visual" type="capsule" size="0.03" fromto="0 -0.19 1.08 0.02 -0.21 0.8"/>
      <geom name="r_forearm" class="visual" type="capsule" size="0.026" fromto="0.02 -0.21 0.8 0.15 -0.2 0.72"/>
    </body>
  </worldbody>
  <actuator>
    <!-- velocity servos in the body frame: tau = m / kv = 0.35 s, 1.5 m/s^2 at most -->
    <velocity name="forward" site="base" gear="1 0 0 0 0 0" kv="100" forcerange="-52 52"/>
    <velocity name="lateral" site="base" gear="0 1 0 0 0 0" kv="200" forcerange="-52 52"/>
    <velocity name="turn" site="base" gear="0 0 0 0 0 1" kv="4" forcerange="-4 4"/>
  </actuator>
</mujoco>
