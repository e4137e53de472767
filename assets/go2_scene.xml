<!-- The Go2-class quadruped on a flat floor: the scene of the joystick locomotion env
     (envs.make("go2-joystick")). Feet touch the floor through explicit pairs only. -->
<mujoco model="go2_scene">
  <include file="go2.xml"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.45 0.45 0.45" rgb2="0.55 0.55 0.55"
             width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="40 40"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"/>
  </worldbody>
  <contact>
    <pair geom1="FL_foot" geom2="floor" condim="3" friction="0.6 0.6"/>
    <pair geom1="FR_foot" geom2="floor" condim="3" friction="0.6 0.6"/>
    <pair geom1="RL_foot" geom2="floor" condim="3" friction="0.6 0.6"/>
    <pair geom1="RR_foot" geom2="floor" condim="3" friction="0.6 0.6"/>
  </contact>
</mujoco>
