<!-- A user's own robot for tests/bench_user_family.rs: a planar crawler (torso, arm, hand),
     not one of the benchmark's families, run with the half_cheetah task. -->
<mujoco model="crawler">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option integrator="RK4" timestep="0.01"/>
  <default>
    <joint armature="0.1" damping="1" limited="true"/>
    <geom conaffinity="0" condim="3" contype="1" friction="0.9 0.1 0.1"/>
    <motor ctrllimited="true" ctrlrange="-1 1"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="40 40 40" conaffinity="1"/>
    <body name="torso" pos="0 0 0.3">
      <joint name="rootx" type="slide" axis="1 0 0" limited="false" armature="0" damping="0"/>
      <joint name="rootz" type="slide" axis="0 0 1" limited="false" armature="0" damping="0"/>
      <joint name="rooty" type="hinge" axis="0 1 0" limited="false" armature="0" damping="0"/>
      <geom name="torso_geom" type="capsule" fromto="-0.3 0 0 0.3 0 0" size="0.05"/>
      <body name="arm" pos="0.3 0 0">
        <joint name="shoulder" axis="0 1 0" range="-60 60"/>
        <geom name="arm_geom" type="capsule" fromto="0 0 0 0.2 0 -0.15" size="0.04"/>
        <body name="hand" pos="0.2 0 -0.15">
          <joint name="wrist" axis="0 1 0" range="-60 60"/>
          <geom name="hand_geom" type="capsule" fromto="0 0 0 0.1 0 -0.1" size="0.03"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" gear="30"/>
    <motor joint="wrist" gear="20"/>
  </actuator>
</mujoco>
