<!--
  dm_control's planar walker (walker.xml of dm_control's suite) at the default context
  (g = 9.81, strength 1), as MJX runs it (docs/method.md 9.2). Angles in degrees (MJCF
  default). Walker geoms have conaffinity 0 and the floor 1, so only the 7
  walker-floor pairs can collide (no self-collisions).
  envs/walker.py overrides: the solver options (iterations, ls_iterations, eulerdamp)
  with env.solver (the values here are env.solver=fast), and per context opt.gravity
  and the motor gears (DEFAULT_GEAR times the strength).
-->
<mujoco model="walker">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option timestep="0.0025" integrator="Euler" cone="pyramidal" solver="Newton"
          iterations="2" ls_iterations="5">
    <flag eulerdamp="disable"/>
  </option>
  <default>
    <joint damping="0.1" armature="0.01" stiffness="0" limited="true"
           solimplimit="0 0.99 0.01"/>
    <geom contype="1" conaffinity="0" friction="0.7 0.1 0.1"/>
    <motor ctrlrange="-1 1" ctrllimited="true"/>
    <default class="walker">
      <geom type="capsule" rgba="0.7 0.5 0.3 1"/>
      <joint type="hinge" axis="0 -1 0"/>
    </default>
  </default>
  <worldbody>
    <light name="light" pos="0 0 2" mode="trackcom"/>
    <geom name="floor" type="plane" size="250 0.8 0.2" pos="248 0 0"
          conaffinity="1" rgba="0.2 0.3 0.4 1"/>
    <body name="torso" pos="0 0 1.3" childclass="walker">
      <camera name="side" pos="0 -2 0.7" euler="60 0 0" mode="trackcom"/>
      <camera name="back" pos="-2 0 0.5" xyaxes="0 -1 0 0 0 1" mode="trackcom"/>
      <joint name="rootz" type="slide" axis="0 0 1" limited="false"
             damping="0" armature="0"/>
      <joint name="rootx" type="slide" axis="1 0 0" limited="false"
             damping="0" armature="0"/>
      <joint name="rooty" type="hinge" axis="0 1 0" limited="false"
             damping="0" armature="0"/>
      <geom name="torso" size="0.07 0.3"/>
      <body name="right_thigh" pos="0 -0.05 -0.3">
        <joint name="right_hip" range="-20 100"/>
        <geom name="right_thigh" pos="0 0 -0.225" size="0.05 0.225"/>
        <body name="right_leg" pos="0 0 -0.7">
          <joint name="right_knee" pos="0 0 0.25" range="-150 0"/>
          <geom name="right_leg" size="0.04 0.25"/>
          <body name="right_foot" pos="0.06 0 -0.25">
            <joint name="right_ankle" pos="-0.06 0 0" range="-45 45"/>
            <geom name="right_foot" zaxis="1 0 0" size="0.05 0.1"/>
          </body>
        </body>
      </body>
      <body name="left_thigh" pos="0 0.05 -0.3">
        <joint name="left_hip" range="-20 100"/>
        <geom name="left_thigh" pos="0 0 -0.225" size="0.05 0.225"/>
        <body name="left_leg" pos="0 0 -0.7">
          <joint name="left_knee" pos="0 0 0.25" range="-150 0"/>
          <geom name="left_leg" size="0.04 0.25"/>
          <body name="left_foot" pos="0.06 0 -0.25">
            <joint name="left_ankle" pos="-0.06 0 0" range="-45 45"/>
            <geom name="left_foot" zaxis="1 0 0" size="0.05 0.1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="right_hip" joint="right_hip" gear="100"/>
    <motor name="right_knee" joint="right_knee" gear="50"/>
    <motor name="right_ankle" joint="right_ankle" gear="20"/>
    <motor name="left_hip" joint="left_hip" gear="100"/>
    <motor name="left_knee" joint="left_knee" gear="50"/>
    <motor name="left_ankle" joint="left_ankle" gear="20"/>
  </actuator>
  <sensor>
    <subtreelinvel name="torso_subtreelinvel" body="torso"/>
  </sensor>
</mujoco>
