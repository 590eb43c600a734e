"""Contextual planar Walker (dm_control walker-walk) on MJX; contexts: gravity, strength.

The MJCF is written from the model tables of benchmark.md 3.1. Semantics follow
dm_control / CARL (benchmark.md 3.2-3.6); the deviations are the MJX speed options
(few solver iterations, eulerdamp off), see ``_XML``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from envs.base import ContextSpace, Physics

Array = jax.Array

_G_SINGLE_I = (4.9, 7.35, 9.81, 12.25, 14.7)
_G_SINGLE_E = (0.98, 1.715, 2.45, 3.185, 3.92, 15.68, 16.66, 17.64, 18.62, 19.6)
_G_DOUBLE_I = (4.9, 9.81, 14.7)
_G_DOUBLE_E = (0.98, 2.45, 3.92, 15.68, 17.64, 19.6)
_S_SINGLE_I = (0.5, 0.75, 1.0, 1.25, 1.5)
_S_SINGLE_E = (0.1, 0.2, 0.3, 0.4, 1.6, 1.7, 1.8, 1.9, 2.0)
_S_DOUBLE_I = (0.5, 1.0, 1.5)
_S_DOUBLE_E = (0.1, 0.3, 1.6, 1.8, 2.0)

CONTEXTS = ContextSpace(
    names=("gravity", "actuator_strength"),
    defaults=(9.81, 1.0),
    lower=(0.0, 0.0),
    strict=(True, False),  # zero gravity is degenerate; zero strength is a valid context
    train_lo=(4.9, 0.5),
    train_hi=(14.7, 1.5),
    interp_single=(_G_SINGLE_I, _S_SINGLE_I),
    extrap_single=(_G_SINGLE_E, _S_SINGLE_E),
    interp_double=(_G_DOUBLE_I, _S_DOUBLE_I),
    extrap_double=(_G_DOUBLE_E, _S_DOUBLE_E),
    experts=tuple(
        [(g, 1.0) for g in (0.98, 2.45, 3.92, 4.9, 9.81, 14.7, 15.68, 17.64, 19.6)]
        + [(9.81, s) for s in (0.1, 0.3, 0.5, 1.0, 1.5, 1.6, 1.8, 2.0)]
        + [(2.45, 0.3), (17.64, 0.3), (17.64, 1.8), (2.45, 1.8)]
    ),
)

N_SUBSTEPS = 10  # control dt 0.025 s = 10 x 0.0025 s physics steps
EPISODE_LENGTH = 1000
STAND_HEIGHT = 1.2
MOVE_SPEED = 1.0
BODIES = ("torso", "right_thigh", "right_leg", "right_foot", "left_thigh", "left_leg")
BODIES = BODIES + ("left_foot",)  # body ids 1..7 in declaration order
DEFAULT_GEAR = (100.0, 50.0, 20.0, 100.0, 50.0, 20.0)
SOLVER_ITERATIONS = 2  # dm_control: 100 / 50; MJX speed tuning as in Playground
SOLVER_LS_ITERATIONS = 5

# Angles in degrees (MJCF default). Walker geoms have conaffinity 0 and the floor 1,
# so only the 7 walker-floor pairs can collide (no self-collisions).
_XML = f"""
<mujoco model="walker">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option timestep="0.0025" integrator="Euler" cone="pyramidal" solver="Newton"
          iterations="{SOLVER_ITERATIONS}" ls_iterations="{SOLVER_LS_ITERATIONS}">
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
"""
