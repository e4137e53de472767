<!-- Differential-drive sidewalk delivery robot (about 0.70 x 0.50 m, 25 kg).
     Two driven wheels (velocity actuators on hinges) and two passive casters; a forward
     camera on a mast. Collision classes: the floor collides with wheels and casters only,
     the chassis with obstacles and pedestrians only (see envs/robots/wheeled.py). -->
<mujoco model="wheeled_delivery_robot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.02" integrator="implicitfast" iterations="4" ls_iterations="6">
    <flag eulerdamp="disable"/>
  </option>
  <default>
    <geom solref="0.05 1" solimp="0.9 0.95 0.001"/>
    <default class="wheel">
      <geom type="sphere" size="0.1" contype="0" conaffinity="2" friction="1.2 0.01 0.001"
            condim="3" mass="1.5" rgba="0.1 0.1 0.1 1"/>
      <joint type="hinge" axis="0 1 0" damping="0.05" armature="0.01"/>
    </default>
    <default class="caster">
      <geom type="sphere" size="0.05" contype="0" conaffinity="2" friction="0 0 0" condim="1" priority="1"
            mass="0.3" rgba="0.3 0.3 0.3 1"/>
    </default>
  </default>
  <asset>
    <material name="robot_shell" rgba="0.95 0.95 0.92 1"/>
  </asset>
  <worldbody>
    <body name="chassis" pos="0 0 0.1">
      <freejoint name="root"/>
      <geom name="chassis" type="box" size="0.35 0.25 0.15" pos="0 0 0.15" mass="20"
            contype="0" conaffinity="4" material="robot_shell"/>
      <geom name="mast" type="box" size="0.03 0.03 0.1" pos="0.28 0 0.4" mass="0.2"
            contype="0" conaffinity="0" rgba="0.2 0.2 0.2 1"/>
      <camera name="front" pos="0.32 0 0.5" xyaxes="0 -1 0 0 0 1" fovy="90"/>
      <site name="imu" pos="0 0 0.1"/>
      <body name="left_wheel" pos="0 0.2 0">
        <joint name="left_wheel" class="wheel"/>
        <geom class="wheel"/>
      </body>
      <body name="right_wheel" pos="0 -0.2 0">
        <joint name="right_wheel" class="wheel"/>
        <geom class="wheel"/>
      </body>
      <geom name="caster_front" class="caster" pos="0.28 0 -0.05"/>
      <geom name="caster_rear" class="caster" pos="-0.28 0 -0.05"/>
    </body>
  </worldbody>
  <actuator>
    <velocity name="left_wheel" joint="left_wheel" kv="20" ctrlrange="-20 20" forcerange="-12 12"/>
    <velocity name="right_wheel" joint="right_wheel" kv="20" ctrlrange="-20 20" forcerange="-12 12"/>
  </actuator>
</mujoco>
