"""Contextual CartPole: a physically consistent MJX model and CARL's analytic step.

Context = (gravity g, pole half-length L). ``dynamics="mjx"`` is the MuJoCo model
envs/xml/cartpole.xml of docs/method.md 9.1 (semi-implicit Euler, consistent m_p*L);
``dynamics="carl"`` is gym/CARL's explicit-Euler step with the frozen
``polemass_length`` quirk (same section).
"""

from __future__ import annotations

import functools
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco

from envs import contexts, import_mjx
from envs.base import Physics, local_device

mjx = import_mjx()
Array = jax.Array

CONTEXTS = contexts.CARTPOLE

# gym CartPole-v1 constants (docs/method.md 9.1).
TAU = 0.02
FORCE_MAG = 10.0
MASS_CART = 1.0
MASS_POLE = 0.1
TOTAL_MASS = MASS_CART + MASS_POLE
X_THRESHOLD = 2.4
THETA_THRESHOLD = 12 * 2 * jnp.pi / 360  # 0.20944 rad, gym's expression
EPISODE_LENGTH = 500
_L0 = 0.5


def _rod_inertia(length: Array) -> Array:
    """Half-length L [] -> pole body_inertia [3] of a uniform rod of length 2L."""
    i = MASS_POLE * (2.0 * length) ** 2 / 12.0
    return jnp.stack([i, i, jnp.full_like(i, 1e-6)])


# The MJCF holds the default context; apply_context overrides gravity and the pole.
XML_PATH = os.path.join(os.path.dirname(__file__), "xml", "cartpole.xml")


class Ids(NamedTuple):
    """Indices into model / data arrays, looked up by name (Python ints: static under jit)."""

    pole_body: int
    pole_geom: int
    slider_qpos: int  # cart position x
    slider_dof: int  # cart velocity x_dot
    hinge_qpos: int  # pole angle theta
    hinge_dof: int  # pole angular velocity theta_dot


def make_mj_model() -> mujoco.MjModel:
    """The default-context C MuJoCo model (g = 9.8, L = 0.5) from envs/xml/cartpole.xml."""
    return mujoco.MjModel.from_xml_path(XML_PATH)


def model_ids(m: mujoco.MjModel) -> Ids:
    """Ids of the named pole body / geom and the slider / hinge joints of model m."""
    slider, hinge = m.joint("slider").id, m.joint("hinge").id
    return Ids(
        pole_body=m.body("pole").id,
        pole_geom=m.geom("pole").id,
        slider_qpos=int(m.jnt_qposadr[slider]),
        slider_dof=int(m.jnt_dofadr[slider]),
        hinge_qpos=int(m.jnt_qposadr[hinge]),
        hinge_dof=int(m.jnt_dofadr[hinge]),
    )


@functools.cache
def ids() -> Ids:
    """The Ids of the MJCF, looked up once."""
    return model_ids(make_mj_model())


def apply_context(model: mjx.Model, context: Array) -> mjx.Model:
    """(mjx.Model, context[2] = (g, L)) -> model with gravity and pole geometry patched."""
    g, length = context[0], context[1]
    pole_body, pole_geom = ids().pole_body, ids().pole_geom
    gravity = jnp.stack([jnp.zeros_like(g), jnp.zeros_like(g), -g])
    return model.tree_replace(
        {
            "opt.gravity": gravity,
            "body_ipos": jnp.asarray(model.body_ipos).at[pole_body, 2].set(length),
            "body_inertia": jnp.asarray(model.body_inertia)
            .at[pole_body]
            .set(_rod_inertia(length)),
            "geom_size": jnp.asarray(model.geom_size).at[pole_geom, 1].set(length),
            "geom_pos": jnp.asarray(model.geom_pos).at[pole_geom, 2].set(length),
        }
    )


def _ctrl(action: Array) -> Array:
    # gym: action 1 pushes with +F, action 0 with -F.
    return jnp.where(action[1] > action[0], 1.0, -1.0).astype(jnp.float32)


def _terminated(x: Array, theta: Array) -> Array:
    return (jnp.abs(x) > X_THRESHOLD) | (jnp.abs(theta) > THETA_THRESHOLD)


def _initial(key: Array) -> Array:
    # CARL's override: all four state components i.i.d. U(-0.1, 0.1).
    return jax.random.uniform(key, (4,), jnp.float32, -0.1, 0.1)


def carl_accelerations(
    state: Array, force: Array, context: Array
) -> tuple[Array, Array]:
    """gym/CARL accelerations (x_ddot, theta_ddot) with polemass_length frozen at 0.05."""
    _, _, theta, theta_dot = state
    g, length = context[0], context[1]
    pml = MASS_POLE * _L0  # CARL never recomputes it when length changes
    sin, cos = jnp.sin(theta), jnp.cos(theta)
    temp = (force + pml * theta_dot**2 * sin) / TOTAL_MASS
    theta_acc = (g * sin - cos * temp) / (
        length * (4.0 / 3.0 - MASS_POLE * cos**2 / TOTAL_MASS)
    )
    x_acc = temp - pml * theta_acc * cos / TOTAL_MASS
    return x_acc, theta_acc


def _make_carl() -> tuple:
    def reset(key: Array, context: Array) -> Array:
        """(key, context[2]) -> state [4] = (x, x_dot, theta, theta_dot)."""
        del context
        return _initial(key)

    def step(state: Array, action: Array, context: Array):
        """(state[4], one-hot action[2], context[2]) -> (state[4], reward[], terminated[])."""
        x, x_dot, theta, theta_dot = state
        x_acc, theta_acc = carl_accelerations(state, FORCE_MAG * _ctrl(action), context)
        # Explicit Euler: positions advance with the *old* velocities (gym default).
        new = jnp.stack(
            [
                x + TAU * x_dot,
                x_dot + TAU * x_acc,
                theta + TAU * theta_dot,
                theta_dot + TAU * theta_acc,
            ]
        ).astype(jnp.float32)
        return new, jnp.ones((), jnp.float32), _terminated(new[0], new[2])

    def observe(state: Array) -> Array:
        """state[4] -> obs [4] f32."""
        return state.astype(jnp.float32)

    def render(state: Array, context: Array) -> Array:
        """(state[4], context[2]) -> image [64, 64, 3] uint8."""
        from envs import render as _render

        return _render.cartpole_frame(state[0], state[2], context[1])

    return reset, step, observe, render


def _make_mjx() -> tuple:
    model = mjx.put_model(make_mj_model(), impl="jax", device=local_device())
    data0 = mjx.make_data(model, impl="jax", device=local_device())
    x_q, x_v, th_q, th_v = (
        ids().slider_qpos,
        ids().slider_dof,
        ids().hinge_qpos,
        ids().hinge_dof,
    )

    def reset(key: Array, context: Array) -> mjx.Data:
        """(key, context[2]) -> mjx.Data with qpos, qvel ~ U(-0.1, 0.1)."""
        x, x_dot, theta, theta_dot = _initial(key)  # the carl variant's order and draw
        data = data0.replace(
            qpos=data0.qpos.at[x_q].set(x).at[th_q].set(theta),
            qvel=data0.qvel.at[x_v].set(x_dot).at[th_v].set(theta_dot),
        )
        return mjx.forward(apply_context(model, context), data)

    def step(data: mjx.Data, action: Array, context: Array):
        """(mjx.Data, one-hot action[2], context[2]) -> (mjx.Data, reward[], terminated[])."""
        data = data.replace(ctrl=_ctrl(action)[None])
        data = mjx.step(apply_context(model, context), data)
        terminated = _terminated(data.qpos[x_q], data.qpos[th_q])
        return data, jnp.ones((), jnp.float32), terminated

    def observe(data: mjx.Data) -> Array:
        """mjx.Data -> obs [4] f32 = (x, x_dot, theta, theta_dot)."""
        return jnp.stack(
            [data.qpos[x_q], data.qvel[x_v], data.qpos[th_q], data.qvel[th_v]]
        ).astype(jnp.float32)

    def render(data: mjx.Data, context: Array) -> Array:
        """(mjx.Data, context[2]) -> image [64, 64, 3] uint8."""
        from envs import render as _render

        return _render.cartpole_frame(data.qpos[x_q], data.qpos[th_q], context[1])

    return reset, step, observe, render


def make_physics(dynamics: str = "mjx") -> Physics:
    """CartPole Physics record; dynamics = "mjx" (consistent rigid body) or "carl"."""
    if dynamics == "mjx":
        reset, step, observe, render = _make_mjx()
    elif dynamics == "carl":
        reset, step, observe, render = _make_carl()
    else:
        raise ValueError(f"cartpole dynamics must be 'mjx' or 'carl', got {dynamics!r}")
    return Physics(
        name="cartpole",
        obs_size=4,
        action_size=2,
        discrete=True,
        episode_length=EPISODE_LENGTH,
        contexts=CONTEXTS,
        reset=reset,
        step=step,
        observe=observe,
        render=render,
    )
