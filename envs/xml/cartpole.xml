<!--
  Contextual CartPole at its default context (g = 9.8, L = 0.5), written from gym's
  CartPole-v1 constants (docs/method.md 9.1); envs/cartpole.py keeps the same numbers
  as Python constants for the analytic step, and a test checks that they agree.
  envs/cartpole.py apply_context overrides per context: opt.gravity, and the pole's
  inertial (pos, diaginertia of a uniform rod of length 2L) and capsule (size, pos).
  The pole's explicit <inertial> means its capsule contributes no mass
  (inertiafromgeom="auto"); contype/conaffinity 0 keep it out of collision as well,
  although contacts are disabled anyway.
-->
<mujoco model="cartpole">
  <compiler angle="radian" inertiafromgeom="auto"/>
  <option timestep="0.02" integrator="Euler" gravity="0 0 -9.8">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" limited="false" damping="0"/>
      <geom name="cart" type="box" size="0.25 0.15 0.125" mass="1.0"
            contype="0" conaffinity="0"/>
      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 1 0" limited="false" damping="0"/>
        <!-- diaginertia = m L_full^2 / 12 = 0.1 * 1.0^2 / 12 -->
        <inertial pos="0 0 0.5" mass="0.1"
                  diaginertia="0.008333333333333333 0.008333333333333333 1e-6"/>
        <geom name="pole" type="capsule" size="0.02 0.5" pos="0 0 0.5"
              contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="push" joint="slider" gear="10.0" ctrllimited="true"
           ctrlrange="-1 1"/>
  </actuator>
</mujoco>
